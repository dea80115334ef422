"""mapper-pbt: MAPPER multi-agent path planning trained by population-based evolutionary RL on Ray.

The grid world (``world``, ``maps``, ``planners``, ``observation``, ``env``) imports neither torch nor ray;
the learner side (``model``, ``learner``) imports torch; only ``remote`` imports ray.

The public entry point for trained policies is :func:`load_policy` (from :mod:`mapper_pbt.policies`,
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
