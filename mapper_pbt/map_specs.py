"""The map-spec grammar, its one owner: what a map name in a config, a suite or on the command line may be, and
the generators' parameter table that a ``generate:KIND?NAME=VALUE&...`` spec is checked against.

The config checks every spec when it is loaded and the world builds maps from them
(:mod:`mapper_pbt.world.generators`, :mod:`mapper_pbt.world.map_source`); both read the grammar here, so the
config does not import the world. A spec names one of three kinds of map entry:

- a fixed map: a bundled name, a ``.map`` file, a ``generate:`` spec with ``seed=``;
- a family: a ``generate:`` spec without ``seed=`` (one layout per seed, its ranges drawn per seed);
- ``'random'``: a uniform random map (the world's ``random_*`` settings).

Imports numpy only (the ranges are drawn from a seed by :func:`resolve`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import MapError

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


#: the three kinds of map entry (module doc)
FIXED, FAMILY, RANDOM = "fixed", "family", "random"


def varies_with_seed(spec: str) -> bool:
    """Whether map ``spec`` names a family of maps, one per seed ('random', a generate: spec without seed=)."""
    return entry_kind(spec) != FIXED


def entry_kind(spec: str) -> str:
    """FIXED, FAMILY or RANDOM (module doc)."""
    if spec == "random":
        return RANDOM
    if spec.startswith(SPEC_PREFIX):
        return FIXED if parse_spec(spec)[2] is not None else FAMILY
    return FIXED


def with_seed(spec: str, seed: int) -> str:
    """A family's spec with its seed: the identity of the member ``seed``."""
    return f"{spec}{'&' if '?' in spec else '?'}seed={seed}"


def spec_bounds(spec: str) -> tuple[int, int]:
    """The largest (height, width) a generate: spec can give: its ranges' (or the defaults') upper ends (the
    warehouse and random generators give exactly the drawn size, the rooms generator at most)."""
    kind, params, _ = parse_spec(spec)
    bounds = []
    for name in ("height", "width"):
        value = params.get(name, PARAMETERS[kind][name].default)
        bounds.append(int(max(value) if isinstance(value, list | tuple) else value))
    return bounds[0], bounds[1]
