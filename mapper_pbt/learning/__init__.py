"""The learning layer: the network and its updates (torch), and trained policies on disk.

``model`` (the actor-critic), ``returns`` (n-step returns), ``learner`` (``Policy`` for inference,
``A2CLearner``), ``checkpoint`` (checkpoint files), ``policy_io`` (a trained policy from a checkpoint or run
directory) and ``policies`` (the shipped policies and ``load_policy``). Imports the world and results layers,
never ray.
"""
