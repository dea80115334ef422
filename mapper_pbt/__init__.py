"""mapper-pbt: MAPPER multi-agent path planning trained by population-based evolutionary RL on Ray.

One subpackage per layer (docs/ARCHITECTURE.md, "Layers"; import-linter enforces the order): ``world``
(the grid world, its planners, observations, the PettingZoo env) imports neither torch nor ray; ``learning``
(the network, checkpoints, trained policies) imports torch; ``population`` (members, selection, training)
holds the only module importing ray, ``population.remote``; ``evaluation``, ``analysis`` and ``results``
(every table, ``results.read``) complete it, with ``config`` and ``seeds`` at the top level. Above every layer,
``commands`` holds one module per verb of the ``cli`` (every benchmark in ``commands.bench``).

The public entry point for trained policies is :func:`load_policy` (from :mod:`mapper_pbt.learning.policies`,
imported on first use so that ``import mapper_pbt`` stays free of torch)::

    from mapper_pbt import load_policy
    policy = load_policy("mapper")            # a shipped name, a policy dir, a run dir or a checkpoint file
    actions = policy.act(observations)        # observations as mapper_pbt.env.parallel_env returns them
"""

from typing import Any

__version__ = "0.1.0"
__all__ = ["load_policy"]


def __getattr__(name: str) -> Any:
    if name == "load_policy":
        from .learning.policies import load_policy

        return load_policy
    raise AttributeError(f"module 'mapper_pbt' has no attribute {name!r}")
