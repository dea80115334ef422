"""One recorded episode: where every agent and dynamic obstacle was at every step, and what happened.

The replay page (:mod:`mapper_pbt.world.replay`), the GIF and SVG of ``mapper-pbt render`` and the report's
wait heat maps all read a :class:`Trajectory`; a :class:`TrajectoryRecorder` writes one while an episode is
played (``episode.play(..., trajectory=True)``)::

    recorder = TrajectoryRecorder(world)          # frame 0: the state right after the reset
    while not over:
        result = world.step(controller(world))
        recorder.step(world, result)              # frame t + 1, and the collisions of step t -> t + 1
    trajectory = recorder.finish(world)

Frame t is the state after t steps (t = 0 .. steps). Positions are (row, col) cells; an agent that left the
map (``world.done_agents: disappear``) is at (-1, -1). A collision of step t (the move from frame t - 1 to
frame t) is the row (t, agent, kind, action): the agent stayed where it was, kind 1 static, 2 agent, 3
dynamic (``COLLISION_KINDS``), and ``action`` is the move it tried. An agent *waits* in step t when it had
not arrived by frame t - 1 and is in the same cell at frame t (by choice or blocked).

Reference paths are kept as versions: (agent, first frame, cells); a path the guidance does not change is one
version from frame 0. This module imports numpy only.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from .actions import ACTION_DELTAS

#: Kinds of the ``collisions`` rows, as the world's ``StepResult.collision`` codes them.
COLLISION_KINDS = {1: "static", 2: "agent", 3: "dynamic"}


@dataclass(frozen=True, eq=False)
class PathVersion:
    """Agent ``agent``'s reference path from frame ``first_frame`` on (until its next version)."""

    agent: int
    first_frame: int
    cells: np.ndarray  # int[L, 2]


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A played episode, frame by frame (module doc). Arrays are read-only."""

    obstacles: np.ndarray  # bool[H, W]
    agent_pos: np.ndarray  # int16[T + 1, N, 2]; (-1, -1): off the map (a done agent that disappeared)
    agent_goal: np.ndarray  # int16[N, 2]
    arrival: np.ndarray  # int64[N]: the frame at which the agent was first on its goal, -1 if never
    dynamic_pos: np.ndarray  # int16[T + 1, D, 2]
    dynamic_cooperative: np.ndarray  # bool[D]: False = a blind (non-cooperative) obstacle
    waypoints: np.ndarray  # int16[T + 1, N, 2]; (-1, -1): none
    paths: tuple[PathVersion, ...]  # empty without guidance
    collisions: np.ndarray  # int64[K, 4]: (step, agent, kind, action)

    def __post_init__(self) -> None:
        for name in ("obstacles", "agent_pos", "agent_goal", "arrival", "dynamic_pos", "dynamic_cooperative",
                     "waypoints", "collisions"):
            getattr(self, name).setflags(write=False)

    @property
    def steps(self) -> int:
        return self.agent_pos.shape[0] - 1

    @property
    def num_agents(self) -> int:
        return self.agent_pos.shape[1]

    @property
    def num_dynamic(self) -> int:
        return self.dynamic_pos.shape[1]

    @property
    def shape(self) -> tuple[int, int]:
        return self.obstacles.shape

    def done(self) -> np.ndarray:
        """bool[T + 1, N]: on its goal (arrived) at frame t."""
        frames = np.arange(self.steps + 1)[:, None]
        return (self.arrival[None, :] >= 0) & (frames >= self.arrival[None, :])

    def success_over_time(self) -> np.ndarray:
        """float[T + 1]: the share of agents arrived by frame t (the last one is the row's success rate)."""
        return self.done().mean(axis=1) if self.num_agents else np.zeros(self.steps + 1)

    def waiting(self) -> np.ndarray:
        """bool[T, N]: agent i waited in step t + 1 (module doc)."""
        done = self.done()
        stayed = (self.agent_pos[1:] == self.agent_pos[:-1]).all(axis=2)
        return stayed & ~done[:-1] & (self.agent_pos[:-1, :, 0] >= 0)

    def waiting_steps(self) -> np.ndarray:
        """int[N]: each agent's steps waited."""
        return self.waiting().sum(axis=0)

    def wait_map(self) -> np.ndarray:
        """int[H, W]: agent-steps waited in each cell (the report's heat map)."""
        heat = np.zeros(self.shape, dtype=np.int64)
        waited = self.waiting()
        cells = self.agent_pos[:-1][waited]
        np.add.at(heat, (cells[:, 0], cells[:, 1]), 1)
        return heat

    def collision_counts(self) -> np.ndarray:
        """int[N, 3]: each agent's collisions by kind (static, agent, dynamic)."""
        counts = np.zeros((self.num_agents, 3), dtype=np.int64)
        if len(self.collisions):
            np.add.at(counts, (self.collisions[:, 1], self.collisions[:, 2] - 1), 1)
        return counts

    def collision_cells(self) -> np.ndarray:
        """int[K, 2]: the cell each collision's agent tried to enter (its cell + its action's move)."""
        if not len(self.collisions):
            return np.zeros((0, 2), dtype=np.int64)
        step, agent, action = self.collisions[:, 0], self.collisions[:, 1], self.collisions[:, 3]
        return self.agent_pos[step - 1, agent].astype(np.int64) + ACTION_DELTAS[action]

    def path_at(self, agent: int, frame: int) -> np.ndarray | None:
        """Agent ``agent``'s reference path at ``frame`` (None without guidance)."""
        found = None
        for version in self.paths:
            if version.agent == agent and version.first_frame <= frame:
                found = version.cells
        return found

    def frame_states(self) -> Iterator[object]:
        """A :class:`~mapper_pbt.world.render.FrameState` per frame (for the GIF and the SVG)."""
        from .render import FrameState

        done = self.done()
        current: list[np.ndarray | None] = [None] * self.num_agents
        versions = sorted(self.paths, key=lambda v: v.first_frame)
        at = 0
        for t in range(self.steps + 1):
            while at < len(versions) and versions[at].first_frame <= t:
                current[versions[at].agent] = versions[at].cells
                at += 1
            visible = self.agent_pos[t, :, 0] >= 0
            paths = None if not self.paths else [p if p is not None else np.zeros((0, 2), np.int64)
                                                 for p in current]
            yield FrameState(self.obstacles, np.where(visible[:, None], self.agent_pos[t], 0).astype(np.int64),
                             self.agent_goal.astype(np.int64), done[t], self.dynamic_pos[t].astype(np.int64),
                             self.dynamic_cooperative, paths=paths, waypoints=self.waypoints[t].astype(np.int64),
                             step=t, agent_visible=visible)


class TrajectoryRecorder:
    """Records world ``b`` of a BatchedWorld step by step into a :class:`Trajectory` (module doc)."""

    def __init__(self, world, b: int = 0) -> None:
        self.b = b
        (height, width) = world.map_shape[b]
        self.obstacles = np.array(world.maps[b].obstacles[:height, :width], dtype=bool)
        self.goal = world.agent_goal[b].astype(np.int16)
        self.cooperative = world.dyn_cooperative[b].copy()
        self.guided = bool(world.config.guidance.enabled)
        self.agents: list[np.ndarray] = []
        self.dynamic: list[np.ndarray] = []
        self.waypoints: list[np.ndarray] = []
        self.collisions: list[np.ndarray] = []
        self.paths: list[PathVersion] = []
        self._last_paths: list[np.ndarray] = []
        self._frame(world)

    def _frame(self, world) -> None:
        b = self.b
        agents = world.agent_pos[b].astype(np.int16)
        agents[~world.agent_visible[b]] = -1
        self.agents.append(agents)
        self.dynamic.append(world.dyn_pos[b].astype(np.int16))
        self.waypoints.append(world.waypoint[b].astype(np.int16))
        if not self.guided:
            return
        frame = len(self.agents) - 1
        for i in range(world.num_agents):
            cells = world.path[b, i, : world.path_len[b, i]]
            if frame == 0 or not np.array_equal(cells, self._last_paths[i]):
                copy = cells.astype(np.int16)
                copy.setflags(write=False)
                if frame == 0:
                    self._last_paths.append(copy)
                else:
                    self._last_paths[i] = copy
                self.paths.append(PathVersion(i, frame, copy))

    def step(self, world, result) -> None:
        """After ``world.step``: the new frame and the collisions of that step."""
        n = world.num_agents
        kinds = np.asarray(result.collision).reshape(-1)[self.b * n : (self.b + 1) * n]
        hit = np.flatnonzero(kinds)
        if len(hit):
            step = len(self.agents)
            self.collisions.append(np.stack([np.full(len(hit), step), hit, kinds[hit].astype(np.int64),
                                             world.actions[self.b, hit]], axis=1).astype(np.int64))
        self._frame(world)

    def finish(self, world) -> Trajectory:
        arrival = world.reach_time[self.b].astype(np.int64).copy()
        collisions = np.concatenate(self.collisions) if self.collisions else np.zeros((0, 4), dtype=np.int64)
        return Trajectory(self.obstacles, np.stack(self.agents), self.goal, arrival, np.stack(self.dynamic),
                          self.cooperative, np.stack(self.waypoints), tuple(self.paths), collisions)
