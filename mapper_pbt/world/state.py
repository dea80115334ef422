"""The named structures the world step's phases read and write: the state arrays and the rules of a step.

``BatchedWorld`` allocates one :class:`WorldState` (every array, ``B`` worlds deep) and one :class:`StepRules`
(the configuration's numbers) once; each phase in :mod:`mapper_pbt.world._kernels` takes ``(state, rules)`` and
writes in place, so a phase reads as its step of the paper with the names below instead of 18-31 positional
arrays. Numba compiles a NamedTuple of arrays like the arrays themselves. Shapes: ``B`` worlds, ``N`` agents,
``D`` dynamic obstacles, ``H x W`` cells, ``P`` the padding (an obstacle border as wide as the widest view),
``M`` distinct maps, ``S`` goal cells per map, ``T`` steps of history, ``V = 2r + 1`` the view.

Occupancy codes (``occupancy``): 0 empty, ``i + 1`` agent i, ``-(k + 1)`` dynamic obstacle k. Collision kinds:
0 none, 1 static (obstacle or map edge), 2 agent, 3 dynamic obstacle. This module imports numpy only.
"""

from __future__ import annotations

from collections import namedtuple
from typing import NamedTuple

import numpy as np

from .planners.astar import SearchScratch


class WorldState(NamedTuple):
    """Every array of a batched world, preallocated by the world and written in place by the phases."""

    # The static maps.
    cost: np.ndarray  # float64[B, H, W]: cost of entering a cell, 1 free, inf obstacle (the planners' grid)
    cost_pad: np.ndarray  # float64[B, H + 2P, W + 2P]: the same, padded with inf (moves need no bounds check)
    static_pad: np.ndarray  # uint8[B, H + 2P, W + 2P]: 1 obstacle or outside the map (observation channel 0)
    labels: np.ndarray  # int64[B, H, W]: connected region of every free cell, -1 on obstacles
    # Dynamic obstacles' goals: a pool of cells per distinct map, with lazily computed cost-to-go fields.
    map_of: np.ndarray  # int64[B]: the distinct map of each world
    pool_cells: np.ndarray  # int64[M, S]: flat goal cells
    pool_count: np.ndarray  # int64[M]
    goal_fields: np.ndarray  # float32[M, S, H * W]: exact static cost-to-go of each goal cell
    field_ready: np.ndarray  # bool[M, S]
    # Entities (positions are (row, col) inside the map; the padded grids add P).
    occupancy: np.ndarray  # int32[B, H + 2P, W + 2P]: who stands where (codes above)
    claim: np.ndarray  # int32[B, H + 2P, W + 2P]: cells claimed this step carry this step's stamp
    stamp: np.ndarray  # int64[1]: the step's claim stamp
    agent_pos: np.ndarray  # int64[B, N, 2]
    agent_prev: np.ndarray  # int64[B, N, 2]: positions at time t, before the move
    agent_target: np.ndarray  # int64[B, N, 2]: where each agent ends this step
    agent_goal: np.ndarray  # int64[B, N, 2]
    agent_done: np.ndarray  # bool[B, N]: on its goal (it stays done)
    agent_visible: np.ndarray  # bool[B, N]: False for a done agent that left the map (done_agents=disappear)
    agent_visible_prev: np.ndarray  # bool[B, N]
    dyn_pos: np.ndarray  # int64[B, D, 2]
    dyn_prev: np.ndarray  # int64[B, D, 2]
    dyn_next: np.ndarray  # int64[B, D, 2]: the cell each obstacle proposes (its LRA* step)
    dyn_target: np.ndarray  # int64[B, D, 2]: where each obstacle ends this step
    dyn_goal: np.ndarray  # int64[B, D, 2]
    dyn_cooperative: np.ndarray  # bool[B, D]: respects agents (True) or only other obstacles
    dyn_slot: np.ndarray  # int64[B, D]: index of its goal in its map's pool
    dyn_wait: np.ndarray  # int64[B, D]: steps in a row without moving
    rng_state: np.ndarray  # uint64[B]: the world's splitmix64 stream (priority orders, side-steps)
    dyn_rng: np.ndarray  # uint64[B, max(D, 1)]: each obstacle's stream of goal draws
    # One step's input and outputs.
    actions: np.ndarray  # int64[B, N]: 0 wait, 1..8 clockwise from north (actions.py)
    reward: np.ndarray  # float32[B, N]: the shaped reward (Table II)
    reached: np.ndarray  # bool[B, N]: arrived at its goal in this step (the sparse signal)
    acted: np.ndarray  # bool[B, N]: was not done before this step
    collision: np.ndarray  # int8[B, N]: the kind that blocked it (codes above)
    moved: np.ndarray  # bool[B, N]
    episode_return: np.ndarray  # float64[B, N]
    episode_discounted_return: np.ndarray  # float64[B, N]: sum_t discount^t r_t (StepRules.discount)
    collision_counts: np.ndarray  # int64[B, N, 3]: per kind
    reach_time: np.ndarray  # int64[B, N]: step of arrival, -1 before
    t: np.ndarray  # int64[B]: the time step
    # The trajectory channel's memory: index 0 is the most recent past step.
    hist_agent: np.ndarray  # int64[B, T, N, 2] (-1: not on the map)
    hist_dyn: np.ndarray  # int64[B, T, D, 2]
    hist_count: np.ndarray  # int64[B]: steps of history held
    # Guidance: the reference path of the global planner and the waypoint on it (paper IV-D).
    path: np.ndarray  # int64[B, N, H * W, 2]
    path_len: np.ndarray  # int64[B, N]
    waypoint_index: np.ndarray  # int64[B, N]
    waypoint: np.ndarray  # int64[B, N, 2]
    work_cost: np.ndarray  # float64[B, H, W]: carrot mode's cost grid with the seen entities (reset after use)
    # Counters of the episode.
    replans: np.ndarray  # int64[B]: dynamic obstacles' local repairs
    goal_draws: np.ndarray  # int64[B]: goals they drew
    # Scratch.
    search: SearchScratch  # the searches' working memory (planners.astar)
    path_buf: np.ndarray  # int64[H * W, 2]: one planned path
    order_buf: np.ndarray  # int64[max(N, D, 1)]: a priority order
    obj_buf: np.ndarray  # float32[H + 2P, W + 2P]: observation channel 0 of one world
    traj_buf: np.ndarray  # float32[H + 2P, W + 2P]: observation channel 1 of one world
    # Observations, rewritten every step.
    images: np.ndarray  # float32[B * N, 3, V, V]
    vectors: np.ndarray  # float32[B * N, 3]: (dx / 20, dy / 20, atan2(dy, dx)) to the waypoint


class StepRules(NamedTuple):
    """The numbers of the configuration the phases apply (``EnvConfig``; see each field's description there)."""

    pad: int  # P
    view_radius: int  # r: the agents' observation (paper: 7)
    dynamic_view_radius: int  # how far a dynamic obstacle sees what it plans round
    corner_cutting: bool
    repair_expansions: int  # budget of one local repair of a dynamic obstacle
    patience: int  # steps without moving before an obstacle draws a new goal (int64 max = never)
    disappear: bool  # done agents leave the map
    guidance: bool  # reference path, waypoints and the off-route term (False: the 'w/o guid' ablation)
    heuristic: int  # planners.astar.HEURISTIC_OCTILE or HEURISTIC_EUCLIDEAN
    waypoint_interval: int
    waypoint_reach: float
    replan_interval: int  # 0 = never
    carrot: bool  # guidance mode 'carrot'
    carrot_lookahead: int
    trajectory: bool  # channel 1 shows trails (False: the 'w/o traj' ablation)
    agent_trail: np.ndarray  # float32[T]: added at other agents' cells of t-1, t-2, ...
    dynamic_trail: np.ndarray  # float32[T]: added at obstacles' cells of t-1, t-2, ...
    r_move: float  # Table II: a move (or attempted move)
    r_wait: float  # Table II: waiting
    r_collision: np.ndarray  # float64[3]: Table II: blocked by a static obstacle, an agent, a dynamic obstacle
    r_oscillation: float  # Table II: back to the cell of two steps ago
    oscillation_on_wait: bool
    off_route_weight: float  # lambda: times the distance to the nearest reference-path cell
    r_goal: float  # Table II: reaching the goal, once
    discount: float  # gamma of episode_discounted_return (a rollout worker's a2c.gamma; 1: the return itself)


# Each phase is called with only the fields it reads: numba unboxes every array of an argument on every call
# (a fraction of a microsecond each), so handing all of WorldState to each of the four calls of a step would
# cost more than a small world's whole step. These tuples hold the same arrays under the same names, so the
# phases read ``s.agent_pos`` whichever they get; ``phase_states`` builds them once.
DynamicObstaclesState = namedtuple("DynamicObstaclesState", [
    "cost", "labels", "map_of", "pool_cells", "pool_count", "goal_fields", "field_ready", "occupancy", "dyn_pos",
    "dyn_prev", "dyn_next", "dyn_goal", "dyn_cooperative", "dyn_slot", "dyn_wait", "dyn_rng", "replans",
    "goal_draws", "search", "path_buf"])
MoveAndScoreState = namedtuple("MoveAndScoreState", [
    "cost_pad", "occupancy", "claim", "stamp", "agent_pos", "agent_prev", "agent_target", "agent_goal",
    "agent_done", "agent_visible", "agent_visible_prev", "dyn_pos", "dyn_prev", "dyn_next", "dyn_target",
    "rng_state", "order_buf", "actions", "reward", "reached", "acted", "collision", "moved", "episode_return",
    "episode_discounted_return", "collision_counts", "reach_time", "t", "hist_agent", "hist_dyn", "hist_count",
    "path", "path_len"])
GuidanceState = namedtuple("GuidanceState", [
    "cost", "occupancy", "agent_pos", "agent_goal", "agent_done", "t", "path", "path_len", "waypoint_index",
    "waypoint", "work_cost", "search", "path_buf", "goal_fields"])
ObservationState = namedtuple("ObservationState", [
    "static_pad", "agent_pos", "agent_visible", "dyn_pos", "hist_agent", "hist_dyn", "hist_count", "path",
    "path_len", "waypoint", "agent_goal", "obj_buf", "traj_buf", "images", "vectors"])

#: The state each phase kernel of ``_kernels`` takes (plan_reference_paths takes the guidance's).
PHASE_STATES = {"dynamic_obstacles_propose": DynamicObstaclesState, "move_and_score": MoveAndScoreState,
                "update_guidance": GuidanceState, "plan_reference_paths": GuidanceState,
                "build_observations": ObservationState}


def phase_states(state: WorldState) -> dict[str, tuple]:
    """Every phase's view of ``state`` (the same arrays), by kernel name."""
    return {name: cls(**{field: getattr(state, field) for field in cls._fields})
            for name, cls in PHASE_STATES.items()}
