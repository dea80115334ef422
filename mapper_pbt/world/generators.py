"""Procedural maps: warehouse layouts, random maps over a density range, rooms joined by doors, and mazes of
corridors one or more cells wide.

A user's site is not the paper's map (issue 12): a policy that has only seen `20_20` and `32_32` meets shelf
rows, narrow aisles and doors for the first time at deployment. Every generator here is a pure function of
its parameters and one integer seed, so a map is named by ``(kind, parameters, seed)`` and can be made again
anywhere; :func:`generate` returns a :class:`~mapper_pbt.world.maps.GridMap` whose name says all three.

Every generated map is checked as the bundled ones are (:func:`check_map`): its free space is one connected
region under the strict motion rule (no diagonal step past an obstacle, so it is connected under either
``world.corner_cutting``), and, when asked, a task of the given size can be placed on it. The random and
rooms generators are connected by construction (the random one keeps its largest region and fills the
rest); the warehouse generator places pallets only where they keep the floor connected.

Parameters that are ranges (``(lo, hi)``, both inclusive) are drawn per map from the seed, so one spec
describes a family of layouts (``shelf_length: (4, 10)``); a number is a range of one value.

    mapper-pbt maps generate warehouse --seed 3 --param height=41 --param width=57 --output site.map

Anywhere a map name is accepted (``world.map``, eval suites, ``render --map``), ``generate:KIND?NAME=VALUE&...``
names a generated map: ``generate:warehouse?height=41&width=57&shelf_length=4..8``. With ``seed=N`` in it the
map is fixed; without, the map's seed is the world's seed (``world.random_map_seed`` when set), so every
world of a run, and every episode of an evaluation setting, gets its own layout of the family. Training on a
new layout every episode, from one spec or a pool of them: ``world.map_draw: per_episode`` and
``world.map_pool`` (:mod:`mapper_pbt.world.map_source`); maps of one batched world may differ in size.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import MapError
from .maps import GridMap

#: the prefix of a generated map's spec wherever a map name is accepted
SPEC_PREFIX = "generate:"

Range = tuple[float, float]


def _range(name: str, value: Any, *, integer: bool, low: float, high: float | None = None) -> Range:
    """``value`` (a number or a (lo, hi) pair) as a checked range; MapError names the parameter."""
    pair = tuple(value) if isinstance(value, list | tuple) else (value, value)
    if len(pair) != 2 or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in pair):
        raise MapError(f"map generator: {name} = {value!r}; expected a number or a [low, high] pair")
    lo, hi = pair
    if integer and (lo != int(lo) or hi != int(hi)):
        raise MapError(f"map generator: {name} = {value!r}; expected whole numbers")
    bound = f"{low} <= low <= high" + (f" <= {high}" if high is not None else "")
    if not (low <= lo <= hi) or (high is not None and hi > high):
        raise MapError(f"map generator: {name} = {value!r}; expected {bound}")
    return (float(lo), float(hi))


def _draw(rng: np.random.Generator, bounds: Range, integer: bool) -> float:
    lo, hi = bounds
    if integer:
        return int(rng.integers(int(lo), int(hi) + 1))
    return float(lo if lo == hi else rng.uniform(lo, hi))


@dataclass(frozen=True)
class _Param:
    integer: bool
    low: float
    high: float | None
    default: Any
    doc: str


#: kind -> parameter -> its rule. Sizes are the whole map, border included.
PARAMETERS: dict[str, dict[str, _Param]] = {
    "warehouse": {
        "height": _Param(True, 8, 1024, (30, 50), "rows of the map"),
        "width": _Param(True, 8, 1024, (30, 60), "columns of the map"),
        "shelf_depth": _Param(True, 1, 4, 2, "rows of one shelf block (2: a double-sided rack)"),
        "shelf_length": _Param(True, 2, 64, (5, 10), "columns of one shelf block"),
        "aisle": _Param(True, 1, 8, (1, 2), "free rows between two rows of shelf blocks"),
        "cross_aisle": _Param(True, 1, 8, (1, 3), "free columns between two blocks of a row"),
        "margin": _Param(True, 1, 16, (1, 3), "free cells around the racks (the dock and the outer aisle)"),
        "pallets": _Param(False, 0.0, 0.2, (0.0, 0.02), "share of free cells given a single-cell pallet"),
    },
    "random": {
        "height": _Param(True, 4, 1024, (20, 40), "rows of the map"),
        "width": _Param(True, 4, 1024, (20, 40), "columns of the map"),
        "density": _Param(False, 0.0, 0.45, (0.1, 0.3), "share of cells drawn as obstacles"),
    },
    "rooms": {
        "height": _Param(True, 7, 1024, (25, 45), "rows of the map"),
        "width": _Param(True, 7, 1024, (25, 45), "columns of the map"),
        "room": _Param(True, 2, 64, (4, 8), "inner size of a room (rows and columns)"),
        "door": _Param(True, 1, 8, (1, 2), "width of a door"),
        "loops": _Param(False, 0.0, 1.0, (0.1, 0.4), "share of the walls between rooms that get a door "
                        "beyond the spanning tree (0: a perfect maze of rooms)"),
    },
    # A maze of corridors `corridor` cells wide between one-cell walls: rooms as wide as their doors, so every
    # passage is as narrow as the corridor (1: one agent at a time, the hard 60x65 map's passages).
    "maze": {
        "height": _Param(True, 5, 1024, (21, 41), "rows of the map"),
        "width": _Param(True, 5, 1024, (21, 41), "columns of the map"),
        "corridor": _Param(True, 1, 8, (1, 2), "width of every corridor"),
        "loops": _Param(False, 0.0, 1.0, (0.1, 0.3), "share of the walls beyond the spanning tree that are "
                        "opened (0: a perfect maze, one route between any two cells)"),
    },
}
KINDS = tuple(PARAMETERS)


def resolve(kind: str, params: Mapping[str, Any] | None, seed: int) -> dict[str, float]:
    """The concrete parameters of map ``seed`` of ``kind``: every range drawn from the seed."""
    if kind not in PARAMETERS:
        raise MapError(f"map generator {kind!r}: unknown; expected one of {', '.join(KINDS)}")
    params = dict(params or {})
    unknown = sorted(set(params) - set(PARAMETERS[kind]))
    if unknown:
        raise MapError(f"map generator {kind!r}: unknown parameter {unknown[0]!r}; expected one of "
                       f"{', '.join(PARAMETERS[kind])}")
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise MapError(f"map generator {kind!r}: seed = {seed!r}; expected an integer >= 0")
    rng = np.random.default_rng(np.random.SeedSequence([seed, KINDS.index(kind)]))
    out: dict[str, float] = {}
    for name, rule in PARAMETERS[kind].items():
        bounds = _range(f"{kind}.{name}", params.get(name, rule.default), integer=rule.integer, low=rule.low,
                        high=rule.high)
        out[name] = _draw(rng, bounds, rule.integer)
    return out


def generate(kind: str, seed: int, params: Mapping[str, Any] | None = None, *,
             num_agents: int = 0, num_dynamic: int = 0) -> GridMap:
    """Map ``seed`` of ``kind``, checked (:func:`check_map`) for a task of ``num_agents`` agents and
    ``num_dynamic`` dynamic obstacles. The name records the kind, the drawn size and the seed."""
    concrete = resolve(kind, params, seed)
    rng = np.random.default_rng(np.random.SeedSequence([seed, KINDS.index(kind), 1]))
    grid = _BUILDERS[kind](concrete, rng)
    name = f"{kind}_{grid.shape[0]}x{grid.shape[1]}_s{seed}"
    if params:
        name += "_" + _digest(params)
    result = GridMap(name, grid)
    check_map(result, num_agents=num_agents, num_dynamic=num_dynamic)
    return result


def _digest(params: Mapping[str, Any]) -> str:
    import hashlib
    import json

    text = json.dumps({k: params[k] for k in sorted(params)}, default=list)
    return hashlib.sha1(text.encode()).hexdigest()[:8]


def parse_value(text: str) -> float | tuple[float, float]:
    """A parameter's value as written in a spec or on the command line: a number, or a range ``LOW..HIGH``
    (``LOW,HIGH`` too); whole numbers come back as ints. ValueError otherwise."""
    parts = text.split("..") if ".." in text else text.split(",")
    if len(parts) > 2:
        raise ValueError(text)
    numbers = [float(v) for v in parts]
    numbers = [int(v) if v.is_integer() else v for v in numbers]
    return numbers[0] if len(numbers) == 1 else (numbers[0], numbers[1])


def parse_spec(spec: str) -> tuple[str, dict[str, Any], int | None]:
    """``generate:KIND?NAME=VALUE&...`` -> (kind, parameters, seed or None); VALUE is a number or LOW..HIGH.
    Checks the kind, the names and the ranges (MapError naming the part)."""
    if not spec.startswith(SPEC_PREFIX):
        raise MapError(f"map {spec!r}: a generated map's spec starts with {SPEC_PREFIX!r}")
    kind, _, query = spec[len(SPEC_PREFIX):].partition("?")
    params: dict[str, Any] = {}
    seed: int | None = None
    for part in filter(None, query.split("&")):
        name, sep, value = part.partition("=")
        if not sep or not name:
            raise MapError(f"map {spec!r}: {part!r} is not NAME=VALUE")
        try:
            parsed = parse_value(value)
        except ValueError:
            raise MapError(f"map {spec!r}: {name} = {value!r}; expected a number or LOW..HIGH") from None
        if name == "seed":
            if not isinstance(parsed, int) or parsed < 0:
                raise MapError(f"map {spec!r}: seed = {value!r}; expected an integer >= 0")
            seed = parsed
            continue
        params[name] = parsed
    try:
        resolve(kind, params, 0 if seed is None else seed)  # checks the kind, the names and the ranges
    except MapError as error:
        raise MapError(f"map {spec!r}: {str(error).removeprefix('map generator: ')}") from None
    return kind, params, seed


def from_spec(spec: str, seed: int = 0) -> GridMap:
    """The map a ``generate:`` spec names; ``seed`` is used when the spec gives none."""
    kind, params, fixed = parse_spec(spec)
    return generate(kind, fixed if fixed is not None else abs(int(seed)), params)


def check_map(grid: GridMap, *, num_agents: int = 0, num_dynamic: int = 0, seed: int = 0) -> None:
    """MapError unless the free space is one region under the strict motion rule and, when ``num_agents`` is
    given, a task of that size (distinct goals, starts and dynamic obstacles) can be placed."""
    from .planners.connectivity import components
    from .tasks import sample_task

    labels = components(grid.obstacles, corner_cutting=False)
    free = ~grid.obstacles
    regions = np.unique(labels[free])
    if len(regions) != 1:
        raise MapError(f"map {grid.name!r}: its free space falls into {len(regions)} regions; expected one "
                       "connected region")
    if num_agents or num_dynamic:
        sample_task(grid.obstacles, labels.astype(np.int64), num_agents, num_dynamic, None,
                    np.random.default_rng(seed))


def write_movingai(grid: GridMap) -> str:
    """The map as a MovingAI ``.map`` file ('@' obstacle, '.' free), read back by ``maps.parse_movingai``."""
    rows = ["".join("@" if cell else "." for cell in row) for row in grid.obstacles]
    return f"type octile\nheight {grid.height}\nwidth {grid.width}\nmap\n" + "\n".join(rows) + "\n"


# ---------------------------------------------------------------------- builders
def _keep_largest_region(grid: np.ndarray) -> np.ndarray:
    from .planners.connectivity import components

    labels = components(grid, corner_cutting=False)
    free = ~grid
    if not free.any():
        return grid
    sizes = np.bincount(labels[free])
    keep = int(np.argmax(sizes))
    return grid | (labels != keep)


def _random(p: Mapping[str, float], rng: np.random.Generator) -> np.ndarray:
    h, w = int(p["height"]), int(p["width"])
    grid = rng.random((h, w)) < p["density"]
    grid[rng.integers(h), rng.integers(w)] = False  # at least one free cell
    return _keep_largest_region(grid)


def _warehouse(p: Mapping[str, float], rng: np.random.Generator) -> np.ndarray:
    h, w = int(p["height"]), int(p["width"])
    depth, length = int(p["shelf_depth"]), int(p["shelf_length"])
    aisle, cross, margin = int(p["aisle"]), int(p["cross_aisle"]), int(p["margin"])
    grid = np.zeros((h, w), dtype=bool)
    # As many blocks as fit inside the margin, the rack area centred (the leftover split on both sides).
    n_rows = max(0, (h - 2 * margin + aisle) // (depth + aisle))
    n_cols = max(0, (w - 2 * margin + cross) // (length + cross))
    top = margin + (h - 2 * margin - (n_rows * (depth + aisle) - aisle)) // 2
    left = margin + (w - 2 * margin - (n_cols * (length + cross) - cross)) // 2
    for i in range(n_rows):
        for j in range(n_cols):
            r, c = top + i * (depth + aisle), left + j * (length + cross)
            grid[r:r + depth, c:c + length] = True
    from .planners.connectivity import components

    # Pallets: single cells in the aisles, each kept only if the floor stays one region.
    free_cells = np.flatnonzero(~grid.reshape(-1))
    count = int(round(p["pallets"] * len(free_cells)))
    for cell in rng.permutation(free_cells)[:count]:
        grid.flat[cell] = True
        labels = components(grid, corner_cutting=False)
        if len(np.unique(labels[~grid])) != 1:
            grid.flat[cell] = False
    return grid


def _rooms(p: Mapping[str, float], rng: np.random.Generator) -> np.ndarray:
    h, w = int(p["height"]), int(p["width"])
    room, door = int(p["room"]), int(p["door"])
    door = min(door, room)
    rows, cols = max(1, (h - 1) // (room + 1)), max(1, (w - 1) // (room + 1))
    grid = np.ones((h, w), dtype=bool)

    def origin(i: int, j: int) -> tuple[int, int]:
        return 1 + i * (room + 1), 1 + j * (room + 1)

    for i in range(rows):
        for j in range(cols):
            r0, c0 = origin(i, j)
            grid[r0:r0 + room, c0:c0 + room] = False
    # Walls between neighbouring rooms; a random spanning tree of them gets doors (a maze of rooms), then a
    # share `loops` of the others.
    walls = [((i, j), (i + 1, j)) for i in range(rows - 1) for j in range(cols)]
    walls += [((i, j), (i, j + 1)) for i in range(rows) for j in range(cols - 1)]
    order = rng.permutation(len(walls))
    parent = list(range(rows * cols))

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    extra = []
    for k in order:
        (a, b) = walls[k]
        ra, rb = find(a[0] * cols + a[1]), find(b[0] * cols + b[1])
        if ra != rb:
            parent[ra] = rb
            _open_door(grid, walls[k], origin, room, door, rng)
        else:
            extra.append(k)
    for k in extra:
        if rng.random() < p["loops"]:
            _open_door(grid, walls[k], origin, room, door, rng)
    # The rows and columns no whole room fits in are cut off rather than left as solid wall.
    return grid[: min(h, rows * (room + 1) + 1), : min(w, cols * (room + 1) + 1)]


def _open_door(grid: np.ndarray, wall: tuple[tuple[int, int], tuple[int, int]],
               origin: Callable[[int, int], tuple[int, int]], room: int, door: int,
               rng: np.random.Generator) -> None:
    (i, j), (i2, j2) = wall
    r0, c0 = origin(i, j)
    offset = int(rng.integers(0, room - door + 1))
    if i2 == i + 1:  # the wall row below room (i, j)
        grid[r0 + room, c0 + offset:c0 + offset + door] = False
    else:  # the wall column right of room (i, j)
        grid[r0 + offset:r0 + offset + door, c0 + room] = False


def _maze(p: Mapping[str, float], rng: np.random.Generator) -> np.ndarray:
    corridor = int(p["corridor"])
    return _rooms({"height": p["height"], "width": p["width"], "room": corridor, "door": corridor,
                   "loops": p["loops"]}, rng)


_BUILDERS: dict[str, Callable[[Mapping[str, float], np.random.Generator], np.ndarray]] = {
    "warehouse": _warehouse, "random": _random, "rooms": _rooms, "maze": _maze,
}


# ---------------------------------------------------------------------- the `maps` command
def _parse_param(text: str) -> tuple[str, Any]:
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise MapError(f"--param {text!r}: expected NAME=VALUE or NAME=LOW,HIGH")
    try:
        return name.strip(), parse_value(value)
    except ValueError:
        raise MapError(f"--param {text!r}: value {value!r} is not a number or a LOW,HIGH (LOW..HIGH) pair") from None


def main_maps(args: Any) -> int:
    from pathlib import Path

    from ..results.files import atomic_write
    from .maps import bundled_names, load_map

    command = getattr(args, "maps_command", None) or "list"
    if command == "list":
        for name in bundled_names():
            m = load_map(name)
            print(f"{name:12s} {m.height:4d} x {m.width:<4d} obstacles {100 * m.obstacles.mean():5.1f}%")
        return 0
    if args.kind not in PARAMETERS:
        raise MapError(f"maps generate: kind {args.kind!r}: expected one of {', '.join(KINDS)}")
    if args.list_params:
        for name, rule in PARAMETERS[args.kind].items():
            print(f"{name:14s} default {rule.default!s:14s} {rule.doc}")
        return 0
    params = dict(_parse_param(text) for text in args.params)
    grid = generate(args.kind, args.seed, params, num_agents=args.agents, num_dynamic=args.dynamic)
    text = write_movingai(grid)
    if args.output is None:
        print(text, end="")
        return 0
    out = Path(args.output)
    if out.suffix != ".map":
        raise MapError(f"--output {args.output!r}: expected a file name ending in .map")
    atomic_write(out, lambda f: f.write(text.encode()))
    print(f"wrote {out} ({grid.name}: {grid.height} x {grid.width}, obstacles {100 * grid.obstacles.mean():.1f}%)")
    return 0
