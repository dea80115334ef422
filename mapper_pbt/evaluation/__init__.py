"""The evaluation layer: playing episodes with a controller and fixed, seeded suites.

``episode`` (the one episode loop, ``play``, and the ``render`` command), ``lra_star`` (the LRA* baseline
controller) and ``suite`` (the ``eval`` command: suites, episodes on Ray, the ``eval`` table).
"""
