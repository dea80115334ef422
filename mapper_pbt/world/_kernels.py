"""The phases of the batched world step (numba), in the order ``BatchedWorld.step`` calls them.

    dynamic_obstacles_propose(state, rules)   every dynamic obstacle proposes its next cell (LRA*)
    move_and_score(state, rules)              conflicts resolved, entities moved, rewards, history, t + 1
    (the world ends and resets episodes: plan_reference_paths for each new one)
    update_guidance(state, rules, lo, hi)     waypoints advance (or the reference path is re-planned)
    build_observations(state, rules)          images and vectors of every agent

Each phase takes the world's :class:`~mapper_pbt.world.state.WorldState` and :class:`~mapper_pbt.world.state.StepRules`
and writes in place; inside, it loops over worlds and then entities in compiled code: no per-agent Python loop
runs in a step. Every search (A*, distance fields, landmarks) is the planners' (``planners.astar``), and so is
the move rule (``move_cost``): here, moves are checked on ``state.cost_pad``, the cost grid padded with an
impassable border ``rules.pad`` cells wide, so a neighbour look-up or an egocentric crop needs no bounds check.

Randomness inside kernels comes from one splitmix64 stream per world (``rng_state[b]``) and one per dynamic
obstacle (``dyn_rng[b, k]``), so a world's episode depends only on its own seed, never on which other worlds
are stepped beside it. Importing this module compiles nothing; the kernels compile on first call and are
cached on disk (numba's cache does not see edits to a kernel of another file: ``make clean-cache``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .actions import ACTION_DELTAS, STEP_LENGTHS
from .planners.astar import (
    HEURISTIC_LANDMARKS,
    HEURISTIC_OCTILE,
    Blockers,
    astar_search,
    corners_allow,
    distance_field_into,
    move_cost,
)

# Row and column delta of each action (numba freezes these global arrays into the compiled code).
DR = np.ascontiguousarray(ACTION_DELTAS[:, 0])
DC = np.ascontiguousarray(ACTION_DELTAS[:, 1])

NONE, STATIC, AGENT, DYNAMIC = 0, 1, 2, 3  # collision kinds


# ---------------------------------------------------------------------------------------------------------
# The world's random streams


@njit(cache=True)
def _next_u64(state, b):
    state[b] = state[b] + np.uint64(0x9E3779B97F4A7C15)
    z = state[b]
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@njit(cache=True)
def _uniform(state, b):
    return float(_next_u64(state, b) >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def _randint(state, b, n):
    v = int(_uniform(state, b) * n)
    return v if v < n else n - 1


@njit(cache=True)
def _permutation(state, b, out, n):
    for i in range(n):
        out[i] = i
    for i in range(n - 1, 0, -1):
        j = _randint(state, b, i + 1)
        t = out[i]
        out[i] = out[j]
        out[j] = t


# ---------------------------------------------------------------------------------------------------------
# Step 2 of the architecture: dynamic obstacles (LRA*)


@njit(cache=True, inline="always")
def _blocks(code, me, cooperative):
    """Whether an obstacle (code ``me``) respects the entity ``code``: other obstacles always, agents when
    cooperative."""
    return (code < 0 and code != me) or (code > 0 and cooperative)


@njit(cache=True)
def _draw_goal(s, rules, b, k):
    """Obstacle k of world b draws its next goal from its own stream: a pool cell of its region (8 tries)."""
    m = s.map_of[b]
    width = s.cost.shape[2]
    r, c = s.dyn_pos[b, k, 0], s.dyn_pos[b, k, 1]
    here = r * width + c
    for _ in range(8):
        p = _randint(s.dyn_rng[b], k, s.pool_count[m])
        cell = s.pool_cells[m, p]
        if cell == here or s.labels[b, cell // width, cell % width] != s.labels[b, r, c]:
            continue
        if not s.field_ready[m, p]:
            distance_field_into(s.cost[b], cell // width, cell % width, rules.corner_cutting, True, s.search,
                                s.goal_fields[m, p])
            s.field_ready[m, p] = True
        s.dyn_goal[b, k, 0] = cell // width
        s.dyn_goal[b, k, 1] = cell % width
        s.dyn_slot[b, k] = p
        s.goal_draws[b] += 1
        return


@njit(cache=True)
def dynamic_obstacles_propose(s, rules):
    """Each dynamic obstacle proposes its next cell by LRA* (local repair A*). It heads for its goal down the
    goal's exact static cost-to-go field (an optimal A* path on the static map); when the next cell is blocked
    by what it respects, it re-plans by A* around the entities within its view, with the field as a perfect
    heuristic, so the repair expands little beyond the detour (bounded by ``rules.repair_expansions``).

    Goals come from a pool of cells per map whose fields are computed once, lazily, and shared by all worlds
    and obstacles on that map. On arrival, or after ``rules.patience`` steps without moving, an obstacle draws
    its next goal from its own random stream, so its sequence of goals is the same whatever the agents do.
    Cooperative obstacles respect agents and obstacles; non-cooperative ones only other obstacles (they plan
    as if agents were not there and never yield to them)."""
    n_worlds, n_dyn = s.dyn_pos.shape[0], s.dyn_pos.shape[1]
    height, width = s.cost.shape[1], s.cost.shape[2]
    pad = rules.pad
    for b in range(n_worlds):
        m = s.map_of[b]
        cost = s.cost[b]
        for k in range(n_dyn):
            r, c = s.dyn_pos[b, k, 0], s.dyn_pos[b, k, 1]
            if r == s.dyn_prev[b, k, 0] and c == s.dyn_prev[b, k, 1]:
                s.dyn_wait[b, k] += 1
            else:
                s.dyn_wait[b, k] = 0
            arrived = r == s.dyn_goal[b, k, 0] and c == s.dyn_goal[b, k, 1]
            if arrived or s.dyn_wait[b, k] > rules.patience:
                _draw_goal(s, rules, b, k)
                s.dyn_wait[b, k] = 0
            s.dyn_next[b, k, 0] = r
            s.dyn_next[b, k, 1] = c
            goal_r, goal_c = s.dyn_goal[b, k, 0], s.dyn_goal[b, k, 1]
            if r == goal_r and c == goal_c:
                continue
            # Down the field: the neighbour with the least move cost plus cost-to-go (the first wins a tie).
            field = s.goal_fields[m, s.dyn_slot[b, k]]
            best = np.inf
            br, bc = r, c
            for a in range(1, 9):
                nr, nc = r + DR[a], c + DC[a]
                if nr < 0 or nr >= height or nc < 0 or nc >= width:
                    continue
                cn = cost[nr, nc]  # move_cost from the obstacle's (passable) cell, its tests written out
                if not cn < np.inf or not corners_allow(cost, r, c, DR[a], DC[a], rules.corner_cutting):
                    continue
                value = STEP_LENGTHS[a] * cn + field[nr * width + nc]
                if value < best:
                    best = value
                    br, bc = nr, nc
            if br == r and bc == c:
                continue
            me, cooperative = -(k + 1), s.dyn_cooperative[b, k]
            if not _blocks(s.occupancy[b, br + pad, bc + pad], me, cooperative):
                s.dyn_next[b, k, 0] = br
                s.dyn_next[b, k, 1] = bc
                continue
            # Local repair around what it sees; an occupied goal cannot be reached now: wait instead.
            if _blocks(s.occupancy[b, goal_r + pad, goal_c + pad], me, cooperative):
                continue
            s.replans[b] += 1
            p = s.dyn_slot[b, k]
            blockers = Blockers(s.occupancy[b], pad, me, cooperative, rules.dynamic_view_radius)
            length, _ = astar_search(cost, r, c, goal_r, goal_c, rules.corner_cutting, HEURISTIC_LANDMARKS,
                                     cost, s.goal_fields[m, p : p + 1], rules.repair_expansions, blockers,
                                     True, s.search, s.path_buf)
            if length >= 2:
                s.dyn_next[b, k, 0] = s.path_buf[1, 0]
                s.dyn_next[b, k, 1] = s.path_buf[1, 1]


# ---------------------------------------------------------------------------------------------------------
# Step 3: conflicts and moves


@njit(cache=True, inline="always")
def _crosses(s, b, pr, pc, dr, dc, pad):
    """The diagonal move from padded (pr, pc) by (dr, dc) crosses an already claimed diagonal move.

    Returns the entity code of the crossing mover, or 0. Crossing = the two segments share a midpoint: the
    entity at (pr, pc + dc) moving to (pr + dr, pc), or the one at (pr + dr, pc) moving to (pr, pc + dc).
    """
    if dr == 0 or dc == 0:
        return 0
    for k in range(2):
        if k == 0:
            ar, ac, tr, tc = pr, pc + dc, pr + dr, pc
        else:
            ar, ac, tr, tc = pr + dr, pc, pr, pc + dc
        e = s.occupancy[b, ar, ac]
        if e > 0:
            if s.agent_target[b, e - 1, 0] + pad == tr and s.agent_target[b, e - 1, 1] + pad == tc:
                return e
        elif e < 0:
            if s.dyn_target[b, -e - 1, 0] + pad == tr and s.dyn_target[b, -e - 1, 1] + pad == tc:
                return e
    return 0


@njit(cache=True)
def _resolve_moves(s, rules):
    """Resolve every conflict and move. Obstacles first (the authors' order), then agents, each in a fresh
    random priority order per step. A mover is blocked by: a static obstacle or the map edge (or a corner,
    when cutting is off: ``move_cost``), a cell occupied at the previous step (so swaps are blocked too), a
    cell already claimed this step, or a diagonal crossing with a claimed move. An obstacle that loses a
    contest or a crossing to another obstacle takes a random free neighbouring step instead (the authors'
    rule)."""
    n_worlds, n_agents = s.agent_pos.shape[0], s.agent_pos.shape[1]
    n_dyn = s.dyn_pos.shape[1]
    pad, corner_cutting = rules.pad, rules.corner_cutting
    s.stamp[0] += 1
    stamp = s.stamp[0]
    occupancy, claim = s.occupancy, s.claim
    for b in range(n_worlds):
        cost_pad = s.cost_pad[b]
        for i in range(n_agents):
            s.agent_target[b, i, 0] = s.agent_pos[b, i, 0]
            s.agent_target[b, i, 1] = s.agent_pos[b, i, 1]
            s.collision[b, i] = NONE
            s.moved[b, i] = False
        for k in range(n_dyn):
            s.dyn_target[b, k, 0] = s.dyn_pos[b, k, 0]
            s.dyn_target[b, k, 1] = s.dyn_pos[b, k, 1]
        # Dynamic obstacles.
        _permutation(s.rng_state, b, s.order_buf, n_dyn)
        for j in range(n_dyn):
            k = s.order_buf[j]
            pr, pc = s.dyn_pos[b, k, 0] + pad, s.dyn_pos[b, k, 1] + pad
            tr, tc = s.dyn_next[b, k, 0] + pad, s.dyn_next[b, k, 1] + pad
            if tr == pr and tc == pc:
                continue
            if occupancy[b, tr, tc] != 0:
                continue  # occupied at the previous step: blocked, stays
            if claim[b, tr, tc] != stamp and _crosses(s, b, pr, pc, tr - pr, tc - pc, pad) == 0:
                claim[b, tr, tc] = stamp
                s.dyn_target[b, k, 0] = tr - pad
                s.dyn_target[b, k, 1] = tc - pad
                continue
            start = _randint(s.rng_state, b, 8)
            for step in range(8):
                a = 1 + (start + step) % 8
                nr, nc = pr + DR[a], pc + DC[a]
                if not move_cost(cost_pad, pr, pc, DR[a], DC[a], 1.0, corner_cutting) < np.inf:
                    continue
                if occupancy[b, nr, nc] != 0 or claim[b, nr, nc] == stamp:
                    continue
                if _crosses(s, b, pr, pc, DR[a], DC[a], pad) != 0:
                    continue
                claim[b, nr, nc] = stamp
                s.dyn_target[b, k, 0] = nr - pad
                s.dyn_target[b, k, 1] = nc - pad
                break
        # Agents.
        _permutation(s.rng_state, b, s.order_buf, n_agents)
        for j in range(n_agents):
            i = s.order_buf[j]
            a = s.actions[b, i]
            if s.agent_done[b, i] or a == 0:
                continue
            pr, pc = s.agent_pos[b, i, 0] + pad, s.agent_pos[b, i, 1] + pad
            dr, dc = DR[a], DC[a]
            tr, tc = pr + dr, pc + dc
            if not move_cost(cost_pad, pr, pc, dr, dc, 1.0, corner_cutting) < np.inf:
                s.collision[b, i] = STATIC
                continue
            e = occupancy[b, tr, tc]
            if e != 0:
                s.collision[b, i] = AGENT if e > 0 else DYNAMIC
                continue
            if claim[b, tr, tc] == stamp:
                # Claimed this step: obstacles claim first, so check who holds it.
                holder = AGENT
                for k in range(n_dyn):
                    if s.dyn_target[b, k, 0] + pad == tr and s.dyn_target[b, k, 1] + pad == tc:
                        holder = DYNAMIC
                        break
                s.collision[b, i] = holder
                continue
            e = _crosses(s, b, pr, pc, dr, dc, pad)
            if e != 0:
                s.collision[b, i] = AGENT if e > 0 else DYNAMIC
                continue
            claim[b, tr, tc] = stamp
            s.agent_target[b, i, 0] = tr - pad
            s.agent_target[b, i, 1] = tc - pad
            s.moved[b, i] = True
        # Apply: clear every mover's old cell, then write the new cells (targets were free, so no clash).
        for k in range(n_dyn):
            if s.dyn_target[b, k, 0] != s.dyn_pos[b, k, 0] or s.dyn_target[b, k, 1] != s.dyn_pos[b, k, 1]:
                occupancy[b, s.dyn_pos[b, k, 0] + pad, s.dyn_pos[b, k, 1] + pad] = 0
        for i in range(n_agents):
            if s.moved[b, i]:
                occupancy[b, s.agent_pos[b, i, 0] + pad, s.agent_pos[b, i, 1] + pad] = 0
        for k in range(n_dyn):
            s.dyn_pos[b, k, 0] = s.dyn_target[b, k, 0]
            s.dyn_pos[b, k, 1] = s.dyn_target[b, k, 1]
            occupancy[b, s.dyn_pos[b, k, 0] + pad, s.dyn_pos[b, k, 1] + pad] = -(k + 1)
        for i in range(n_agents):
            if s.moved[b, i]:
                s.agent_pos[b, i, 0] = s.agent_target[b, i, 0]
                s.agent_pos[b, i, 1] = s.agent_target[b, i, 1]
                occupancy[b, s.agent_pos[b, i, 0] + pad, s.agent_pos[b, i, 1] + pad] = i + 1


# ---------------------------------------------------------------------------------------------------------
# Step 4: rewards (Table II), arrival and the trajectory memory


@njit(cache=True)
def _score(s, rules):
    """Rewards, arrival, oscillation and off-route terms; then shift the history ring by one step.

    ``acted`` marks agents that were not done before this step (only they pay step costs and learn from
    the step). ``reached`` is the sparse signal: the agent arrived at its goal in this step."""
    n_worlds, n_agents = s.agent_pos.shape[0], s.agent_pos.shape[1]
    n_hist = s.hist_agent.shape[1]
    n_dyn = s.dyn_pos.shape[1]
    for b in range(n_worlds):
        weight = math.pow(rules.discount, float(s.t[b]))  # discount^t: this step's weight in the discounted return
        for i in range(n_agents):
            s.reward[b, i] = 0.0
            s.reached[b, i] = False
            s.acted[b, i] = not s.agent_done[b, i]
            if s.agent_done[b, i]:
                continue
            rew = rules.r_wait if s.actions[b, i] == 0 else rules.r_move
            kind = s.collision[b, i]
            if kind != NONE:
                rew += rules.r_collision[kind - 1]
                s.collision_counts[b, i, kind - 1] += 1
            r, c = s.agent_pos[b, i, 0], s.agent_pos[b, i, 1]
            if s.hist_count[b] >= 1 and (s.moved[b, i] or rules.oscillation_on_wait):
                if s.hist_agent[b, 0, i, 0] == r and s.hist_agent[b, 0, i, 1] == c:
                    rew += rules.r_oscillation
            if rules.guidance and rules.off_route_weight > 0.0:
                best = np.inf
                for p in range(s.path_len[b, i]):
                    dr = float(s.path[b, i, p, 0] - r)
                    dc = float(s.path[b, i, p, 1] - c)
                    d2 = dr * dr + dc * dc
                    if d2 < best:
                        best = d2
                        if d2 == 0.0:
                            break
                rew -= rules.off_route_weight * math.sqrt(best)
            if r == s.agent_goal[b, i, 0] and c == s.agent_goal[b, i, 1]:
                rew += rules.r_goal
                s.reached[b, i] = True
                s.agent_done[b, i] = True
                s.reach_time[b, i] = s.t[b] + 1
                if rules.disappear:
                    s.agent_visible[b, i] = False
                    s.occupancy[b, r + rules.pad, c + rules.pad] = 0
            s.reward[b, i] = rew
            s.episode_return[b, i] += rew
            # the reward as stored (float32), earned at time t (the clock advances below)
            s.episode_discounted_return[b, i] += float(s.reward[b, i]) * weight
        # History ring: index 0 is the most recent past step.
        for h in range(n_hist - 1, 0, -1):
            for i in range(n_agents):
                s.hist_agent[b, h, i, 0] = s.hist_agent[b, h - 1, i, 0]
                s.hist_agent[b, h, i, 1] = s.hist_agent[b, h - 1, i, 1]
            for k in range(n_dyn):
                s.hist_dyn[b, h, k, 0] = s.hist_dyn[b, h - 1, k, 0]
                s.hist_dyn[b, h, k, 1] = s.hist_dyn[b, h - 1, k, 1]
        if s.hist_count[b] < n_hist:
            s.hist_count[b] += 1


@njit(cache=True)
def _remember_time_t(s):
    """Write the positions of time t (saved before the move) into history slot 0."""
    n_worlds, n_agents = s.agent_prev.shape[0], s.agent_prev.shape[1]
    for b in range(n_worlds):
        for i in range(n_agents):
            if s.agent_visible_prev[b, i]:
                s.hist_agent[b, 0, i, 0] = s.agent_prev[b, i, 0]
                s.hist_agent[b, 0, i, 1] = s.agent_prev[b, i, 1]
            else:
                s.hist_agent[b, 0, i, 0] = -1
                s.hist_agent[b, 0, i, 1] = -1
        for k in range(s.dyn_prev.shape[1]):
            s.hist_dyn[b, 0, k, 0] = s.dyn_prev[b, k, 0]
            s.hist_dyn[b, 0, k, 1] = s.dyn_prev[b, k, 1]


@njit(cache=True)
def move_and_score(s, rules):
    """Steps 3 and 4 of one step: remember time t, resolve conflicts and move, score, push time t into the
    history, advance the clock."""
    s.agent_prev[:] = s.agent_pos
    s.dyn_prev[:] = s.dyn_pos
    s.agent_visible_prev[:] = s.agent_visible
    _resolve_moves(s, rules)
    _score(s, rules)
    _remember_time_t(s)
    for b in range(s.t.shape[0]):
        s.t[b] += 1


# ---------------------------------------------------------------------------------------------------------
# Step 5: guidance (the reference path and its waypoints, paper IV-D)


@njit(cache=True)
def plan_reference_paths(s, rules, b, starts, goals, landmarks):
    """A* on the static map of world ``b`` from every agent's start to its goal; returns the index of the
    first agent without a path, or -1. The octile heuristic also uses the map's ALT landmark bound
    (``landmarks[L, H*W]``); the Euclidean one is plain."""
    height, width = s.cost.shape[1], s.cost.shape[2]
    cap = s.path.shape[2]
    for i in range(starts.shape[0]):
        if rules.heuristic == HEURISTIC_OCTILE:
            length, _ = astar_search(s.cost[b], starts[i, 0], starts[i, 1], goals[i, 0], goals[i, 1],
                                     rules.corner_cutting, HEURISTIC_LANDMARKS, s.cost[b], landmarks,
                                     height * width, _no_blockers(s), True, s.search, s.path_buf)
        else:
            length, _ = _plan_static(s, rules, b, starts[i, 0], starts[i, 1], goals[i, 0], goals[i, 1])
        if length <= 0 or length > cap:
            return i
        s.path[b, i, :length] = s.path_buf[:length]
        s.path_len[b, i] = length
    return -1


@njit(cache=True, inline="always")
def _no_blockers(s):
    return Blockers(s.occupancy[0], 0, 0, False, -1)


@njit(cache=True)
def _plan_static(s, rules, b, r, c, goal_r, goal_c):
    """The planners' A* (octile or Euclidean) on world b's static map, into ``path_buf``."""
    return astar_search(s.cost[b], r, c, goal_r, goal_c, rules.corner_cutting, rules.heuristic, s.cost[b],
                        s.goal_fields[0, :0], 0, _no_blockers(s), False, s.search, s.path_buf)


@njit(cache=True, inline="always")
def _copy_path(s, b, i, length):
    length = min(length, s.path.shape[2])
    for p in range(length):
        s.path[b, i, p, 0] = s.path_buf[p, 0]
        s.path[b, i, p, 1] = s.path_buf[p, 1]
    s.path_len[b, i] = length
    return length


@njit(cache=True)
def update_guidance(s, rules, lo, hi):
    """Worlds ``lo..hi-1``: advance waypoints (the next one once within ``waypoint_reach`` of the current),
    re-plan the reference path on the static map every ``replan_interval`` steps, or in carrot mode plan
    every step around the entities in view and aim ``carrot_lookahead`` cells ahead."""
    n_agents = s.agent_pos.shape[1]
    height, width = s.cost.shape[1], s.cost.shape[2]
    reach2 = rules.waypoint_reach * rules.waypoint_reach
    view_r, pad = rules.view_radius, rules.pad
    for b in range(lo, hi):
        replan = rules.replan_interval > 0 and s.t[b] > 0 and s.t[b] % rules.replan_interval == 0
        for i in range(n_agents):
            goal_r, goal_c = s.agent_goal[b, i, 0], s.agent_goal[b, i, 1]
            if s.agent_done[b, i]:
                s.waypoint[b, i, 0] = goal_r
                s.waypoint[b, i, 1] = goal_c
                continue
            r, c = s.agent_pos[b, i, 0], s.agent_pos[b, i, 1]
            if rules.carrot:
                r0, r1 = max(0, r - view_r), min(height, r + view_r + 1)
                c0, c1 = max(0, c - view_r), min(width, c + view_r + 1)
                for rr in range(r0, r1):
                    for cc in range(c0, c1):
                        e = s.occupancy[b, rr + pad, cc + pad]
                        if e != 0 and e != i + 1:
                            s.work_cost[b, rr, cc] = np.inf
                s.work_cost[b, goal_r, goal_c] = s.cost[b, goal_r, goal_c]
                length, _ = astar_search(s.work_cost[b], r, c, goal_r, goal_c, rules.corner_cutting,
                                         rules.heuristic, s.cost[b], s.goal_fields[0, :0], 0, _no_blockers(s),
                                         False, s.search, s.path_buf)
                for rr in range(r0, r1):
                    for cc in range(c0, c1):
                        s.work_cost[b, rr, cc] = s.cost[b, rr, cc]
                if length <= 0:
                    length, _ = _plan_static(s, rules, b, r, c, goal_r, goal_c)
                if length > 0:
                    length = _copy_path(s, b, i, length)
                    q = min(rules.carrot_lookahead, length - 1)
                    s.waypoint[b, i, 0] = s.path_buf[q, 0]
                    s.waypoint[b, i, 1] = s.path_buf[q, 1]
                continue
            if replan:
                length, _ = _plan_static(s, rules, b, r, c, goal_r, goal_c)
                if length > 0:
                    _copy_path(s, b, i, length)
                    s.waypoint_index[b, i] = 1
            last = s.path_len[b, i] - 1
            while True:
                q = min(s.waypoint_index[b, i] * rules.waypoint_interval, last)
                dr = float(s.path[b, i, q, 0] - r)
                dc = float(s.path[b, i, q, 1] - c)
                if q < last and dr * dr + dc * dc <= reach2:
                    s.waypoint_index[b, i] += 1
                else:
                    break
            s.waypoint[b, i, 0] = s.path[b, i, q, 0]
            s.waypoint[b, i, 1] = s.path[b, i, q, 1]


# ---------------------------------------------------------------------------------------------------------
# Step 6: observations


@njit(cache=True)
def build_observations(s, rules):
    """Egocentric 3 x V x V images and the waypoint vector for every agent of every world.

    Channel 0: obstacle -1, free 1, agent 0.5 (ego too), dynamic obstacle 0; outside the map -1.
    Channel 1: background 1, dynamic obstacles 0, other agents 0.5, plus the trail values at the positions
    of the last steps (agents' and obstacles'). Channel 2: background 1, reference path 0.2, waypoint 0.5.
    Vector: (dx / 20, dy / 20, atan2(dy, dx)) to the waypoint (or to the goal without guidance)."""
    n_worlds, n_agents = s.agent_pos.shape[0], s.agent_pos.shape[1]
    n_dyn = s.dyn_pos.shape[1]
    pad, view_r = rules.pad, rules.view_radius
    side = 2 * view_r + 1
    hp, wp = s.static_pad.shape[1], s.static_pad.shape[2]
    obj_buf, traj_buf, images, vectors = s.obj_buf, s.traj_buf, s.images, s.vectors
    for b in range(n_worlds):
        for rr in range(hp):
            for cc in range(wp):
                obj_buf[rr, cc] = -1.0 if s.static_pad[b, rr, cc] != 0 else 1.0
                traj_buf[rr, cc] = 1.0
        for k in range(n_dyn):
            obj_buf[s.dyn_pos[b, k, 0] + pad, s.dyn_pos[b, k, 1] + pad] = 0.0
            traj_buf[s.dyn_pos[b, k, 0] + pad, s.dyn_pos[b, k, 1] + pad] = 0.0
        for i in range(n_agents):
            if s.agent_visible[b, i]:
                obj_buf[s.agent_pos[b, i, 0] + pad, s.agent_pos[b, i, 1] + pad] = 0.5
                traj_buf[s.agent_pos[b, i, 0] + pad, s.agent_pos[b, i, 1] + pad] = 0.5
        if rules.trajectory:
            for h in range(s.hist_count[b]):
                for k in range(n_dyn):
                    traj_buf[s.hist_dyn[b, h, k, 0] + pad, s.hist_dyn[b, h, k, 1] + pad] += rules.dynamic_trail[h]
                for i in range(n_agents):
                    if s.hist_agent[b, h, i, 0] >= 0:
                        traj_buf[s.hist_agent[b, h, i, 0] + pad, s.hist_agent[b, h, i, 1] + pad] += (
                            rules.agent_trail[h])
        for i in range(n_agents):
            row = b * n_agents + i
            r, c = s.agent_pos[b, i, 0], s.agent_pos[b, i, 1]
            r0, c0 = r + pad - view_r, c + pad - view_r
            for y in range(side):
                for x in range(side):
                    images[row, 0, y, x] = obj_buf[r0 + y, c0 + x]
            if rules.trajectory:
                for y in range(side):
                    for x in range(side):
                        images[row, 1, y, x] = traj_buf[r0 + y, c0 + x]
                if s.agent_visible[b, i]:
                    # The ego agent is not one of the "other agents" of channel 1.
                    images[row, 1, view_r, view_r] += 0.5
            else:
                images[row, 1, :, :] = 1.0
            images[row, 2, :, :] = 1.0
            if rules.guidance:
                for p in range(s.path_len[b, i]):
                    y = s.path[b, i, p, 0] - r + view_r
                    x = s.path[b, i, p, 1] - c + view_r
                    if 0 <= y < side and 0 <= x < side:
                        images[row, 2, y, x] = 0.2
                y = s.waypoint[b, i, 0] - r + view_r
                x = s.waypoint[b, i, 1] - c + view_r
                if 0 <= y < side and 0 <= x < side:
                    images[row, 2, y, x] = 0.5
            tr = s.waypoint[b, i, 0] if rules.guidance else s.agent_goal[b, i, 0]
            tc = s.waypoint[b, i, 1] if rules.guidance else s.agent_goal[b, i, 1]
            dy = float(tr - r)
            dx = float(tc - c)
            vectors[row, 0] = dx / 20.0
            vectors[row, 1] = dy / 20.0
            vectors[row, 2] = math.atan2(dy, dx)

