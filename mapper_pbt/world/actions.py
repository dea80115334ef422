"""The 9 actions of the 8-connected grid, the same everywhere (world, planners, renderer, policies).

0 = wait, then 1..8 = N, NE, E, SE, S, SW, W, NW: clockwise from north, where north is row - 1.
Deltas are (d_row, d_col); a pose shown to users is (x, y) = (column, row).
"""

import numpy as np

WAIT, N, NE, E, SE, S, SW, W, NW = range(9)
NUM_ACTIONS = 9
ACTION_NAMES = ("wait", "N", "NE", "E", "SE", "S", "SW", "W", "NW")

#: (d_row, d_col) per action, int64 so that numba kernels index with it directly.
ACTION_DELTAS = np.array(
    [(0, 0), (-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1)], dtype=np.int64
)

#: Length of each step (octile metric): 1 orthogonal, sqrt(2) diagonal, 0 for waiting.
STEP_LENGTHS = np.sqrt((ACTION_DELTAS**2).sum(axis=1)).astype(np.float64)


def action_for_delta(d_row: int, d_col: int) -> int:
    """The action that moves by (d_row, d_col); ValueError for anything but a king's move."""
    for action, (dr, dc) in enumerate(ACTION_DELTAS):
        if dr == d_row and dc == d_col:
            return action
    raise ValueError(f"(d_row, d_col) = ({d_row}, {d_col}) is not a king's move; expected each in -1..1")
