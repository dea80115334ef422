"""Checks of a run's configuration before anything starts: ``mapper-pbt check CFG [--set ...]``, and the
first thing ``train`` and ``eval`` do (before the run directory, the lease or Ray).

    config = load_config(CFG, overrides)   every field, every cross-field rule (a3c: one member), override
                                           shadowing (config.py)
    for each stage: check_world(stage_env.world, where)
        the map loads (bundled name, .map file, random)
        a task of the stage's world can be placed on it: a few seeded tasks.sample_task draws
    describe(config)                       each stage's effective world, what the population reserves

Imports neither ray nor torch, so it is quick and runs where no cluster is reachable.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import yaml

from ..config import Config, WorldConfig
from ..errors import ConfigError, MapError

#: Seeded task draws per stage: a world that places these is very unlikely to fail later (a sampler that
#: fails sometimes would still be caught by the run itself, with the same MapError).
TASK_TRIES = 3


def check_world(world: WorldConfig, where: str, seed: int = 0) -> None:
    """The map of ``world`` loads and a task of its size can be placed; ConfigError naming ``where``."""
    from .maps import load_map
    from .planners.connectivity import components
    from .tasks import sample_task

    map_seed = world.random_map_seed if world.random_map_seed is not None else seed
    try:
        grid = load_map(world.map, random_height=world.random_height, random_width=world.random_width,
                        random_density=world.random_density, seed=map_seed)
    except MapError as error:
        raise ConfigError(f"{where}.map = {world.map!r}: {error}") from None
    labels = components(grid.obstacles, world.corner_cutting)
    rng = np.random.default_rng(seed)
    for _ in range(TASK_TRIES):
        try:
            task = sample_task(grid.obstacles, labels, world.num_agents, world.num_dynamic, world.goal_range, rng)
            task.validate(grid.obstacles, labels)
        except MapError as error:
            raise ConfigError(f"{where}: map {world.map!r} ({grid.height} x {grid.width}) cannot hold the task "
                              f"(num_agents = {world.num_agents}, num_dynamic = {world.num_dynamic}, goal_range = "
                              f"{world.goal_range}): {error}") from None


def check_config(config: Config) -> None:
    """Every check of the module doc on a loaded config; the first failure as a ConfigError."""
    for index, stage in enumerate(config.curriculum):
        check_world(config.stage_env(index).world, f"curriculum[{index}] ({stage.name}).world", config.run.seed)


def describe(config: Config) -> str:
    """The effective configuration of each stage (its whole world), the population and the run, as YAML."""
    stages = []
    for index, stage in enumerate(config.curriculum):
        ends: dict[str, Any] = {}
        if stage.generations is not None:
            ends["generations"] = stage.generations
        if stage.success_threshold is not None:
            ends["success_threshold"] = stage.success_threshold
        stages.append({"stage": f"{index} {stage.name}", "ends_after": ends or "the run's limits",
                       "world": config.stage_env(index).world.model_dump()})
    pop = config.population
    cpus = pop.size * (pop.member_cpus + pop.num_rollout_workers * pop.worker_cpus)
    summary = {"stages": stages,
               "population": {**pop.model_dump(), "reserves_cpus": cpus, "reserves_gpus": pop.size * pop.member_gpus},
               "run": config.run.model_dump()}
    return yaml.safe_dump(summary, sort_keys=False, width=110)


def main_check(args: Any) -> int:
    """``mapper-pbt check CFG [--set ...]``: exit 0 and print each stage's configuration, or one error line."""
    from ..config import load_config

    config = load_config(args.config, args.overrides)
    check_config(config)
    print(describe(config), end="")
    print(f"ok: {args.config}: {len(config.curriculum)} stage(s) checked (config, maps, task placement)")
    return 0
