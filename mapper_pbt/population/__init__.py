"""The population layer: members, selection and the training run.

``selection`` (Algorithm 1) and ``alerts`` (the reward-hacking rule) as pure functions, ``rollout`` (worlds
and an inference policy), ``member`` (one member's generation), ``seam`` (what a member and the coordinator
hand each other), ``drivers`` (how a generation's training is driven), ``coordinator`` (generations,
selection, copies, curriculum), ``remote`` (the only module importing ray: the plain classes as actors) and
``train`` (a training run's parts below the coordinator: run id, run directory, resume, initial weights,
budget). The ``train`` and ``bench`` commands that drive them are in :mod:`mapper_pbt.commands`.
"""
