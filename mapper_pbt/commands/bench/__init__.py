"""``mapper-pbt bench``: every benchmark, one module per subcommand.

``env`` (world stepping, beside POGEMA or another map), ``train`` (one member's network bound against its end
to end agent-steps/s; ``--init-from`` starts it from trained weights), ``population`` (a generation's cost as
the population grows), ``eval`` (a learned policy's evaluation episodes against an earlier path) and
``render`` (the replay page in headless Chromium). Machines are shared and noisy, so a benchmark reports
ratios against a peer measured in the same run (POGEMA, the network's own bound, an earlier path, another
setting alternated), never a bare absolute alone.
"""
