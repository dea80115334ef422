"""D* Lite (Koenig & Likhachev 2002, the optimised version with the key modifier km) on the 8-connected grid.

Contract. Same graph as ``astar``: entering cell b from a costs step_length * cost[b], both cells must be
passable, and without corner cutting a diagonal move needs both cells it passes by passable. The search runs
backwards from the fixed goal, so after the agent moves (``move_start``) and cells change cost
(``update_costs``) a ``compute()`` repairs only what changed. Call sequence::

    planner = DStarLite(obstacles, start, goal)
    planner.compute()                      # also done implicitly by the queries below
    while planner.next_cell() is not None:
        planner.move_start(planner.next_cell())
        planner.update_costs(cells, new_costs)    # optional: cells int64[K, 2], costs >= 1 or inf
        planner.compute()

Queries (``cost_to_goal``, ``next_cell``, ``path``) answer for the current start on the current costs. The
state (g, rhs, an indexed binary heap keyed (k1, k2, cell)) lives in preallocated arrays that numba kernels
update in place; the kernels compile on first call. Changing one cell changes the edges into it, out of it
and the diagonal edges passing by it, whose sources are all among the cell and its 8 neighbours: those 9
vertices get their rhs recomputed.
"""

from __future__ import annotations

import numba
import numpy as np

from ...errors import MapError
from .astar import MOVE_DELTAS, MOVE_LENGTHS, check_cell, move_cost, octile, to_cost_grid

_INF = np.inf


# ---------------------------------------------------------------------------------------------------------
# The indexed heap: heap[0:size] holds cells, pos[cell] their slot (-1 when absent), keys[cell] = (k1, k2).
# size lives in size_box[0] so that every kernel can update it in place.


@numba.njit(cache=True)
def _less(keys, a, b):
    if keys[a, 0] != keys[b, 0]:
        return keys[a, 0] < keys[b, 0]
    if keys[a, 1] != keys[b, 1]:
        return keys[a, 1] < keys[b, 1]
    return a < b


@numba.njit(cache=True)
def _sift_up(keys, heap, pos, i):
    cell = heap[i]
    while i > 0:
        parent = (i - 1) // 2
        other = heap[parent]
        if _less(keys, cell, other):
            heap[i] = other
            pos[other] = i
            i = parent
        else:
            break
    heap[i] = cell
    pos[cell] = i


@numba.njit(cache=True)
def _sift_down(keys, heap, pos, size, i):
    cell = heap[i]
    while True:
        child = 2 * i + 1
        if child >= size:
            break
        if child + 1 < size and _less(keys, heap[child + 1], heap[child]):
            child += 1
        other = heap[child]
        if _less(keys, other, cell):
            heap[i] = other
            pos[other] = i
            i = child
        else:
            break
    heap[i] = cell
    pos[cell] = i


@numba.njit(cache=True)
def _heap_set(keys, heap, pos, size_box, cell, k1, k2):
    """Insert ``cell`` with key (k1, k2), or move it to that key when already queued."""
    keys[cell, 0] = k1
    keys[cell, 1] = k2
    i = pos[cell]
    if i < 0:
        i = size_box[0]
        size_box[0] += 1
        heap[i] = cell
        pos[cell] = i
        _sift_up(keys, heap, pos, i)
    else:
        _sift_up(keys, heap, pos, i)
        _sift_down(keys, heap, pos, size_box[0], pos[cell])


@numba.njit(cache=True)
def _heap_remove(keys, heap, pos, size_box, cell):
    i = pos[cell]
    pos[cell] = -1
    size = size_box[0] - 1
    size_box[0] = size
    if i < size:
        last = heap[size]
        heap[i] = last
        pos[last] = i
        _sift_up(keys, heap, pos, i)
        _sift_down(keys, heap, pos, size, pos[last])


# ---------------------------------------------------------------------------------------------------------
# D* Lite proper. Cells are flat indices r * W + c; start, goal likewise.


@numba.njit(cache=True)
def _heuristic(width, a, b):
    ar = a // width
    br = b // width
    return octile(ar - br, (a - ar * width) - (b - br * width))


@numba.njit(cache=True)
def _min_successor(cost, g, width, s, corner_cutting):
    """min over moves s -> s' of c(s, s') + g(s'), and the first s' (in action order) attaining it (-1 if
    none is finite)."""
    height = cost.shape[0]
    sr = s // width
    sc = s - sr * width
    best = _INF
    best_cell = -1
    for k in range(8):
        dr = MOVE_DELTAS[k, 0]
        dc = MOVE_DELTAS[k, 1]
        vr = sr + dr
        vc = sc + dc
        if vr < 0 or vr >= height or vc < 0 or vc >= width:
            continue
        w = move_cost(cost, sr, sc, dr, dc, MOVE_LENGTHS[k], corner_cutting)
        if not w < _INF:
            continue
        v = vr * width + vc
        value = w + g[v]
        if value < best:
            best = value
            best_cell = v
    return best, best_cell


@numba.njit(cache=True)
def _update_vertex(g, rhs, keys, heap, pos, size_box, width, u, start, km):
    if g[u] != rhs[u]:
        m = min(g[u], rhs[u])
        _heap_set(keys, heap, pos, size_box, u, m + _heuristic(width, start, u) + km, m)
    elif pos[u] >= 0:
        _heap_remove(keys, heap, pos, size_box, u)


@numba.njit(cache=True)
def compute_kernel(cost, g, rhs, keys, heap, pos, size_box, start, goal, km, corner_cutting):
    """ComputeShortestPath. Stops once start is locally consistent (g == rhs, the unoptimised test, so that
    g(start) is final) and no queued key sorts below start's. Returns the number of vertices expanded."""
    height, width = cost.shape
    expanded = 0
    while size_box[0] > 0:
        u = heap[0]
        k_old1 = keys[u, 0]
        k_old2 = keys[u, 1]
        m_start = min(g[start], rhs[start])
        ks1 = m_start + km  # h(start, start) = 0
        top_below_start = k_old1 < ks1 or (k_old1 == ks1 and k_old2 < m_start)
        if not (top_below_start or rhs[start] != g[start]):
            break
        expanded += 1
        m_u = min(g[u], rhs[u])
        k_new1 = m_u + _heuristic(width, start, u) + km
        k_new2 = m_u
        ur = u // width
        uc = u - ur * width
        if k_old1 < k_new1 or (k_old1 == k_new1 and k_old2 < k_new2):
            _heap_set(keys, heap, pos, size_box, u, k_new1, k_new2)
        elif g[u] > rhs[u]:
            # Overconsistent: settle g(u) and let the predecessors s see the cheaper route through u.
            g[u] = rhs[u]
            _heap_remove(keys, heap, pos, size_box, u)
            for k in range(8):
                dr = MOVE_DELTAS[k, 0]
                dc = MOVE_DELTAS[k, 1]
                sr = ur - dr
                sc = uc - dc
                if sr < 0 or sr >= height or sc < 0 or sc >= width:
                    continue
                s = sr * width + sc
                if s == goal:
                    continue
                w = move_cost(cost, sr, sc, dr, dc, MOVE_LENGTHS[k], corner_cutting)
                if w < _INF and w + g[u] < rhs[s]:
                    rhs[s] = w + g[u]
                    _update_vertex(g, rhs, keys, heap, pos, size_box, width, s, start, km)
        else:
            # Underconsistent: g(u) was too low; every vertex whose rhs went through u is recomputed.
            g_old = g[u]
            g[u] = _INF
            for k in range(8):
                dr = MOVE_DELTAS[k, 0]
                dc = MOVE_DELTAS[k, 1]
                sr = ur - dr
                sc = uc - dc
                if sr < 0 or sr >= height or sc < 0 or sc >= width:
                    continue
                s = sr * width + sc
                if s == goal:
                    continue
                w = move_cost(cost, sr, sc, dr, dc, MOVE_LENGTHS[k], corner_cutting)
                if w < _INF and rhs[s] >= w + g_old:
                    rhs[s], _ = _min_successor(cost, g, width, s, corner_cutting)
                    _update_vertex(g, rhs, keys, heap, pos, size_box, width, s, start, km)
            # rhs(u) does not depend on g(u): only u's key, or whether it is queued at all, changes.
            _update_vertex(g, rhs, keys, heap, pos, size_box, width, u, start, km)
    return expanded


@numba.njit(cache=True)
def update_costs_kernel(cost, g, rhs, keys, heap, pos, size_box, cells, new_costs, start, goal, km,
                        corner_cutting):
    """Set cost[cells[i]] = new_costs[i], then recompute rhs of every vertex with a changed out-edge: each
    changed cell and its 8 neighbours (the corner cells of a diagonal edge are neighbours of both its ends).
    Returns the number of cells whose cost actually changed."""
    height, width = cost.shape
    changed = 0
    is_changed = np.zeros(cells.shape[0], dtype=np.bool_)
    for i in range(cells.shape[0]):
        r = cells[i, 0]
        c = cells[i, 1]
        if cost[r, c] == new_costs[i]:
            continue
        cost[r, c] = new_costs[i]
        is_changed[i] = True
        changed += 1
    if changed == 0:
        return 0
    for i in range(cells.shape[0]):
        if not is_changed[i]:
            continue
        r = cells[i, 0]
        c = cells[i, 1]
        for dr in range(-1, 2):
            for dc in range(-1, 2):
                vr = r + dr
                vc = c + dc
                if vr < 0 or vr >= height or vc < 0 or vc >= width:
                    continue
                v = vr * width + vc
                if v != goal:
                    rhs[v], _ = _min_successor(cost, g, width, v, corner_cutting)
                _update_vertex(g, rhs, keys, heap, pos, size_box, width, v, start, km)
    return changed


@numba.njit(cache=True)
def extract_path_kernel(cost, g, start, goal, corner_cutting, out):
    """Follow argmin c(s, s') + g(s') from start; writes cells into ``out``. Returns the length, 0 when the
    goal is unreachable, -1 when it needs more than ``out.shape[0]`` cells."""
    width = cost.shape[1]
    capacity = out.shape[0]
    if not g[start] < _INF:
        return 0
    s = start
    length = 0
    while True:
        if length >= capacity:
            return -1
        out[length, 0] = s // width
        out[length, 1] = s % width
        length += 1
        if s == goal:
            return length
        value, s = _min_successor(cost, g, width, s, corner_cutting)
        if s < 0 or not value < _INF:
            return 0


# ---------------------------------------------------------------------------------------------------------


class DStarLite:
    """Incremental shortest paths to a fixed goal while the start moves and cell costs change.

    ``grid`` is a bool obstacle grid or a float cost grid (copied; ``update_costs`` edits the copy). The
    start and the goal must be passable cells at construction; MapError (a ValueError) otherwise. Later,
    ``update_costs`` may block any cell, start and goal included: there is no move out of (or into) a blocked
    cell, so ``cost_to_goal`` is inf until it reopens (0.0 whenever start == goal).
    """

    def __init__(self, grid: np.ndarray, start, goal, *, corner_cutting: bool = False) -> None:
        self._cost = to_cost_grid(grid).copy()
        height, width = self._cost.shape
        start_r, start_c = check_cell(self._cost, start, "start")
        goal_r, goal_c = check_cell(self._cost, goal, "goal")
        self._width = width
        self._corner_cutting = bool(corner_cutting)
        num_cells = height * width
        self._start = start_r * width + start_c
        self._last_start = self._start  # s_last of the paper: where the start was when km was last updated
        self._goal = goal_r * width + goal_c
        self._km = 0.0
        self._g = np.full(num_cells, _INF)
        self._rhs = np.full(num_cells, _INF)
        self._keys = np.empty((num_cells, 2), dtype=np.float64)
        self._heap = np.empty(num_cells, dtype=np.int64)
        self._pos = np.full(num_cells, -1, dtype=np.int64)
        self._size = np.zeros(1, dtype=np.int64)
        self._rhs[self._goal] = 0.0
        _heap_set(self._keys, self._heap, self._pos, self._size, self._goal,
                  float(octile(start_r - goal_r, start_c - goal_c)), 0.0)
        self._dirty = True
        #: Vertices expanded by the last compute() that did work (a measure of how incremental it was).
        self.last_expanded = 0

    # -- state ----------------------------------------------------------------------------------------

    @property
    def start(self) -> tuple[int, int]:
        return divmod(self._start, self._width)

    @property
    def goal(self) -> tuple[int, int]:
        return divmod(self._goal, self._width)

    @property
    def costs(self) -> np.ndarray:
        """The current cost grid (a read-only view)."""
        view = self._cost.view()
        view.setflags(write=False)
        return view

    def _sync_km(self) -> None:
        # Keys already queued were computed for an older start; raising km by the distance the start moved
        # keeps them lower bounds of the keys they would have now (the heuristic obeys the triangle rule).
        if self._start != self._last_start:
            self._km += _heuristic(self._width, self._last_start, self._start)
            self._last_start = self._start

    # -- the algorithm --------------------------------------------------------------------------------

    def compute(self) -> None:
        """Bring g(start) and the path from start up to date with every move and cost change so far."""
        self._sync_km()
        if not self._dirty:
            return
        self.last_expanded = compute_kernel(self._cost, self._g, self._rhs, self._keys, self._heap, self._pos,
                                            self._size, self._start, self._goal, self._km,
                                            self._corner_cutting)
        self._dirty = False

    def move_start(self, cell) -> None:
        """The agent is now at ``cell`` (any cell of the grid, normally the ``next_cell()``)."""
        row, col = check_cell(self._cost, cell, "cell", passable=False)
        start = row * self._width + col
        if start != self._start:
            self._start = start
            self._dirty = True

    def update_costs(self, cells: np.ndarray, new_costs: np.ndarray) -> None:
        """Set the entering cost of each of ``cells`` (int64[K, 2] of (row, col)) to ``new_costs``
        (float64[K], each >= 1 or inf to block). The next compute() repairs what they affect."""
        cells = np.ascontiguousarray(cells, dtype=np.int64).reshape(-1, 2)
        new_costs = np.ascontiguousarray(new_costs, dtype=np.float64).reshape(-1)
        if new_costs.shape[0] != cells.shape[0]:
            raise MapError(f"update_costs: {cells.shape[0]} cells but {new_costs.shape[0]} costs; expected "
                           "one cost per cell")
        height, width = self._cost.shape
        outside = (cells[:, 0] < 0) | (cells[:, 0] >= height) | (cells[:, 1] < 0) | (cells[:, 1] >= width)
        if outside.any():
            row, col = cells[np.argmax(outside)]
            raise MapError(f"update_costs: cell ({row}, {col}) is outside the {height}x{width} grid; "
                           f"expected 0 <= row < {height} and 0 <= col < {width}")
        bad = ~((new_costs >= 1.0) | (new_costs == _INF))
        if bad.any():
            index = int(np.argmax(bad))
            raise MapError(f"update_costs: new_costs[{index}] = {float(new_costs[index])!r}; expected >= 1.0 "
                           "or inf")
        self._sync_km()
        changed = update_costs_kernel(self._cost, self._g, self._rhs, self._keys, self._heap, self._pos,
                                      self._size, cells, new_costs, self._start, self._goal, self._km,
                                      self._corner_cutting)
        if changed:
            self._dirty = True

    # -- queries --------------------------------------------------------------------------------------

    def cost_to_goal(self) -> float:
        """Cost of the cheapest path from the current start to the goal (inf when unreachable)."""
        self.compute()
        return float(self._g[self._start])

    def next_cell(self) -> tuple[int, int] | None:
        """The first step of a cheapest path from the start, or None at the goal or when it is unreachable."""
        self.compute()
        if self._start == self._goal or not self._g[self._start] < _INF:
            return None
        value, cell = _min_successor(self._cost, self._g, self._width, self._start, self._corner_cutting)
        if cell < 0 or not value < _INF:
            return None
        return divmod(int(cell), self._width)

    def path(self, max_len: int | None = None) -> np.ndarray:
        """Cells int64[L, 2] of a cheapest path start..goal inclusive; empty (0, 2) when unreachable.

        ``max_len`` caps L (the first max_len cells are returned); by default every cell of the grid.
        """
        capacity = self._g.shape[0] if max_len is None else int(max_len)
        if capacity < 0:
            raise MapError(f"max_len = {max_len!r}; expected a non-negative number of cells or None")
        self.compute()
        out = np.empty((capacity, 2), dtype=np.int64)
        length = extract_path_kernel(self._cost, self._g, self._start, self._goal, self._corner_cutting, out)
        if length < 0:
            length = capacity
        return out[:length].copy()
