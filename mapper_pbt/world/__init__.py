"""The world layer: the grid world and everything it needs, free of torch and ray.

``actions``, ``maps``, ``generators``, ``tasks`` (starts and goals), ``state`` (the step's named arrays),
``planners/`` (every search), ``_kernels`` (the step's compiled phases), ``batched`` (``BatchedWorld``, the
world every other layer steps), ``env`` (the PettingZoo ``ParallelEnv``), ``render`` and ``preflight`` (can a
config's worlds be built: maps load, starts and goals can be placed).

``BatchedWorld``, ``WorldView`` and ``EpisodeMetrics`` are importable from here; they load on first use, so
importing a small module of this package (``mapper_pbt.world.actions``) does not import the whole world.
"""

from typing import Any

__all__ = ["BatchedWorld", "EpisodeMetrics", "WorldView"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from . import batched

        return getattr(batched, name)
    raise AttributeError(f"module 'mapper_pbt.world' has no attribute {name!r}")
