"""Task sampling: where agents start, where their goals are, where dynamic obstacles start.

Rules (paper, Training Details; code notes, 'World'): goals are distinct free cells; each start lies within a
square window of +/- ``goal_range`` cells around its goal (None = anywhere), on a free cell of the same
connected region (so a path exists on the static map), distinct from every other start and from every goal;
dynamic obstacles start on free cells not taken by agents. Pure numpy; the generator is explicit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import MapError


@dataclass(frozen=True)
class Task:
    """One episode's placement. Cells are (row, col); ``dynamic_cooperative`` None = drawn by share."""

    agent_starts: np.ndarray
    agent_goals: np.ndarray
    dynamic_starts: np.ndarray
    dynamic_cooperative: np.ndarray | None = None

    def __post_init__(self) -> None:
        for name in ("agent_starts", "agent_goals", "dynamic_starts"):
            value = np.asarray(getattr(self, name), dtype=np.int64).reshape(-1, 2)
            object.__setattr__(self, name, value)
        if self.agent_starts.shape != self.agent_goals.shape:
            raise MapError(f"task: agent_starts has {len(self.agent_starts)} cells but agent_goals has "
                           f"{len(self.agent_goals)}; expected one goal per agent")
        if self.dynamic_cooperative is not None:
            coop = np.asarray(self.dynamic_cooperative, dtype=bool).reshape(-1)
            if len(coop) != len(self.dynamic_starts):
                raise MapError(f"task: dynamic_cooperative has {len(coop)} entries for "
                               f"{len(self.dynamic_starts)} dynamic obstacles")
            object.__setattr__(self, "dynamic_cooperative", coop)

    def validate(self, obstacles: np.ndarray, labels: np.ndarray) -> None:
        """Raise MapError unless every cell is a free in-map cell, no two entities share a cell, goals are
        distinct and every agent's goal is reachable from its start."""
        height, width = obstacles.shape
        for name in ("agent_starts", "agent_goals", "dynamic_starts"):
            cells = getattr(self, name)
            for index, (r, c) in enumerate(cells):
                if not (0 <= r < height and 0 <= c < width):
                    raise MapError(f"task: {name}[{index}] = (row {r}, col {c}) is outside the "
                                   f"{height}x{width} map")
                if obstacles[r, c]:
                    raise MapError(f"task: {name}[{index}] = (row {r}, col {c}) is on a static obstacle")
        occupied = [tuple(c) for c in self.agent_starts] + [tuple(c) for c in self.dynamic_starts]
        if len(set(occupied)) != len(occupied):
            raise MapError("task: two entities start on the same cell; expected distinct starts")
        goals = [tuple(c) for c in self.agent_goals]
        if len(set(goals)) != len(goals):
            raise MapError("task: two agents share a goal; expected distinct goals")
        for index, ((sr, sc), (gr, gc)) in enumerate(zip(self.agent_starts, self.agent_goals, strict=True)):
            if labels[sr, sc] != labels[gr, gc]:
                raise MapError(f"task: agent {index}'s goal (row {gr}, col {gc}) cannot be reached from its start "
                               f"(row {sr}, col {sc}) on the static map")


def sample_task(obstacles: np.ndarray, labels: np.ndarray, num_agents: int, num_dynamic: int,
                goal_range: int | None, rng: np.random.Generator, max_tries: int = 200) -> Task:
    """Draw a task by the rules in the module docstring; MapError when it cannot be placed."""
    height, width = obstacles.shape
    free = np.flatnonzero(~obstacles.reshape(-1))
    if num_agents + num_dynamic > len(free):
        raise MapError(f"task: {num_agents} agents + {num_dynamic} dynamic obstacles need as many free cells, "
                       f"the map has {len(free)}")
    # Cells in regions of size 1 can hold no task (start != goal); prefer goals with room for a start.
    flat_labels = labels.reshape(-1)
    region_size = np.bincount(flat_labels[free], minlength=flat_labels.max() + 1)
    candidates = free[region_size[flat_labels[free]] >= 2]
    if len(candidates) < num_agents:
        raise MapError(f"task: {num_agents} agents need goals in regions of at least 2 free cells; the map has "
                       f"{len(candidates)} such cells")
    taken = np.zeros(height * width, dtype=bool)  # goals and starts
    goals = np.empty((num_agents, 2), dtype=np.int64)
    starts = np.empty((num_agents, 2), dtype=np.int64)
    goal_cells = rng.choice(candidates, size=num_agents, replace=False)
    taken[goal_cells] = True
    for i in range(num_agents):
        for _ in range(max_tries):
            g = int(goal_cells[i])
            s = _draw_start(g, labels, taken, goal_range, rng, free)
            if s >= 0:
                break
            # No start fits: move this goal to another unused cell and try again.
            taken[g] = False
            unused = candidates[~taken[candidates]]
            if len(unused) == 0:
                break
            goal_cells[i] = rng.choice(unused)
            taken[goal_cells[i]] = True
        else:
            s = -1
        if s < 0:
            raise MapError(f"task: cannot place agent {i}: no free start within goal_range={goal_range} of any "
                           f"goal after {max_tries} tries ({num_agents} agents on {len(free)} free cells)")
        taken[s] = True
        goals[i] = divmod(int(goal_cells[i]), width)
        starts[i] = divmod(s, width)
    occupied = np.zeros(height * width, dtype=bool)
    occupied[starts[:, 0] * width + starts[:, 1]] = True
    rest = free[~occupied[free]]
    dynamic = rng.choice(rest, size=num_dynamic, replace=False)
    dynamic_starts = np.stack(np.divmod(dynamic, width), axis=1).astype(np.int64).reshape(-1, 2)
    return Task(starts, goals, dynamic_starts)


def _draw_start(goal: int, labels: np.ndarray, taken: np.ndarray, goal_range: int | None,
                rng: np.random.Generator, free: np.ndarray | None = None) -> int:
    height, width = labels.shape
    gr, gc = divmod(goal, width)
    label = labels[gr, gc]
    if goal_range is None and free is not None:
        # Rejection sampling over the free cells: cheap on large maps, exact (uniform over the region).
        flat = labels.reshape(-1)
        for cell in rng.choice(free, size=32):
            if flat[cell] == label and not taken[cell]:
                return int(cell)
    if goal_range is None:
        r0, r1, c0, c1 = 0, height, 0, width
    else:
        r0, r1 = max(0, gr - goal_range), min(height, gr + goal_range + 1)
        c0, c1 = max(0, gc - goal_range), min(width, gc + goal_range + 1)
    window = (labels[r0:r1, c0:c1] == label) & ~taken.reshape(height, width)[r0:r1, c0:c1]
    rows, cols = np.nonzero(window)
    if len(rows) == 0:
        return -1
    pick = int(rng.integers(len(rows)))
    return int((rows[pick] + r0) * width + cols[pick] + c0)
