"""Maps: MovingAI ``.map`` files, the paper's bundled maps, random maps and small ASCII maps for tests.

A map is a boolean array ``obstacles[row, col]`` (True = static obstacle); row r of a ``.map`` file is grid
row r (y = r) and character c is column c (x = c). The bundled maps are the MAPPER authors' maps, converted
to MovingAI format (``shared/maps/mapper-paper``, from the public repository FreeformRobotics/AB_Mapper).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import MapError
from .grid import GridMap  # noqa: F401 (maps.GridMap, as before)

#: Characters read as obstacles. MovingAI: '@' and 'O' out of bounds, 'T' trees, 'W' water; '#' for ASCII.
OBSTACLE_CHARS = frozenset("@OTW#")
#: Characters read as free. MovingAI: '.', 'G' ground, 'S' swamp.
FREE_CHARS = frozenset(".GS")


def bundled_names() -> list[str]:
    """Names of the maps shipped in the package (``20_20``, ``32_32``, ``60_65_hard``, ``120_130``, ...)."""
    folder = resources.files("mapper_pbt") / "data" / "maps"
    return sorted(p.name[: -len(".map")] for p in folder.iterdir() if p.name.endswith(".map"))


def parse_movingai(text: str, name: str = "map") -> GridMap:
    """Parse the MovingAI benchmark format (``type``, ``height``, ``width``, ``map``, then the rows)."""
    lines = text.splitlines()
    header: dict[str, str] = {}
    index = 0
    while index < len(lines):
        line = lines[index].strip()
        index += 1
        if not line:
            continue
        if line.lower() == "map":
            break
        key, _, value = line.partition(" ")
        header[key.lower()] = value.strip()
    else:
        raise MapError(f"map {name!r}: no 'map' line; expected the MovingAI header (type, height, width, map)")
    try:
        height, width = int(header["height"]), int(header["width"])
    except (KeyError, ValueError):
        raise MapError(f"map {name!r}: header needs integer 'height' and 'width', got {header}") from None
    rows = [row.rstrip("\r\n") for row in lines[index : index + height]]
    if len(rows) != height or any(len(row) < width for row in rows):
        raise MapError(f"map {name!r}: expected {height} rows of {width} characters after 'map', got "
                       f"{len(rows)} rows of lengths {sorted({len(r) for r in rows})}")
    return _grid_from_rows([row[:width] for row in rows], name, allow_markers=False)


def from_ascii(text: str, name: str = "ascii") -> GridMap:
    """A small hand-drawn map: '.' free, '#' or '@' obstacle, any letter a free cell with a marker.

    Leading and trailing blank lines and common indentation are ignored, so maps can be written inline in
    tests. ``markers['A']`` lists the (row, col) cells marked 'A', in reading order.
    """
    rows = [line.strip() for line in text.strip("\n").splitlines() if line.strip()]
    return _grid_from_rows(rows, name, allow_markers=True)


def _grid_from_rows(rows: list[str], name: str, allow_markers: bool) -> GridMap:
    if not rows:
        raise MapError(f"map {name!r}: empty")
    width = len(rows[0])
    if any(len(row) != width for row in rows):
        raise MapError(f"map {name!r}: rows have different lengths {sorted({len(r) for r in rows})}")
    grid = np.zeros((len(rows), width), dtype=bool)
    markers: dict[str, list[tuple[int, int]]] = {}
    for r, row in enumerate(rows):
        for c, char in enumerate(row):
            if char in OBSTACLE_CHARS:
                grid[r, c] = True
            elif char in FREE_CHARS:
                continue
            elif allow_markers and char.isalnum():
                markers.setdefault(char, []).append((r, c))
            else:
                raise MapError(f"map {name!r}: row {r} column {c}: unknown character {char!r}; expected '.' "
                               "(free) or '@' (obstacle)")
    return GridMap(name, grid, markers)


def random_map(height: int, width: int, density: float, seed: int) -> GridMap:
    """A random map: each cell an obstacle with probability ``density`` (rectangles allowed)."""
    if height < 1 or width < 1:
        raise MapError(f"random map: height and width must be >= 1, got {height}x{width}")
    if not 0.0 <= density < 1.0:
        raise MapError(f"random map: density = {density!r}; expected 0 <= density < 1")
    rng = np.random.default_rng(seed)
    grid = rng.random((height, width)) < density
    if grid.all():
        grid[rng.integers(height), rng.integers(width)] = False
    return GridMap(f"random_{height}x{width}_{density:g}_{seed}", grid)


def load_map(spec: str, *, random_height: int = 32, random_width: int = 32, random_density: float = 0.15,
             seed: int = 0) -> GridMap:
    """A map by bundled name, ``.map`` path, ``'random'`` (then the random_* arguments and seed apply) or a
    generated map's spec ``generate:KIND?...`` (:mod:`mapper_pbt.world.generators`; seed applies unless it gives
    one)."""
    if spec == "random":
        return random_map(random_height, random_width, random_density, seed)
    if spec.startswith("generate:"):
        from .generators import from_spec

        return from_spec(spec, seed)
    names = bundled_names()
    if spec in names:
        text = (resources.files("mapper_pbt") / "data" / "maps" / f"{spec}.map").read_text()
        return parse_movingai(text, spec)
    path = Path(spec)
    if path.suffix == ".map" or path.exists():
        try:
            text = path.read_text()
        except OSError as error:
            raise MapError(f"map {spec!r}: cannot read ({error.strerror})") from None
        return parse_movingai(text, path.stem)
    raise MapError(f"map {spec!r}: not a bundled map, a .map file, 'random' or 'generate:KIND?...'; bundled maps: "
                   f"{', '.join(names)}")
