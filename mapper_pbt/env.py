"""The public name of the PettingZoo environment: ``mapper_pbt.env.parallel_env`` (it lives in
:mod:`mapper_pbt.world.env`)."""

from .world.env import MapperParallelEnv, parallel_env

__all__ = ["MapperParallelEnv", "parallel_env"]
