"""Run one episode with a chosen controller and render it: ``mapper-pbt render``.

A controller is a callable ``act(world) -> actions [B*N]`` over a BatchedWorld. ``'random'`` is built in;
``'lra_star'``, shipped policies (``mapper``, ... see :mod:`mapper_pbt.policies`) and trained-policy
checkpoints are resolved by :func:`load_controller`. Learned policies sample their actions (the paper's
stochastic policy) unless ``greedy``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..config import EnvConfig, load_config
from ..errors import ConfigError, MapperError
from ..world.batched import BatchedWorld, EpisodeMetrics

Controller = Callable[[BatchedWorld], np.ndarray]


def random_controller(seed: int = 0) -> Controller:
    rng = np.random.default_rng(seed)

    def act(world: BatchedWorld) -> np.ndarray:
        return rng.integers(0, 9, size=world.num_worlds * world.num_agents)

    return act


def _is_policy(spec: str) -> bool:
    from ..learning.policies import is_name

    return Path(spec).exists() or is_name(spec)


def load_controller(spec: str, env_config: EnvConfig, seed: int = 0, greedy: bool = False,
                    act: tuple[tuple[str, Any], ...] = ()) -> Controller:
    """'random', 'lra_star', a shipped policy name, or a checkpoint file / run directory of a trained
    policy; ``act``: a trained policy's acting override (``learning.acting``)."""
    if spec == "random":
        return random_controller(seed)
    if spec == "lra_star":
        from .lra_star import LRAStarController

        return LRAStarController(env_config)
    if _is_policy(spec):
        from ..learning.policy_io import policy_controller

        return policy_controller(spec, env_config, seed=seed, greedy=greedy, act=act)
    from ..learning.policies import known_names

    raise ConfigError(f"policy {spec!r}: expected 'random', 'lra_star', a shipped policy ({', '.join(known_names())}"
                      "), or an existing checkpoint file or run directory")


@dataclass(frozen=True)
class PlayedEpisode:
    """One episode played by :func:`play`."""

    metrics: EpisodeMetrics | None  # None when cut by max_steps
    frames: list[Any]  # with record: a FrameState per step, the first the initial state
    decide_s: float  # seconds in the controller
    world_s: float  # seconds stepping the world


def episode_world(env_config: EnvConfig, seed: int) -> BatchedWorld:
    """The one-world BatchedWorld of episode ``seed``, reset: the same for every controller."""
    world = BatchedWorld(env_config, num_worlds=1, seed=seed, auto_reset=False)
    world.reset()
    return world


def play(env_config: EnvConfig, controller: Controller, seed: int = 0, max_steps: int | None = None,
         record: bool = False) -> PlayedEpisode:
    """The one episode loop (render, eval, notebooks): play world seed ``seed`` to its end (or ``max_steps``)
    with ``controller``, timing the controller and the world apart."""
    world = episode_world(env_config, seed)
    frames = [world.frame_state(0)] if record else []
    decide = step = 0.0
    steps = 0
    while max_steps is None or steps < max_steps:
        t0 = time.perf_counter()
        actions = controller(world)
        t1 = time.perf_counter()
        result = world.step(actions)
        t2 = time.perf_counter()
        decide += t1 - t0
        step += t2 - t1
        steps += 1
        if record:
            frames.append(world.frame_state(0))
        if result.episode_over[0]:
            (metrics,) = world.pop_finished()
            return PlayedEpisode(metrics, frames, decide, step)
    return PlayedEpisode(None, frames, decide, step)


def run_episode(env_config: EnvConfig, controller: Controller, seed: int = 0, max_steps: int | None = None,
                record: bool = False) -> tuple[EpisodeMetrics | None, list[Any]]:
    """:func:`play`, as (metrics or None if cut by max_steps, frames)."""
    played = play(env_config, controller, seed, max_steps=max_steps, record=record)
    return played.metrics, played.frames


def main_render(args: Any) -> int:
    config = load_config(args.config, args.overrides)
    env = config.stage_env(0)
    if args.config is None and args.policy not in ("random", "lra_star") and _is_policy(args.policy):
        from ..learning.policy_io import training_env

        env = training_env(args.policy)  # a policy plays in the world layout it was trained in
    world_update: dict[str, Any] = {}
    if args.map:  # one map: it replaces a pool the config (or the policy's training) draws from
        world_update.update(map=args.map, map_pool=None, map_draw="per_world")
    if args.agents is not None:
        world_update["num_agents"] = args.agents
    if args.dynamic is not None:
        world_update["num_dynamic"] = args.dynamic
    if world_update:
        from ..config import WorldConfig, validate

        world = validate(WorldConfig, {**env.world.model_dump(), **world_update}, "render options")
        env = env.model_copy(update={"world": world})
    out = Path(args.output)
    if out.suffix.lower() not in (".gif", ".svg"):
        raise ConfigError(f"--output {args.output!r}: expected a .gif or .svg file name")
    controller = load_controller(args.policy, env, seed=args.seed, greedy=getattr(args, "greedy", False))
    metrics, frames = run_episode(env, controller, seed=args.seed, max_steps=args.steps, record=True)
    from ..world.render import save_gif, save_svg

    try:
        if out.suffix.lower() == ".gif":
            save_gif(frames, out, fps=args.fps, cell_px=args.cell_px)
        else:
            save_svg(frames, out, fps=args.fps, cell_px=args.cell_px)
    except ValueError as error:
        raise MapperError(f"render: {error}") from None
    summary = "cut by --steps" if metrics is None else (
        f"success {metrics.success_rate:.2f}, collisions {metrics.collision_rate:.2f}, steps {metrics.steps}")
    print(f"wrote {out} ({len(frames)} frames; {summary})")
    return 0
