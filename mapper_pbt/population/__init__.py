"""The population layer: members, selection and the training run.

``selection`` (Algorithm 1) and ``alerts`` (the reward-hacking rule) as pure functions, ``rollout`` (worlds
and an inference policy), ``member`` (one member's generation), ``coordinator`` (generations, selection,
copies, curriculum), ``remote`` (the only module importing ray: the plain classes as actors), ``train`` (the
``train`` command) and ``trainbench`` (``bench train``).
"""
