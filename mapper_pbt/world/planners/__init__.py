"""Path planners on the 8-connected cost grid: A*, exact distance fields, D* Lite and connected regions.

Contract. Cells are (row, col); a cost grid float64[H, W] holds the cost of entering each cell (>= 1, inf
for obstacles) and a bool obstacle grid means costs 1 / inf. Moving to a king's-move neighbour b costs
step_length * cost[b]; without corner cutting a diagonal move also needs both cells it passes by free. Every
planner here uses that one rule (``astar.move_cost``). Importing this package compiles nothing: the numba
kernels compile (and are cached on disk) on first call. No torch, no ray.
"""

from .astar import PlannedPath, astar_kernel, astar_path, distance_field, distance_field_kernel, to_cost_grid
from .connectivity import components, reachable
from .dstar_lite import DStarLite

__all__ = [
    "DStarLite",
    "PlannedPath",
    "astar_kernel",
    "astar_path",
    "components",
    "distance_field",
    "distance_field_kernel",
    "reachable",
    "to_cost_grid",
]
