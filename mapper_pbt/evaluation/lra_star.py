"""LRA*, the paper's planning baseline (Experiment Settings): local repair with D* Lite, plus a coordinator.

"Each LRA* agent takes into account local observation, updates the cost map accordingly, and searches for a
route to the destination. Then, a coordinator that has access to every agent's future plan resolves
conflicts between agents." The paper replaces A* by D* Lite, so the repair is incremental. Call sequence::

    controller = LRAStarController(env_config)
    world.reset()
    while not over:
        actions = controller(world)              # [B*N]; a controller as in mapper_pbt.evaluation.episode; it reads
                                                 # each world through world.view(b), read-only
        world.step(actions)

What one call does, for each world b::

    a new episode (view.step == 0, or another world / seed / episode index):
        one DStarLite(static cost map, start, goal) per agent; every agent's overlay is empty
    for each agent i that is not done:                          (done agents wait; the world ignores them)
        overlay_i = costs of the entities i sees now, of its own trail, of the cell it gave up on (below)
        planner.move_start(pos_i); planner.update_costs(cells whose overlay changed); compute
        proposal_i = planner.next_cell()                         (None: at the goal or cut off -> wait)
    coordinate_moves(positions, proposals, occupied now, priority): conflicting movers wait
    an agent blocked `patience` steps in a row jams the cell it waits for; after `side_step_after`, it
        side-steps to a random free neighbour

The agent's own cost map is the static map (obstacles impassable) plus an overlay (``LRAStarOptions``):

* what it sees now, within ``view_radius`` (the square of its observation image): a dynamic obstacle 20,
  an agent 500 (moving or done on its goal) -- the authors' code's costs. Finite, so a crowd is avoided when
  a way round exists and crossed when none does. A cell that left the view reverts to its static cost:
  what moved there has moved on (the authors' obstacle planners keep stale marks instead).
* its own trail, the last 16 cells it stood on: +10 each. Without it an agent and a cooperative obstacle
  that makes way for it can dance for ever (the agent sees the obstacle on its path, turns back, the
  obstacle moves, the path is clear, the agent turns again, the obstacle comes back...); with it turning
  back must be worth 10 steps.
* a jammed cell: 1e6 for 20 steps, so an agent that waited 3 steps for a cell plans round it and keeps to
  the new route (the world's obstacles give up a goal after 10 steps without progress, much the same).

Measured on the paper's 60x65 hard map, 130 agents and 140 obstacles, 10 seeded episodes (success rate):
no trail 0.876; trail 16 cells x +10: 0.954 (the default); 32 cells x +10: 0.958; the default without jams
and side-steps: 0.936. Marking the 8 cells around the agent closed whenever an entity is there (the world
blocks those moves this step) did not help: it feeds the dance above.

The coordinator sees every agent's proposed next cell, not the dynamic obstacles' (they are not
cooperative), and applies the world's rules to the agents before they act: in priority order a mover
claims its target unless the target is occupied now (the world blocks a move into a cell occupied at the
previous step whoever leaves it, which also rules out swaps), already claimed, or the move crosses a
claimed diagonal move; the loser waits. A waiting agent stays in a cell that is occupied and so closed to
everyone, so one pass is final and no two agents ever meet. Priority: agents blocked longest first (a
blocked agent is not starved), ties in a random order drawn per step from the controller's generator,
seeded by (seed, world seed, episode index). A side-step (Silver 2005's "agitation" of LRA*, which breaks
the deadlock of two agents waiting for each other) goes through the same coordinator, last in line.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..config import EnvConfig
from ..seeds import lra_star_rng
from ..world.actions import ACTION_DELTAS
from ..world.planners.astar import move_cost
from ..world.planners.dstar_lite import DStarLite
from ..world.views import WorldView

#: action index of each (d_row, d_col), stored at (d_row + 1) * 3 + (d_col + 1).
_ACTION_OF = np.zeros(9, dtype=np.int64)
for _action, (_dr, _dc) in enumerate(ACTION_DELTAS):
    _ACTION_OF[(_dr + 1) * 3 + (_dc + 1)] = _action


@dataclass(frozen=True)
class LRAStarOptions:
    """The costs an LRA* agent gives to what it sees, and its agitation (module doc)."""

    dynamic_cost: float = 20.0  # the authors' code: a dynamic obstacle costs 20
    agent_cost: float = 500.0  # the authors' code: an agent costs 500
    done_agent_cost: float = 500.0  # an agent sitting on its goal (it never moves again)
    trail_length: int = 16  # the agent's own last cells that cost extra (0 = none; module doc)
    trail_cost: float = 10.0  # extra cost of a trail cell: turning back must be worth 10 steps
    patience: int = 3  # blocked steps in a row before the cell waited for is jammed (0 = never)
    jam_cost: float = 1e6  # cost of a jammed cell: closed, but finite so that a plan always exists
    jam_memory: int = 20  # steps a jammed cell keeps its cost (commitment to the detour)
    side_step_after: int = 8  # blocked steps in a row before a random side-step (0 = never)
    view_radius: int | None = None  # None = the observation's view radius (the paper: 7)

    def __post_init__(self) -> None:
        for name in ("dynamic_cost", "agent_cost", "done_agent_cost", "jam_cost"):
            value = getattr(self, name)
            if not 1.0 <= value < np.inf:
                raise ValueError(f"LRAStarOptions.{name} = {value!r}: expected a finite cost >= 1")
        if not 0.0 <= self.trail_cost < np.inf:
            raise ValueError(f"LRAStarOptions.trail_cost = {self.trail_cost!r}: expected a finite cost >= 0")
        for name in ("trail_length", "patience", "jam_memory", "side_step_after"):
            if getattr(self, name) < 0:
                raise ValueError(f"LRAStarOptions.{name} = {getattr(self, name)!r}: expected >= 0")
        if self.view_radius is not None and self.view_radius < 1:
            raise ValueError(f"LRAStarOptions.view_radius = {self.view_radius!r}: expected >= 1 or None")


def coordinate_moves(positions: np.ndarray, targets: np.ndarray, occupied: np.ndarray,
                     order: np.ndarray) -> np.ndarray:
    """The coordinator: resolve conflicts between agents' proposed next cells; losers wait.

    ``positions``, ``targets``: int [N, 2] (row, col), a target equal to the position means wait (targets
    are king's moves). ``occupied``: bool [H, W], the cells held by any entity now. ``order``: agent
    indices, highest priority first (agents left out wait). Returns the final targets [N, 2]: a mover keeps
    its target unless that cell is occupied now, was claimed by a mover before it, or its diagonal move
    crosses a claimed diagonal move (the two share a midpoint). The result has distinct cells, no swaps and
    no crossings (module doc)."""
    final = np.array(positions, dtype=np.int64, copy=True)
    pos = final.tolist()
    tgt = np.asarray(targets, dtype=np.int64).tolist()
    claimed: set[tuple[int, int]] = set()
    moves: dict[tuple[int, int], tuple[int, int]] = {}  # from cell -> to cell of every claimed mover
    for i in np.asarray(order, dtype=np.int64).tolist():
        pr, pc = pos[i]
        tr, tc = tgt[i]
        if pr == tr and pc == tc:
            continue
        if occupied[tr, tc] or (tr, tc) in claimed:
            continue
        dr, dc = tr - pr, tc - pc
        if dr and dc and (moves.get((pr, pc + dc)) == (pr + dr, pc)
                          or moves.get((pr + dr, pc)) == (pr, pc + dc)):
            continue
        claimed.add((tr, tc))
        moves[(pr, pc)] = (tr, tc)
        final[i, 0], final[i, 1] = tr, tc
    return final


@dataclass
class _Episode:
    """One world's planners for the episode it is in."""

    key: tuple[int, int, int]
    planners: list[DStarLite | None]
    overlay: list[np.ndarray]  # per agent: flat cells whose cost differs from the static map
    blocked: np.ndarray  # per agent: steps in a row it wanted to move and could not
    jam_cell: np.ndarray  # per agent: flat cell it gave up waiting for (-1: none)
    jam_left: np.ndarray  # per agent: steps the jam still holds
    trail: np.ndarray  # [N, trail_length] the agent's last flat cells (-1: none yet), newest first
    rng: np.random.Generator
    stamp: np.ndarray = field(repr=False)  # scratch [H * W] for set differences
    stamp_value: int = 0


class LRAStarController:
    """The LRA* controller (module doc): ``controller(world) -> actions [B*N]`` (``act`` is the same)."""

    def __init__(self, env_config: EnvConfig, options: LRAStarOptions | None = None, seed: int = 0) -> None:
        self.env_config = env_config
        self.options = options or LRAStarOptions()
        radius = self.options.view_radius
        self.view_radius = env_config.observation.view_radius if radius is None else radius
        self.seed = int(seed)
        self._episodes: dict[int, _Episode] = {}
        #: Seconds spent observing (cost overlays), planning (D* Lite) and coordinating, over all calls.
        self.timings = {"observe": 0.0, "plan": 0.0, "coordinate": 0.0}

    def act(self, world) -> np.ndarray:
        return self(world)

    def __call__(self, world) -> np.ndarray:
        actions = np.zeros((world.num_worlds, world.num_agents), dtype=np.int64)
        for b in range(world.num_worlds):
            actions[b] = self._act_world(world.view(b), b)
        return actions.reshape(-1)

    # ------------------------------------------------------------------ one world
    def _episode(self, world: WorldView, b: int) -> _Episode:
        key = (world.world_id, world.seed, world.episode)
        episode = self._episodes.get(b)
        if episode is not None and episode.key == key and world.step != 0:
            return episode
        planners: list[DStarLite | None] = []
        for i in range(world.num_agents):
            start = tuple(int(v) for v in world.agent_pos[i])
            goal = tuple(int(v) for v in world.agent_goal[i])
            planners.append(DStarLite(world.cost, start, goal, corner_cutting=world.corner_cutting))
        rng = lra_star_rng(self.seed, key[1], key[2])
        n = world.num_agents
        episode = _Episode(key, planners, [np.zeros(0, dtype=np.int64)] * n, np.zeros(n, dtype=np.int64),
                           np.full(n, -1, dtype=np.int64), np.zeros(n, dtype=np.int64),
                           np.full((n, self.options.trail_length), -1, dtype=np.int64), rng,
                           np.zeros(world.height * world.width, dtype=np.int64))
        self._episodes[b] = episode
        return episode

    def _overlays(self, world: WorldView, active: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every active agent's seen cells and their costs: (flat cells, costs, offsets [N + 1]), grouped by
        agent. One vectorised crop of the occupancy grid for all agents."""
        opt = self.options
        height, width, radius = world.height, world.width, self.view_radius
        occ = world.occupancy
        pos = world.agent_pos
        offsets = np.arange(-radius, radius + 1)
        rows = pos[:, 0, None] + offsets  # [N, V]
        cols = pos[:, 1, None] + offsets
        codes = occ[np.clip(rows, 0, height - 1)[:, :, None], np.clip(cols, 0, width - 1)[:, None, :]]
        inside = ((rows >= 0) & (rows < height))[:, :, None] & ((cols >= 0) & (cols < width))[:, None, :]
        own = np.arange(1, world.num_agents + 1)[:, None, None]
        seen = (codes != 0) & (codes != own) & inside & active[:, None, None]
        agent, y, x = np.nonzero(seen)  # sorted by agent
        code = codes[agent, y, x]
        done = world.agent_done
        costs = np.where(code < 0, opt.dynamic_cost,
                         np.where(done[np.maximum(code, 1) - 1], opt.done_agent_cost, opt.agent_cost))
        cells = (pos[agent, 0] + y - radius) * width + (pos[agent, 1] + x - radius)
        bounds = np.zeros(world.num_agents + 1, dtype=np.int64)
        np.cumsum(np.bincount(agent, minlength=world.num_agents), out=bounds[1:])
        return cells, costs.astype(np.float64), bounds

    def _act_world(self, world: WorldView, b: int) -> np.ndarray:
        t0 = time.perf_counter()
        episode = self._episode(world, b)
        width = world.width
        done = world.agent_done
        active = ~done
        cells, costs, bounds = self._overlays(world, active)
        static = world.cost.reshape(-1)
        t1 = time.perf_counter()
        positions = world.agent_pos.copy()
        targets = positions.copy()
        for i in np.flatnonzero(active).tolist():
            planner = episode.planners[i]
            new, new_costs = self._agent_overlay(episode, i, cells[bounds[i] : bounds[i + 1]],
                                                 costs[bounds[i] : bounds[i + 1]],
                                                 int(positions[i, 0] * width + positions[i, 1]), static)
            old = episode.overlay[i]
            episode.stamp_value += 1
            episode.stamp[new] = episode.stamp_value
            stale = old[episode.stamp[old] != episode.stamp_value]
            planner.move_start((positions[i, 0], positions[i, 1]))
            if len(new) or len(stale):
                changed = np.concatenate((new, stale))
                planner.update_costs(np.stack(np.divmod(changed, width), axis=1),
                                     np.concatenate((new_costs, static[stale])))
            episode.overlay[i] = new
            step = planner.next_cell()  # computes first
            if step is not None:
                targets[i] = step
        for i in np.flatnonzero(done).tolist():
            episode.planners[i] = None  # done for good: free its arrays
        t2 = time.perf_counter()
        actions = self._coordinate(world, episode, positions, targets, active)
        self.timings["observe"] += t1 - t0
        self.timings["plan"] += t2 - t1
        self.timings["coordinate"] += time.perf_counter() - t2
        return actions

    def _agent_overlay(self, episode: _Episode, i: int, cells: np.ndarray, costs: np.ndarray, here: int,
                       static: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Agent i's overlay: the seen cells, then its trail where nothing is seen, then its jammed cell."""
        opt = self.options
        if opt.trail_length:
            trail = episode.trail[i]
            if trail[0] != here:  # it moved: push its new cell
                trail[1:] = trail[:-1].copy()
                trail[0] = here
            back = np.unique(trail[1:][trail[1:] >= 0])
            back = back[~np.isin(back, cells)]
            if len(back):
                cells = np.concatenate((cells, back))
                costs = np.concatenate((costs, static[back] + opt.trail_cost))
        if episode.jam_left[i] > 0:
            episode.jam_left[i] -= 1
            jam = episode.jam_cell[i]
            keep = cells != jam
            cells = np.append(cells[keep], jam)
            costs = np.append(costs[keep], opt.jam_cost)
        return cells, costs

    def _coordinate(self, world: WorldView, episode: _Episode, positions: np.ndarray, targets: np.ndarray,
                    active: np.ndarray) -> np.ndarray:
        width = world.width
        occupied = world.occupancy != 0
        wants = active & np.any(targets != positions, axis=1)
        # Longest-blocked first, ties in a fresh random order: lexsort's last key is the primary one.
        order = np.lexsort((episode.rng.random(len(positions)), -episode.blocked))
        order = order[wants[order]]
        final = coordinate_moves(positions, targets, occupied, order)
        moving = np.any(final != positions, axis=1)
        stuck = wants & ~moving
        episode.blocked = np.where(stuck, episode.blocked + 1, 0)
        patience = self.options.patience
        if patience:
            jammed = np.flatnonzero(episode.blocked == patience)
            episode.jam_cell[jammed] = targets[jammed, 0] * width + targets[jammed, 1]
            episode.jam_left[jammed] = self.options.jam_memory
        if self.options.side_step_after:
            agitated = np.flatnonzero(episode.blocked >= self.options.side_step_after)
            if len(agitated):
                final = self._side_steps(world, episode, positions, final, occupied, agitated)
        delta = final - positions
        return _ACTION_OF[(delta[:, 0] + 1) * 3 + (delta[:, 1] + 1)]

    def _side_steps(self, world: WorldView, episode: _Episode, positions: np.ndarray, final: np.ndarray,
                    occupied: np.ndarray, agitated: np.ndarray) -> np.ndarray:
        """Each agitated agent takes a random free king's move (``move_cost``, the world's rule) that no other
        mover claimed and that crosses no claimed diagonal (checked by running the coordinator once more with
        it last in line)."""
        height, width = world.height, world.width
        order = [i for i in range(len(positions)) if np.any(final[i] != positions[i])]
        proposals = final.copy()
        for i in episode.rng.permutation(agitated).tolist():
            r, c = int(positions[i, 0]), int(positions[i, 1])
            for action in episode.rng.permutation(np.arange(1, 9)).tolist():
                dr, dc = int(ACTION_DELTAS[action, 0]), int(ACTION_DELTAS[action, 1])
                tr, tc = r + dr, c + dc
                if not (0 <= tr < height and 0 <= tc < width) or occupied[tr, tc]:
                    continue
                if not move_cost(world.cost, r, c, dr, dc, 1.0, world.corner_cutting) < np.inf:
                    continue
                proposals[i] = (tr, tc)
                trial = coordinate_moves(positions, proposals, occupied, np.array(order + [i]))
                if trial[i, 0] == tr and trial[i, 1] == tc:
                    order.append(i)
                    final = trial
                    episode.blocked[i] = 0
                    break
                proposals[i] = positions[i]
        return final
