"""Connected free regions of an obstacle grid under the planners' move rule.

Contract. ``components(obstacles, corner_cutting)`` labels each free cell with the id (0, 1, ... in reading
order of each region's first cell) of the region it belongs to, and obstacles with -1, where two cells are
connected when a sequence of allowed 8-connected moves joins them: the same moves as ``astar`` (without
corner cutting a diagonal step needs both cells it passes by free). That relation is symmetric, so regions
are well defined and ``reachable(labels, a, b)`` is one comparison. A BFS in numba, compiled on first call.
"""

from __future__ import annotations

import numba
import numpy as np

from .astar import MOVE_DELTAS, MOVE_LENGTHS, check_cell, move_cost, to_cost_grid


@numba.njit(cache=True)
def components_kernel(cost, corner_cutting, labels):
    """Fill ``labels[H, W]`` (int32) with region ids, -1 on impassable cells; returns the region count."""
    height, width = cost.shape
    labels[:, :] = -1
    queue = np.empty(height * width, dtype=np.int64)
    num_regions = 0
    for seed in range(height * width):
        seed_r = seed // width
        seed_c = seed - seed_r * width
        if labels[seed_r, seed_c] >= 0 or not cost[seed_r, seed_c] < np.inf:
            continue
        labels[seed_r, seed_c] = num_regions
        head = 0
        tail = 1
        queue[0] = seed
        while head < tail:
            u = queue[head]
            head += 1
            ur = u // width
            uc = u - ur * width
            for k in range(8):
                dr = MOVE_DELTAS[k, 0]
                dc = MOVE_DELTAS[k, 1]
                vr = ur + dr
                vc = uc + dc
                if vr < 0 or vr >= height or vc < 0 or vc >= width or labels[vr, vc] >= 0:
                    continue
                if move_cost(cost, ur, uc, dr, dc, MOVE_LENGTHS[k], corner_cutting) < np.inf:
                    labels[vr, vc] = num_regions
                    queue[tail] = vr * width + vc
                    tail += 1
        num_regions += 1
    return num_regions


def components(obstacles: np.ndarray, corner_cutting: bool = False) -> np.ndarray:
    """int32[H, W] region labels of the free cells (-1 on obstacles). ``obstacles`` is a bool grid (True =
    obstacle); a float cost grid is accepted too, its inf cells being the obstacles."""
    costs = to_cost_grid(obstacles)
    labels = np.empty(costs.shape, dtype=np.int32)
    components_kernel(costs, bool(corner_cutting), labels)
    return labels


def reachable(labels: np.ndarray, a, b) -> bool:
    """Whether cell ``b`` can be reached from cell ``a`` ((row, col) tuples) given ``components`` labels;
    False when either is an obstacle. MapError (a ValueError) for a cell outside the grid."""
    row_a, col_a = check_cell(labels, a, "a", passable=False)
    row_b, col_b = check_cell(labels, b, "b", passable=False)
    label = labels[row_a, col_a]
    return bool(label >= 0 and label == labels[row_b, col_b])
