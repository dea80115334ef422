"""A* and exact distance fields on the 8-connected cost grid, as numba kernels with thin Python wrappers.

Contract. A cost grid is ``float64[H, W]``: the cost of ENTERING a cell, >= 1 for passable cells and ``inf``
for impassable ones; a boolean obstacle grid (True = obstacle) means costs 1 / inf (``to_cost_grid``). A move
from a to a king's-move neighbour b exists when both a and b are passable and, unless ``corner_cutting``,
a diagonal move also needs both orthogonal cells it passes by to be passable (the MovingAI octile rule); it
costs ``step_length * cost[b]`` (step_length 1 orthogonal, sqrt(2) diagonal): ``move_cost``, the one rule.

One A* (``astar_search``: octile, Euclidean, field or ALT-landmark heuristic, an expansion budget, entities to
go round) and one distance field (``distance_field_into``), both on preallocated ``SearchScratch`` and the one
heap (``heap``), so the world step calls them without allocating; ``astar_kernel`` and
``distance_field_kernel`` are the same searches on scratch of their own. All are plain ``@njit(cache=True)``
functions over arrays and scalars, callable from other numba kernels; they compile on first call, never at
import. Heap keys are compared lexicographically, so equal inputs give identical paths.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from ...errors import MapError
from ..actions import ACTION_DELTAS, STEP_LENGTHS
from .heap import heap_pop, heap_push

#: The heuristic codes of ``astar_search`` (``astar_kernel`` takes the first three).
HEURISTIC_OCTILE, HEURISTIC_EUCLIDEAN, HEURISTIC_FIELD, HEURISTIC_LANDMARKS = 0, 1, 2, 3
_HEURISTIC_CODES = {"octile": HEURISTIC_OCTILE, "euclidean": HEURISTIC_EUCLIDEAN}

# The 8 moves (action 0, wait, is not a move); numba freezes these global arrays into the compiled code.
MOVE_DELTAS = np.ascontiguousarray(ACTION_DELTAS[1:])
MOVE_LENGTHS = np.ascontiguousarray(STEP_LENGTHS[1:])
_SQRT2_MINUS_1 = math.sqrt(2.0) - 1.0
_INF = np.inf


# ---------------------------------------------------------------------------------------------------------
# The move rule, shared with dstar_lite, connectivity and the world step.


@numba.njit(cache=True, inline="always")
def corners_allow(cost, r, c, dr, dc, corner_cutting):
    """The corner half of the move rule: a diagonal move from (r, c) by (dr, dc) without corner cutting needs
    both cells it passes by passable."""
    if dr == 0 or dc == 0 or corner_cutting:
        return True
    return cost[r + dr, c] < _INF and cost[r, c + dc] < _INF


@numba.njit(cache=True, inline="always")
def move_cost(cost, r, c, dr, dc, step, corner_cutting):
    """Cost of the move (r, c) -> (r + dr, c + dc), inf when not allowed. Both cells must be in bounds.

    The one move rule: both cells passable and ``corners_allow``; the cost is step_length x the entered cell's
    cost. Hot loops that have read the cells' costs already apply the same two tests themselves."""
    if not cost[r, c] < _INF:  # also rejects NaN
        return _INF
    target = cost[r + dr, c + dc]
    if not target < _INF or not corners_allow(cost, r, c, dr, dc, corner_cutting):
        return _INF
    return step * target


@numba.njit(cache=True)
def octile(dr, dc):
    """The octile distance of a displacement: the cost of the shortest 8-connected path on unit costs."""
    a = abs(dr)
    b = abs(dc)
    return _SQRT2_MINUS_1 * min(a, b) + max(a, b)


# ---------------------------------------------------------------------------------------------------------
# Scratch and options of the one A*


class SearchScratch(NamedTuple):
    """Preallocated working memory of ``astar_search`` and ``distance_field_into`` on a grid of ``cells`` cells
    (``search_scratch``): no allocation and no O(cells) reset per search, as visited cells are stamped."""

    g: np.ndarray  # float64[cells]: cost from the start (A*) or to the goal (distance field)
    parent: np.ndarray  # int64[cells]: the cell each was reached from
    stamp_of: np.ndarray  # int64[cells]: the search that last wrote g and parent; others read as unvisited
    stamp: np.ndarray  # int64[1]: the current search's stamp
    # The heap (``heap``), 8 * cells + 16 slots: a search with a consistent heuristic pushes at most 8 per cell.
    heap_0: np.ndarray  # float64: f (A*) or d (distance field)
    heap_1: np.ndarray  # float64: h
    heap_2: np.ndarray  # float64: g (A* with the planners' rule), else 0
    heap_cell: np.ndarray  # int64


def search_scratch(cells: int) -> SearchScratch:
    slots = 8 * cells + 16
    return SearchScratch(np.zeros(cells), np.zeros(cells, dtype=np.int64), np.zeros(cells, dtype=np.int64),
                         np.zeros(1, dtype=np.int64), np.zeros(slots), np.zeros(slots), np.zeros(slots),
                         np.zeros(slots, dtype=np.int64))


class Blockers(NamedTuple):
    """Entities a search treats as impassable: a cell within ``radius`` (Chebyshev) of the start holding a
    dynamic obstacle other than ``self_code``, or an agent when ``agents``, read from the padded occupancy
    grid ``occupancy`` (codes as in the world: agent i is i + 1, obstacle k is -(k + 1)). ``radius`` -1: none."""

    occupancy: np.ndarray  # int32[H + 2 pad, W + 2 pad]
    pad: int
    self_code: int
    agents: bool
    radius: int


def no_blockers() -> Blockers:
    return Blockers(np.zeros((1, 1), dtype=np.int32), 0, 0, False, -1)


@numba.njit(cache=True, inline="always")
def _blocked(blockers, start_r, start_c, r, c):
    if blockers.radius < 0 or abs(r - start_r) > blockers.radius or abs(c - start_c) > blockers.radius:
        return False
    e = blockers.occupancy[r + blockers.pad, c + blockers.pad]
    return (e < 0 and e != blockers.self_code) or (e > 0 and blockers.agents)


@numba.njit(cache=True, inline="always")
def _heuristic(heuristic, h_field, landmarks, landmark_goal, r, c, width, goal_r, goal_c):
    if heuristic == HEURISTIC_FIELD:
        return h_field[r, c]
    if heuristic == HEURISTIC_EUCLIDEAN:
        return math.sqrt(float((r - goal_r) ** 2 + (c - goal_c) ** 2))
    h = octile(r - goal_r, c - goal_c)
    if heuristic == HEURISTIC_LANDMARKS:
        # ALT (Goldberg & Harrelson 2005): max over landmarks L of |d(L, v) - d(L, goal)|, with the octile bound.
        v = r * width + c
        for j in range(landmarks.shape[0]):
            a, b = landmarks[j, v], landmark_goal[j]
            if a < _INF and b < _INF:
                d = abs(a - b)
                if d > h:
                    h = d
    return h


# ---------------------------------------------------------------------------------------------------------
# A*


@numba.njit(cache=True)
def astar_search(cost, start_r, start_c, goal_r, goal_c, corner_cutting, heuristic, h_field, landmarks,
                 max_expand, blockers, tolerant, scratch, out_path):
    """A* from start to goal on preallocated ``scratch``; writes the path (start..goal inclusive) into
    ``out_path[:length]`` and returns (length, path_cost).

    Returns (0, inf) when the goal is unreachable, start or goal is impassable or outside the grid, or the
    search expanded ``max_expand`` cells (<= 0: no budget) without reaching it; (1, 0.0) when start == goal;
    (-1, path_cost) when the path has more cells than ``out_path`` has rows; (-2, inf) when the heap is full,
    which only an inconsistent ``h_field`` can cause (8 slots per cell hold any consistent search).

    ``heuristic``: ``HEURISTIC_OCTILE``, ``HEURISTIC_EUCLIDEAN``, ``HEURISTIC_FIELD`` (an admissible
    ``h_field[H, W]``; cells where it is inf are skipped as unreachable) or ``HEURISTIC_LANDMARKS`` (the larger
    of the octile distance and the ALT bound over ``landmarks[L, H*W]``, exact static cost-to-landmark fields;
    a landmark at the goal makes it the exact static cost-to-go). Every one stays admissible when cells are
    blocked, as blocking only raises costs. ``h_field`` and ``landmarks`` are ignored by the others and may
    be (1, 1) dummies. ``blockers`` (``Blockers``): entities near the start that the search goes round;
    corners are cut only by static cells, as in the world's rule.

    Two rules for equal-cost routes. ``tolerant`` False (the planners' API): every improvement counts, ties on
    f and h go to the lower g. ``tolerant`` True (the world's searches): an improvement under 1e-12, the
    rounding noise between equal-cost routes, does not replace the route found first, a heap entry is stale
    when more than 1e-9 above the cell's g, and ties go by (f, h, cell). Both are deterministic; the world
    keeps the tolerant rule so that seeded episodes stay those of every earlier version.
    """
    height, width = cost.shape
    capacity = out_path.shape[0]
    if not (0 <= start_r < height and 0 <= start_c < width and 0 <= goal_r < height and 0 <= goal_c < width):
        return 0, _INF
    if not (cost[start_r, start_c] < _INF and cost[goal_r, goal_c] < _INF):
        return 0, _INF
    if start_r == goal_r and start_c == goal_c:
        if capacity < 1:
            return -1, 0.0
        out_path[0, 0] = start_r
        out_path[0, 1] = start_c
        return 1, 0.0
    start = start_r * width + start_c
    goal = goal_r * width + goal_c
    landmark_goal = np.empty(landmarks.shape[0])
    if heuristic == HEURISTIC_LANDMARKS:
        for j in range(landmarks.shape[0]):
            landmark_goal[j] = landmarks[j, goal]
    h_start = _heuristic(heuristic, h_field, landmarks, landmark_goal, start_r, start_c, width, goal_r, goal_c)
    if not h_start < _INF:
        return 0, _INF
    g, parent, stamp_of, stamp_box, heap_0, heap_1, heap_2, heap_cell = scratch
    stamp_box[0] += 1
    stamp = stamp_box[0]
    improvement = 1e-12 if tolerant else 0.0
    g[start] = 0.0
    parent[start] = -1
    stamp_of[start] = stamp
    size = heap_push(heap_0, heap_1, heap_2, heap_cell, 0, h_start, h_start, 0.0, start)
    expanded = 0
    found = False
    while size > 0:
        f_u, h_u, g_entry, u, size = heap_pop(heap_0, heap_1, heap_2, heap_cell, size)
        g_u = g[u]
        if tolerant:
            if f_u - h_u > g_u + 1e-9:
                continue  # stale entry: u was pushed again with a lower g
        elif g_entry > g_u:
            continue
        if u == goal:
            found = True
            break
        expanded += 1
        if max_expand > 0 and expanded > max_expand:
            break
        ur = u // width
        uc = u - ur * width
        for k in range(8):  # move_cost from the passable u, its two tests written out (module doc)
            dr = MOVE_DELTAS[k, 0]
            dc = MOVE_DELTAS[k, 1]
            vr = ur + dr
            vc = uc + dc
            if vr < 0 or vr >= height or vc < 0 or vc >= width:
                continue
            cv = cost[vr, vc]
            if not cv < _INF or not corners_allow(cost, ur, uc, dr, dc, corner_cutting):
                continue
            if _blocked(blockers, start_r, start_c, vr, vc):
                continue
            v = vr * width + vc
            g_v = g_u + MOVE_LENGTHS[k] * cv
            if stamp_of[v] != stamp or g_v < g[v] - improvement:
                h_v = _heuristic(heuristic, h_field, landmarks, landmark_goal, vr, vc, width, goal_r, goal_c)
                if not h_v < _INF:
                    continue
                stamp_of[v] = stamp
                g[v] = g_v
                parent[v] = u
                if size == heap_cell.shape[0]:  # only with an inconsistent h_field (astar_kernel retries)
                    return -2, _INF
                size = heap_push(heap_0, heap_1, heap_2, heap_cell, size, g_v + h_v, h_v, 0.0 if tolerant else g_v,
                                 v)
    if not found:
        return 0, _INF
    length = 1
    cell = goal
    while cell != start:
        cell = parent[cell]
        length += 1
    if length > capacity:
        return -1, g[goal]
    cell = goal
    for i in range(length - 1, -1, -1):
        out_path[i, 0] = cell // width
        out_path[i, 1] = cell % width
        cell = parent[cell]
    return length, g[goal]


@numba.njit(cache=True)
def astar_kernel(cost, start_r, start_c, goal_r, goal_c, corner_cutting, heuristic, h_field, out_path):
    """``astar_search`` with the planners' rule, no budget and no blockers, on scratch of its own.

    ``heuristic``: 0 octile, 1 euclidean, 2 read the admissible heuristic from ``h_field[H, W]``; for 0 and 1
    ``h_field`` is ignored and may be a (1, 1) dummy. Returns (length, path_cost) as ``astar_search``. Nodes
    are reopened when a cheaper route is found, so an admissible but inconsistent ``h_field`` stays optimal.
    """
    height, width = cost.shape
    cells = height * width
    slots = 8 * cells + 16
    blockers = Blockers(np.zeros((1, 1), dtype=np.int32), 0, 0, False, -1)
    while True:
        scratch = (np.zeros(cells), np.zeros(cells, dtype=np.int64), np.zeros(cells, dtype=np.int64),
                   np.zeros(1, dtype=np.int64), np.empty(slots), np.empty(slots), np.empty(slots),
                   np.empty(slots, dtype=np.int64))
        length, path_cost = astar_search(cost, start_r, start_c, goal_r, goal_c, corner_cutting, heuristic,
                                         h_field, np.zeros((0, 1), dtype=np.float32), 0, blockers, False, scratch,
                                         out_path)
        if length != -2:
            return length, path_cost
        slots *= 4  # an inconsistent h_field reopened cells: again with a larger heap


# ---------------------------------------------------------------------------------------------------------
# Distance fields


@numba.njit(cache=True)
def distance_field_into(cost, goal_r, goal_c, corner_cutting, tolerant, scratch, out):
    """Exact cost-to-goal of every cell into the flat ``out[H * W]`` (float32 or float64) by backward
    Dijkstra, inf where unreachable: out[s] = min over moves s -> s' of step_length * cost[s'] + out[s'],
    out[goal] = 0 (even when the goal is impassable, in which case nothing else reaches it); all inf for a
    goal outside the grid. ``tolerant``: the world's rule for equal-cost routes (``astar_search``)."""
    height, width = cost.shape
    out[:] = _INF
    if not (0 <= goal_r < height and 0 <= goal_c < width):
        return
    g, _, stamp_of, stamp_box, heap_0, heap_1, heap_2, heap_cell = scratch
    stamp_box[0] += 1
    stamp = stamp_box[0]
    improvement = 1e-12 if tolerant else 0.0
    goal = goal_r * width + goal_c
    g[goal] = 0.0
    stamp_of[goal] = stamp
    size = heap_push(heap_0, heap_1, heap_2, heap_cell, 0, 0.0, 0.0, 0.0, goal)
    while size > 0:
        d_u, _, _, u, size = heap_pop(heap_0, heap_1, heap_2, heap_cell, size)
        if d_u > g[u]:
            continue
        out[u] = g[u]
        ur = u // width
        uc = u - ur * width
        cu = cost[ur, uc]
        if not cu < _INF:
            continue  # an impassable goal: nothing enters it
        for k in range(8):
            # s = u - delta is a predecessor: the move s -> u (move_cost, its tests written out) enters u.
            dr = MOVE_DELTAS[k, 0]
            dc = MOVE_DELTAS[k, 1]
            sr = ur - dr
            sc = uc - dc
            if sr < 0 or sr >= height or sc < 0 or sc >= width or not cost[sr, sc] < _INF:
                continue
            if not corners_allow(cost, sr, sc, dr, dc, corner_cutting):
                continue
            s = sr * width + sc
            d_s = d_u + MOVE_LENGTHS[k] * cu
            if stamp_of[s] != stamp or d_s < g[s] - improvement:
                stamp_of[s] = stamp
                g[s] = d_s
                if size < heap_cell.shape[0]:  # always: a cell is pushed at most once per settled neighbour
                    size = heap_push(heap_0, heap_1, heap_2, heap_cell, size, d_s, 0.0, 0.0, s)


@numba.njit(cache=True)
def distance_field_kernel(cost, goal_r, goal_c, corner_cutting, out):
    """``distance_field_into`` with the planners' rule into ``out[H, W]`` (float64), on scratch of its own."""
    height, width = cost.shape
    cells = height * width
    slots = 8 * cells + 16
    scratch = (np.zeros(cells), np.zeros(1, dtype=np.int64), np.zeros(cells, dtype=np.int64),
               np.zeros(1, dtype=np.int64), np.empty(slots), np.empty(slots), np.empty(slots),
               np.empty(slots, dtype=np.int64))
    distance_field_into(cost, goal_r, goal_c, corner_cutting, False, scratch, out.reshape(-1))


@numba.njit(cache=True)
def landmark_fields(cost, first, count, corner_cutting, scratch, out):
    """ALT landmarks by farthest-point selection: landmark 0 is the flat cell ``first``, each next one the free
    cell farthest (by exact cost) from those chosen; ``out[j]`` (float32[H * W]) is landmark j's cost-to-go
    field (the world's rule). Returns how many were set."""
    width = cost.shape[1]
    n = out.shape[1]
    nearest = np.full(n, _INF)
    cell = first
    for j in range(count):
        distance_field_into(cost, cell // width, cell % width, corner_cutting, True, scratch, out[j])
        best, far = 0.0, -1
        for v in range(n):
            d = out[j, v]
            if d < nearest[v]:
                nearest[v] = d
            if nearest[v] < _INF and nearest[v] > best:
                best = nearest[v]
                far = v
        if far < 0:
            return j + 1
        cell = far
    return count


# ---------------------------------------------------------------------------------------------------------
# Python wrappers


@dataclass(frozen=True)
class PlannedPath:
    """A planned path: ``cells`` int64[L, 2] of (row, col) from start to goal inclusive (read-only), and its
    ``cost`` (sum of step_length * cost of each entered cell)."""

    cells: np.ndarray
    cost: float

    def __len__(self) -> int:
        return int(self.cells.shape[0])


def to_cost_grid(grid: np.ndarray) -> np.ndarray:
    """A contiguous float64[H, W] cost grid from a bool obstacle grid (True -> inf, False -> 1.0) or a numeric
    cost grid, which passes through (as float64) once every value is checked to be >= 1 or +inf."""
    array = np.asarray(grid)
    if array.ndim != 2 or array.shape[0] < 1 or array.shape[1] < 1:
        raise MapError(f"grid: expected a 2-D array with at least one cell, got shape {array.shape}")
    if array.dtype == np.bool_:
        return np.where(array, _INF, 1.0)
    if not (np.issubdtype(array.dtype, np.floating) or np.issubdtype(array.dtype, np.integer)):
        raise MapError(f"grid: dtype {array.dtype}; expected a bool obstacle grid or a float cost grid")
    costs = np.ascontiguousarray(array, dtype=np.float64)
    bad = ~((costs >= 1.0) | (costs == _INF))  # NaN and -inf fail both tests
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise MapError(f"grid: cost[{r}, {c}] = {float(costs[r, c])!r}; expected every cost >= 1.0 or inf "
                       f"(impassable), {int(bad.sum())} cell(s) out of range")
    return costs


def check_cell(costs: np.ndarray, cell, name: str, *, passable: bool = True) -> tuple[int, int]:
    """``cell`` as a (row, col) tuple of ints; MapError (a ValueError) naming ``name`` when it is not a pair,
    lies outside the grid, or (when ``passable``) is on an impassable cell."""
    try:
        row, col = (int(v) for v in cell)
    except (TypeError, ValueError):
        raise MapError(f"{name} = {cell!r}: expected a (row, col) pair of integers") from None
    height, width = costs.shape
    if not (0 <= row < height and 0 <= col < width):
        raise MapError(f"{name} = ({row}, {col}) is outside the {height}x{width} grid; expected "
                       f"0 <= row < {height} and 0 <= col < {width}")
    if passable and not costs[row, col] < _INF:
        raise MapError(f"{name} = ({row}, {col}) is on an impassable cell (cost inf); expected a passable "
                       "cell")
    return row, col


def distance_field(cost_or_obstacles: np.ndarray, goal, corner_cutting: bool = False) -> np.ndarray:
    """Exact cost-to-goal float64[H, W] from every cell (inf where unreachable, including obstacles).

    Computed without some extra obstacles, it is an admissible heuristic for A* with them (``heuristic=``
    the field, or code 2 in ``astar_kernel``): adding obstacles only removes moves and raises costs.
    """
    costs = to_cost_grid(cost_or_obstacles)
    goal_r, goal_c = check_cell(costs, goal, "goal")
    out = np.empty(costs.shape, dtype=np.float64)
    distance_field_kernel(costs, goal_r, goal_c, bool(corner_cutting), out)
    return out


def astar_path(grid: np.ndarray, start, goal, *, corner_cutting: bool = False,
               heuristic: str | np.ndarray = "octile") -> PlannedPath | None:
    """The cheapest path from ``start`` to ``goal`` ((row, col) tuples), or None when the goal is unreachable.

    ``grid`` is a bool obstacle grid or a float cost grid (see ``to_cost_grid``). ``heuristic`` is
    ``"octile"``, ``"euclidean"`` or a float64[H, W] admissible heuristic field for this goal (for instance a
    ``distance_field`` computed with fewer obstacles). MapError (a ValueError) for a start or goal outside
    the grid or on an impassable cell, or an unknown heuristic.
    """
    costs = to_cost_grid(grid)
    start_r, start_c = check_cell(costs, start, "start")
    goal_r, goal_c = check_cell(costs, goal, "goal")
    if isinstance(heuristic, str):
        if heuristic not in _HEURISTIC_CODES:
            raise MapError(f"heuristic = {heuristic!r}; expected 'octile', 'euclidean' or a float64[H, W] "
                           "field")
        code = _HEURISTIC_CODES[heuristic]
        h_field = np.zeros((1, 1), dtype=np.float64)
    else:
        h_field = np.ascontiguousarray(heuristic, dtype=np.float64)
        if h_field.shape != costs.shape:
            raise MapError(f"heuristic: field of shape {h_field.shape}; expected the grid's shape "
                           f"{costs.shape}")
        code = HEURISTIC_FIELD
    out_path = np.empty((costs.size, 2), dtype=np.int64)  # an optimal path never visits a cell twice
    length, path_cost = astar_kernel(costs, start_r, start_c, goal_r, goal_c, bool(corner_cutting), code,
                                     h_field, out_path)
    if length == 0:
        return None
    cells = out_path[:length].copy()
    cells.setflags(write=False)
    return PlannedPath(cells, float(path_cost))
