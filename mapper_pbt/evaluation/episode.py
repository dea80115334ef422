"""Play one episode with a chosen controller and write it as a page, GIF or SVG (what ``mapper-pbt render``
plays, :mod:`mapper_pbt.commands.render`; eval and the notebooks play theirs with :func:`play` too).

A controller is a callable ``act(world) -> actions [B*N]`` over a BatchedWorld. ``'random'`` is built in;
``'lra_star'``, shipped policies (``mapper``, ... see :mod:`mapper_pbt.learning.policies`) and trained-policy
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

from ..config import EnvConfig
from ..errors import ConfigError, MapperError
from ..world.batched import BatchedWorld
from ..world.trajectory import Trajectory, TrajectoryRecorder
from ..world.views import EpisodeMetrics

Controller = Callable[[BatchedWorld], np.ndarray]


def random_controller(seed: int = 0) -> Controller:
    rng = np.random.default_rng(seed)

    def act(world: BatchedWorld) -> np.ndarray:
        return rng.integers(0, 9, size=world.num_worlds * world.num_agents)

    return act


def is_policy(spec: str) -> bool:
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
    if is_policy(spec):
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
    trajectory: Trajectory | None = None  # with trajectory: the episode frame by frame (world/trajectory.py)


def episode_world(env_config: EnvConfig, seed: int) -> BatchedWorld:
    """The one-world BatchedWorld of episode ``seed``, reset: the same for every controller."""
    world = BatchedWorld(env_config, num_worlds=1, seed=seed, auto_reset=False)
    world.reset()
    return world


def play(env_config: EnvConfig, controller: Controller, seed: int = 0, max_steps: int | None = None,
         record: bool = False, trajectory: bool = False) -> PlayedEpisode:
    """The one episode loop (render, eval, notebooks): play world seed ``seed`` to its end (or ``max_steps``)
    with ``controller``, timing the controller and the world apart. ``record``: a FrameState per step;
    ``trajectory``: the compact :class:`Trajectory` (what the replay page, GIF and wait maps draw). Neither
    changes the episode."""
    world = episode_world(env_config, seed)
    frames = [world.frame_state(0)] if record else []
    recorder = TrajectoryRecorder(world) if trajectory else None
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
        if recorder is not None:
            recorder.step(world, result)
        if result.episode_over[0]:
            (metrics,) = world.pop_finished()
            return PlayedEpisode(metrics, frames, decide, step, recorder and recorder.finish(world))
    return PlayedEpisode(None, frames, decide, step, recorder and recorder.finish(world))


def run_episode(env_config: EnvConfig, controller: Controller, seed: int = 0, max_steps: int | None = None,
                record: bool = False) -> tuple[EpisodeMetrics | None, list[Any]]:
    """:func:`play`, as (metrics or None if cut by max_steps, frames)."""
    played = play(env_config, controller, seed, max_steps=max_steps, record=record)
    return played.metrics, played.frames


OUTPUT_SUFFIXES = (".gif", ".svg", ".html")


def check_output(output: str) -> Path:
    out = Path(output)
    if out.suffix.lower() not in OUTPUT_SUFFIXES:
        raise ConfigError(f"--output {output!r}: expected a file name ending in {', '.join(OUTPUT_SUFFIXES)} "
                          "(.html: the interactive replay page)")
    return out


def write_episode(trajectory: Trajectory, out: Path, title: str, facts: dict[str, Any], fps: float = 8,
                  cell_px: int | None = None) -> None:
    """``trajectory`` as the replay page, a GIF or an SVG, by ``out``'s suffix."""
    from ..world.render import save_gif
    from ..world.render_svg import save_svg

    suffix = out.suffix.lower()
    try:
        if suffix == ".html":
            from ..world.replay import save_replay

            save_replay(trajectory, out, title=title, facts=facts)
        elif suffix == ".gif":
            save_gif(list(trajectory.frame_states()), out, fps=fps, cell_px=cell_px, caption=True)
        else:
            save_svg(list(trajectory.frame_states()), out, fps=fps, cell_px=cell_px)
    except ValueError as error:
        raise MapperError(f"render: {error}") from None


def summary(metrics: EpisodeMetrics | None) -> str:
    if metrics is None:
        return "cut by --steps"
    return (f"success {metrics.success_rate:.2f}, collisions {metrics.collision_rate:.2f} "
            f"({metrics.collisions_static} static, {metrics.collisions_agent} agent, {metrics.collisions_dynamic} "
            f"dynamic), steps {metrics.steps}")

