"""Checks of a run's configuration before anything starts: what ``mapper-pbt check CFG [--set ...]``
(:mod:`mapper_pbt.commands.check`) runs, and the first thing ``train`` and ``eval`` do (before the run
directory, the lease or Ray).

    config = load_config(CFG, overrides)   every field, every cross-field rule (a3c: one member), override
                                           shadowing (config/loading.py)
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
    """The maps of ``world`` load and a task of its size can be placed on them; ConfigError naming ``where``.
    A pool's fixed maps are checked each, a family (a generate: spec without seed=, 'random') on a few of the
    maps it draws."""
    from .map_source import MapSource

    try:
        source = MapSource(world)
        if not source.pooled and not source.per_episode:
            drawn = [source.for_world(seed)]
        else:
            drawn = source.fixed_maps()
            for entry, kind in enumerate(source.kinds):
                if kind != "fixed":
                    drawn += [source.build(entry, map_seed) for map_seed in _family_seeds(source, seed, entry)]
    except MapError as error:
        if world.map_pool:  # the error names the entry: map_pool[i] = '...': ...
            raise ConfigError(f"{where}.{error}") from None
        raise ConfigError(f"{where}.map = {world.map!r}: {error}") from None
    for grid in drawn:
        _check_task(world, where, grid.identity, grid.grid, seed)


def _family_seeds(source: Any, seed: int, entry: int) -> list[int]:
    """A few map seeds of pool entry ``entry`` that the world itself draws (per episode) or keeps."""
    from ..seeds import episode_map

    if not source.per_episode:
        return [world.random_map_seed if (world := source.world).random_map_seed is not None else seed]
    found = []
    for episode in range(64 * len(source.entries)):
        drawn_entry, map_seed = episode_map(seed, episode, len(source.entries))
        if drawn_entry == entry:
            found.append(map_seed)
            if len(found) == TASK_TRIES:
                break
    return found


def _check_task(world: WorldConfig, where: str, name: str, grid: Any, seed: int) -> None:
    from .planners.connectivity import components
    from .tasks import sample_task

    labels = components(grid.obstacles, world.corner_cutting)
    rng = np.random.default_rng(seed)
    for _ in range(TASK_TRIES):
        try:
            task = sample_task(grid.obstacles, labels, world.num_agents, world.num_dynamic, world.goal_range, rng)
            task.validate(grid.obstacles, labels)
        except MapError as error:
            raise ConfigError(f"{where}: map {name!r} ({grid.height} x {grid.width}) cannot hold the task "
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

