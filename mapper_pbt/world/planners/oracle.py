"""The slow, obvious planner that the fast ones are tested against: Dijkstra in pure Python (dict + heapq).

Contract. Same graph as ``astar``: a cost grid (or bool obstacle grid, True = obstacle -> inf) gives the cost
of entering each cell; from a passable cell one may step to any of the 8 neighbours that is passable, paying
step_length * cost of the entered cell (step_length 1 or sqrt(2)); without corner cutting a diagonal step
also needs both cells it passes by to be passable. ``oracle_costs`` returns the cost-to-goal of every cell
that can reach the goal, ``oracle_cost`` one number (inf when unreachable). Written for obviousness, not
speed: tests only. It shares no code with the kernels it checks.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

NEIGHBOUR_DELTAS = [(-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1)]


def _costs(grid) -> np.ndarray:
    grid = np.asarray(grid)
    if grid.dtype == np.bool_:
        return np.where(grid, math.inf, 1.0)
    return grid.astype(np.float64)


def _passable(costs: np.ndarray, row: int, col: int) -> bool:
    height, width = costs.shape
    return 0 <= row < height and 0 <= col < width and math.isfinite(costs[row, col])


def moves(costs: np.ndarray, cell: tuple[int, int],
          corner_cutting: bool) -> list[tuple[tuple[int, int], float]]:
    """Every move out of ``cell`` as (next_cell, cost of the move)."""
    row, col = cell
    if not _passable(costs, row, col):
        return []
    result = []
    for dr, dc in NEIGHBOUR_DELTAS:
        nxt = (row + dr, col + dc)
        if not _passable(costs, *nxt):
            continue
        diagonal = dr != 0 and dc != 0
        if diagonal and not corner_cutting:
            if not (_passable(costs, row + dr, col) and _passable(costs, row, col + dc)):
                continue
        step = math.sqrt(2.0) if diagonal else 1.0
        result.append((nxt, step * float(costs[nxt])))
    return result


def oracle_costs(grid, goal: tuple[int, int], corner_cutting: bool = False) -> dict[tuple[int, int], float]:
    """{cell: cost-to-goal} for every cell that can reach ``goal`` (the goal itself at 0.0)."""
    costs = _costs(grid)
    height, width = costs.shape
    goal = (int(goal[0]), int(goal[1]))
    # Predecessors by brute force: p precedes u when u is among the moves out of p.
    predecessors: dict[tuple[int, int], list[tuple[tuple[int, int], float]]] = {}
    for row in range(height):
        for col in range(width):
            for nxt, step_cost in moves(costs, (row, col), corner_cutting):
                predecessors.setdefault(nxt, []).append(((row, col), step_cost))
    best = {goal: 0.0}
    done = set()
    queue = [(0.0, goal)]
    while queue:
        dist, cell = heapq.heappop(queue)
        if cell in done:
            continue
        done.add(cell)
        for prev, step_cost in predecessors.get(cell, []):
            candidate = dist + step_cost
            if candidate < best.get(prev, math.inf):
                best[prev] = candidate
                heapq.heappush(queue, (candidate, prev))
    return best


def oracle_cost(grid, start: tuple[int, int], goal: tuple[int, int], corner_cutting: bool = False,
                blocked: frozenset | set = frozenset()) -> float:
    """Cost of the cheapest path from ``start`` to ``goal`` by forward Dijkstra (inf when unreachable), never
    entering a cell of ``blocked`` (entities: they close cells but do not make corners, the world's rule)."""
    costs = _costs(grid)
    start = (int(start[0]), int(start[1]))
    goal = (int(goal[0]), int(goal[1]))
    best = {start: 0.0}
    done = set()
    queue = [(0.0, start)]
    while queue:
        dist, cell = heapq.heappop(queue)
        if cell == goal:
            return dist
        if cell in done:
            continue
        done.add(cell)
        for nxt, step_cost in moves(costs, cell, corner_cutting):
            candidate = dist + step_cost
            if nxt not in blocked and candidate < best.get(nxt, math.inf):
                best[nxt] = candidate
                heapq.heappush(queue, (candidate, nxt))
    return math.inf
