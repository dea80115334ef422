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
from typing import Any

import numpy as np

from ..errors import MapError
from ..map_specs import (  # noqa: F401 (the grammar's public names, here as before)
    KINDS,
    PARAMETERS,
    SPEC_PREFIX,
    Range,
    parse_spec,
    parse_value,
    resolve,
)
from .grid import GridMap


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
