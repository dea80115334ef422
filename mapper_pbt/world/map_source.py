"""Where a world's maps come from: ``world.map``, ``world.map_pool`` and ``world.map_draw`` (issue 12).

A policy that has only met the paper's maps fails on a warehouse; training on many layouts needs a world
whose map changes. A :class:`MapSource` turns a world's configuration into maps::

    source = MapSource(world_config)
    source.capacity                        (H, W): the largest map it can give (a BatchedWorld is this large)
    source.per_episode                     map_draw == 'per_episode'
    source.for_world(world_seed)           per_world: the map a world keeps for the run
    source.for_episode(world_seed, e)      per_episode: the map of episode e of a world
    source.identity(world_seed, e)         the same map's identity, without building it

Entries are ``map_pool`` (or ``(map,)`` without one), each of three kinds (:mod:`mapper_pbt.map_specs`, the
spec grammar):

- a fixed map: a bundled name, a ``.map`` file, a ``generate:`` spec with ``seed=``: loaded once;
- a family: a ``generate:`` spec without ``seed=``: one layout per seed (its ranges drawn per seed);
- ``'random'``: a uniform random map of ``random_height x random_width`` at ``random_density``.

The seeds: ``per_world``, a pool entry from the world's seed (:func:`~mapper_pbt.seeds.world_map_entry`) and a
family's or random map's seed = the world's seed (``random_map_seed`` when set), as before pools existed;
``per_episode``, entry and map seed from (world seed, episode index) (:func:`~mapper_pbt.seeds.episode_map`:
bit 45 set, bit 46 only in an evaluation world, so training never draws an evaluation suite's layout).

A map's **identity** names it so that it can be built again, and is what an episode row's ``map`` column holds:
the entry itself for a fixed map, the spec with ``&seed=N`` for a family member (``maps.load_map(identity)``,
or ``mapper-pbt maps generate KIND --seed N --param ...``), and the random map's name
``random_HxW_DENSITY_SEED`` (``maps.random_map(H, W, DENSITY, SEED)``). The capacity is the largest size a map
of the pool can have: a fixed map's shape, a family's upper ``height`` and ``width`` (their defaults when the
spec leaves them out), ``random_height x random_width``; a smaller map sits in the top-left corner of the
world and every cell beyond it is an obstacle (``mapper_pbt.world``). Imports numpy and the map modules only.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..config import WorldConfig
from ..errors import MapError
from ..map_specs import FAMILY, FIXED, RANDOM, entry_kind, spec_bounds, varies_with_seed, with_seed  # noqa: F401
from ..seeds import episode_map, world_map_entry
from .maps import GridMap, load_map, random_map


@dataclass(frozen=True)
class DrawnMap:
    """One map a world plays on: its identity (module doc), the grid, which pool entry gave it and whether
    it is a fixed map (the same for every seed, so its goal pool and landmarks can be shared)."""

    identity: str
    grid: GridMap
    entry: int
    fixed: bool


class MapSource:
    """The maps of one world configuration (module doc)."""

    def __init__(self, world: WorldConfig) -> None:
        self.world = world
        self.entries: tuple[str, ...] = tuple(world.map_pool) if world.map_pool else (world.map,)
        self.pooled = world.map_pool is not None
        self.per_episode = world.map_draw == "per_episode"
        self.kinds = tuple(entry_kind(e) for e in self.entries)
        self._fixed: dict[int, GridMap] = {}
        heights, widths = [], []
        for index, (entry, kind) in enumerate(zip(self.entries, self.kinds, strict=True)):
            if kind == FIXED:
                grid = self._fixed_grid(index)
                heights.append(grid.height)
                widths.append(grid.width)
            elif kind == FAMILY:
                h, w = spec_bounds(entry)
                heights.append(h)
                widths.append(w)
            else:
                heights.append(world.random_height)
                widths.append(world.random_width)
        self.capacity = (max(heights), max(widths))

    @property
    def varies(self) -> bool:
        """Whether some entry gives a different map per seed (a world then needs a private map slot)."""
        return any(kind != FIXED for kind in self.kinds)

    def fixed_maps(self) -> list[DrawnMap]:
        """Every fixed entry's map, once per identity, in pool order."""
        seen: dict[str, DrawnMap] = {}
        for index, kind in enumerate(self.kinds):
            if kind == FIXED and self.entries[index] not in seen:
                seen[self.entries[index]] = DrawnMap(self.entries[index], self._fixed_grid(index), index, True)
        return list(seen.values())

    def _fixed_grid(self, index: int) -> GridMap:
        if index not in self._fixed:
            try:
                self._fixed[index] = load_map(self.entries[index])
            except MapError as error:
                raise self._named(index, error) from None
        return self._fixed[index]

    def _named(self, index: int, error: MapError) -> MapError:
        """A pool entry's error, naming the entry (``map_pool[i] = '...': ...``); a lone map's as it was."""
        return MapError(f"map_pool[{index}] = {self.entries[index]!r}: {error}") if self.pooled else error

    # ------------------------------------------------------------------ drawing
    def _choice(self, world_seed: int, episode: int | None) -> tuple[int, int]:
        """(entry, map seed) of a world (episode None) or of one of its episodes."""
        if episode is not None and self.per_episode:
            return episode_map(world_seed, episode, len(self.entries))
        w = self.world
        seed = w.random_map_seed if w.random_map_seed is not None else int(world_seed)
        return world_map_entry(world_seed, len(self.entries)), seed

    def _identity(self, entry: int, seed: int) -> str:
        kind, spec = self.kinds[entry], self.entries[entry]
        if kind == FIXED:
            return spec
        if kind == FAMILY:
            return with_seed(spec, abs(int(seed)))
        w = self.world
        return f"random_{w.random_height}x{w.random_width}_{w.random_density:g}_{seed}"

    def _build(self, entry: int, seed: int) -> DrawnMap:
        kind, spec = self.kinds[entry], self.entries[entry]
        if kind == FIXED:
            return DrawnMap(spec, self._fixed_grid(entry), entry, True)
        w = self.world
        try:
            if kind == FAMILY:
                from .generators import from_spec

                grid = from_spec(spec, abs(int(seed)))
            else:
                grid = random_map(w.random_height, w.random_width, w.random_density, seed)
        except MapError as error:
            raise self._named(entry, error) from None
        if grid.height > self.capacity[0] or grid.width > self.capacity[1]:
            raise MapError(f"map {self._identity(entry, seed)!r}: {grid.height} x {grid.width} exceeds the pool's "
                           f"bound {self.capacity[0]} x {self.capacity[1]}")
        return DrawnMap(self._identity(entry, seed), grid, entry, False)

    def build(self, entry: int, seed: int) -> DrawnMap:
        """Pool entry ``entry`` with map seed ``seed`` (a fixed entry ignores the seed)."""
        return self._build(entry, seed)

    def for_world(self, world_seed: int) -> DrawnMap:
        """The map a world keeps for the run (``map_draw: per_world``)."""
        return self._build(*self._choice(world_seed, None))

    def for_episode(self, world_seed: int, episode: int) -> DrawnMap:
        """The map of episode ``episode`` of a world (per_episode; per_world: the world's map)."""
        return self._build(*self._choice(world_seed, episode))

    def identity(self, world_seed: int, episode: int) -> str:
        """The identity of :meth:`for_episode`'s map, without building it."""
        return self._identity(*self._choice(world_seed, episode))
