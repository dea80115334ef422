"""The map value every layer of the world passes around: :class:`GridMap`, a named, read-only boolean grid
(True = static obstacle). Reading and writing map files and loading maps by name are :mod:`mapper_pbt.world.maps`;
making them, :mod:`mapper_pbt.world.generators`; both build this. Imports numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import MapError


@dataclass(frozen=True)
class GridMap:
    """A static map. ``obstacles`` is read-only; ``markers`` holds letters placed on an ASCII map."""

    name: str
    obstacles: np.ndarray
    markers: dict[str, list[tuple[int, int]]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        grid = np.ascontiguousarray(self.obstacles, dtype=bool)
        grid.setflags(write=False)
        object.__setattr__(self, "obstacles", grid)
        if grid.ndim != 2 or grid.shape[0] < 1 or grid.shape[1] < 1:
            raise MapError(f"map {self.name!r}: expected a 2-D grid, got shape {grid.shape}")
        if grid.all():
            raise MapError(f"map {self.name!r}: has no free cell ({grid.shape[0]}x{grid.shape[1]}, all obstacles)")

    @property
    def height(self) -> int:
        return self.obstacles.shape[0]

    @property
    def width(self) -> int:
        return self.obstacles.shape[1]

    @property
    def num_free(self) -> int:
        return int((~self.obstacles).sum())
