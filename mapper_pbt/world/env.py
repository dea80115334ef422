"""The PettingZoo ``ParallelEnv`` of the MAPPER world: one :class:`~mapper_pbt.world.BatchedWorld` with one
world inside, so it gives exactly the batched core's results for the same seed.

    env = parallel_env(map="20_20", num_agents=4, num_dynamic=10, seed=0)
    observations, infos = env.reset()
    while env.agents:
        actions = {agent: policy(observations[agent]) for agent in env.agents}
        observations, rewards, terminations, truncations, infos = env.step(actions)

Agents are named ``agent_0`` ... ``agent_{N-1}``. An agent that reaches its goal is terminated (it stays on the
goal cell, visible, unless ``done_agents='disappear'``); at the time limit the rest are truncated. Infos give
per agent ``position`` and ``goal`` as (x, y) = (column, row), ``reached_goal`` (the sparse signal, apart
from the shaped reward) and ``events`` (moved, collided, collision kind).
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from ..config import EnvConfig, env_config_from_kwargs
from .actions import NUM_ACTIONS
from .batched import BatchedWorld
from .views import COLLISION_KINDS

#: Channel 1 adds one fading mark per past step on a cell: with the default trails its minimum is
#: 0 - (0.8 + 0.7 + 0.6) = -2.1; the bound below is computed from the configured trails.
IMAGE_HIGH = 1.0


class MapperParallelEnv(ParallelEnv):
    metadata = {"name": "mapper_v0", "render_modes": ["rgb_array"], "is_parallelizable": True}

    def __init__(self, config: EnvConfig, seed: int = 0, render_mode: str | None = None) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode = {render_mode!r}: expected None or 'rgb_array'")
        self.config = config
        self.render_mode = render_mode
        self._seed = int(seed)
        self.world = BatchedWorld(config, num_worlds=1, seed=self._seed, auto_reset=False)
        self.possible_agents = [f"agent_{i}" for i in range(config.world.num_agents)]
        self.agents: list[str] = []
        self._index = {name: i for i, name in enumerate(self.possible_agents)}
        o = config.observation
        low = -1.0 - sum(max(abs(a), abs(d)) for a, d in zip(o.agent_trail, o.dynamic_trail, strict=True))
        self._observation_space = spaces.Dict({
            "image": spaces.Box(low, IMAGE_HIGH, config.observation.image_shape, np.float32),
            "vector": spaces.Box(-np.inf, np.inf, (3,), np.float32),
        })
        self._action_space = spaces.Discrete(NUM_ACTIONS)

    @functools.cache  # noqa: B019 - PettingZoo requires the very same object per agent
    def observation_space(self, agent: str) -> spaces.Space:
        return self._observation_space

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Space:
        return self._action_space

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._seed = int(seed)
            self.world.seeds[0] = self._seed
            self.world.episode_index[0] = 0
        self.world.reset()
        self.agents = list(self.possible_agents)
        return self._observations(self.agents), self._infos(self.agents)

    def step(self, actions: dict[str, int]):
        if not self.agents:
            raise RuntimeError("step() on a finished episode: call reset() first")
        live = list(self.agents)
        for agent in actions:
            if agent not in self._index:
                raise KeyError(f"actions: unknown agent {agent!r}; expected one of {self.possible_agents}")
        acts = np.zeros(self.world.num_agents, dtype=np.int64)
        for agent in live:
            acts[self._index[agent]] = int(actions.get(agent, 0))
        result = self.world.step(acts)
        over = bool(result.episode_over[0])
        rewards = {a: float(result.reward[self._index[a]]) for a in live}
        terminations = {a: bool(result.reached[self._index[a]]) for a in live}
        truncations = {a: over and not terminations[a] for a in live}
        observations = self._observations(live)
        infos = self._infos(live)
        self.agents = [a for a in live if not (terminations[a] or truncations[a])]
        return observations, rewards, terminations, truncations, infos

    def _observations(self, agents: list[str]) -> dict[str, dict[str, np.ndarray]]:
        w = self.world
        return {a: {"image": w.images[self._index[a]].copy(), "vector": w.vectors[self._index[a]].copy()}
                for a in agents}

    def _infos(self, agents: list[str]) -> dict[str, dict[str, Any]]:
        w = self.world
        infos = {}
        for a in agents:
            i = self._index[a]
            kind = int(w.collision[0, i])
            infos[a] = {
                "position": (int(w.agent_pos[0, i, 1]), int(w.agent_pos[0, i, 0])),
                "goal": (int(w.agent_goal[0, i, 1]), int(w.agent_goal[0, i, 0])),
                "waypoint": (int(w.waypoint[0, i, 1]), int(w.waypoint[0, i, 0])),
                "reached_goal": bool(w.reached[0, i]),
                "events": {"moved": bool(w.moved[0, i]), "collided": kind != 0,
                           "collision": "none" if kind == 0 else COLLISION_KINDS[kind - 1],
                           "reached_goal": bool(w.reached[0, i])},
            }
        return infos

    def episode_metrics(self):
        """Metrics of the episodes finished since the last call (see EpisodeMetrics)."""
        return self.world.pop_finished()

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        from .render import render_frame

        return render_frame(self.world.frame_state(0))

    def state(self) -> np.ndarray:
        """A global view: channel 0 of the full map (obstacles -1, free 1, agents 0.5, dynamic 0)."""
        w = self.world
        grid = np.where(w.maps[0].obstacles, -1.0, 1.0).astype(np.float32)
        grid[w.dyn_pos[0, :, 0], w.dyn_pos[0, :, 1]] = 0.0
        vis = w.agent_visible[0]
        grid[w.agent_pos[0, vis, 0], w.agent_pos[0, vis, 1]] = 0.5
        return grid

    def close(self) -> None:
        pass


def parallel_env(seed: int = 0, render_mode: str | None = None, config: EnvConfig | None = None,
                 **options: Any) -> MapperParallelEnv:
    """The MAPPER world as a PettingZoo ParallelEnv.

    ``options`` are the config tree's world fields (``map``, ``num_agents``, ``num_dynamic``, ``goal_range``,
    ...) and, flat or as section dicts, its ``observation``, ``guidance`` and ``reward`` fields. A full
    ``config`` (EnvConfig) may be given instead.
    """
    if config is None:
        config = env_config_from_kwargs(**options)
    elif options:
        raise ValueError(f"parallel_env: give either config or options, not both (options: {sorted(options)})")
    return MapperParallelEnv(config, seed=seed, render_mode=render_mode)
