"""The batched grid world: many worlds stepped together, agents as the batch dimension.

Call sequence::

    world = BatchedWorld(env_config, num_worlds=B, seed=s)     # world b is seeded s + b
    images, vectors = world.reset()                           # [B*N, 3, V, V] float32, [B*N, 3] float32
    while training:
        result = world.step(actions)                          # actions [B*N] ints in 0..8
        result.reward, result.reached, result.done, result.acted   # [B*N]
        for episode in world.pop_finished():                  # EpisodeMetrics of worlds that ended
            ...
        images, vectors = world.images, world.vectors         # rewritten in place every step

A world's episode is a pure function of its seed and episode index: the same seed gives the same episode bit
for bit, whatever other worlds are stepped beside it. With ``auto_reset`` an ended world starts its next
episode inside the same ``step`` (the observations returned are then the new episode's first).

Rules of one step (see ``_kernels`` for each phase): done agents wait for free; dynamic obstacles propose
their moves (LRA*), conflicts are resolved obstacles first, then agents in a random priority order; a
blocked agent stays and is penalised; rewards; waypoints advance; observations are built.

Maps: ``world.map`` (or ``world.map_pool``) is kept per world or drawn anew every episode
(``world.map_draw``, :mod:`mapper_pbt.world.map_source`); the world is as large as the largest map it can hold, a
smaller map sits in its top-left corner with obstacles beyond it, and ``episode_map_name`` names the map of a
finished episode.

The world allocates every array once, as one :class:`~mapper_pbt.world.state.WorldState` (``self.state``; each of
its arrays is also an attribute of the world, the same object), and the rules as one
:class:`~mapper_pbt.world.state.StepRules`; it resets worlds, calls the phases in order and collects metrics. A
controller reads a world through :meth:`BatchedWorld.view` (read-only), not through these arrays.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from ..config import EnvConfig
from ..errors import MapError
from ..seeds import drawn_map_pool_rng, episode_rng, goal_pool_rng
from .map_source import DrawnMap, MapSource
from .maps import GridMap
from .planners.astar import HEURISTIC_EUCLIDEAN, HEURISTIC_OCTILE, search_scratch
from .planners.connectivity import components
from .state import StepRules, WorldState, phase_states
from .tasks import Task, sample_task
from .views import STUCK_STEPS, EpisodeMetrics, StepResult, WorldView


def _kernels():
    from . import _kernels  # compiled on first use, cached on disk

    return _kernels


class _Phase:
    """A phase kernel bound to its state view and the rules, called with further integers (or arrays) of the
    same types every time. The first call goes through numba's dispatcher, which compiles or loads the kernel
    and checks the types; later calls go straight to that compiled entry point. The dispatcher would otherwise
    type the state tuple field by field in Python on every call, several times the cost of a small world's
    step."""

    def __init__(self, name: str, state: tuple, rules: StepRules) -> None:
        self.name = name
        self.bound = (state, rules)
        self.entry = None

    def __call__(self, *extra):
        args = self.bound + extra
        if self.entry is None:
            kernel = getattr(_kernels(), self.name)
            result = kernel(*args)
            overload = kernel.overloads.get(tuple(kernel.typeof_pyval(a) for a in args))
            self.entry = overload.entry_point if overload is not None else kernel
            return result
        return self.entry(*args)


def _read_only(array: np.ndarray) -> np.ndarray:
    view = array.view()
    view.flags.writeable = False
    return view


class BatchedWorld:
    """``num_worlds`` independent worlds of one configuration, stepped together."""

    def __init__(self, config: EnvConfig, num_worlds: int = 1, seed: int | list[int] = 0, *,
                 auto_reset: bool = True, maps: list[GridMap] | None = None, discount: float = 1.0) -> None:
        if num_worlds < 1:
            raise ValueError(f"num_worlds = {num_worlds}: expected >= 1")
        if not 0.0 < discount <= 1.0:
            raise ValueError(f"discount = {discount!r}: expected 0 < discount <= 1")
        self.config = config
        self.discount = float(discount)  # gamma of EpisodeMetrics.discounted_returns; 1: the return itself
        wcfg, ocfg = config.world, config.observation
        self.num_worlds = num_worlds
        self.seeds = list(seed) if isinstance(seed, list | tuple) else [int(seed) + b for b in range(num_worlds)]
        if len(self.seeds) != num_worlds:
            raise ValueError(f"seed: {len(self.seeds)} seeds for {num_worlds} worlds")
        self.auto_reset = auto_reset
        # Where the maps come from (map_source): given by hand, kept per world, or drawn per episode.
        self.source = MapSource(wcfg) if maps is None else None
        self.per_episode = self.source is not None and self.source.per_episode
        if maps is None:
            drawn = [self.source.for_episode(s, 0) if self.per_episode else self.source.for_world(s)
                     for s in self.seeds]
            maps = [d.grid for d in drawn]
        elif len(maps) != num_worlds:
            raise MapError(f"maps: expected {num_worlds} maps, got {len(maps)}")
        else:
            drawn = [DrawnMap(m.name, m, 0, True) for m in maps]
        self.maps = list(maps)
        #: the identity of the map each world holds now (map_source; a hand-given map: its name)
        self.map_names = [d.identity for d in drawn]
        # The world is as large as the largest map it holds or can draw; cells beyond a smaller map are
        # obstacles, so the kernels need no map size of their own.
        heights = [m.obstacles.shape[0] for m in maps] + ([self.source.capacity[0]] if self.per_episode else [])
        widths = [m.obstacles.shape[1] for m in maps] + ([self.source.capacity[1]] if self.per_episode else [])
        self.height, self.width = max(heights), max(widths)
        self.map_shape = np.array([m.obstacles.shape for m in maps], dtype=np.int64).reshape(num_worlds, 2)
        self.map_stats = {"maps_drawn": 0, "goal_fields": 0}  # per-episode draws and goal fields they discarded
        self.num_agents, self.num_dynamic = wcfg.num_agents, wcfg.num_dynamic
        self.view_radius = ocfg.view_radius
        self.pad = max(ocfg.view_radius, wcfg.dynamic_view_radius, 1)
        self.history = len(ocfg.agent_trail)
        self._build_static()
        self._allocate()
        self.episode_index = np.zeros(num_worlds, dtype=np.int64)
        self._finished: list[EpisodeMetrics] = []
        self.timings = {"dynamic": 0.0, "move": 0.0, "guidance": 0.0, "observation": 0.0, "reset": 0.0}
        if self.per_episode:
            self.timings["map"] = 0.0  # drawing and installing per-episode maps, their landmarks
        self._started = False

    # ------------------------------------------------------------------ set-up
    def _build_static(self) -> None:
        B, H, W, P = self.num_worlds, self.height, self.width, self.pad
        self.static_pad = np.ones((B, H + 2 * P, W + 2 * P), dtype=np.uint8)
        self.cost = np.full((B, H, W), np.inf)
        self.cost_pad = np.full((B, H + 2 * P, W + 2 * P), np.inf)
        self.labels = np.full((B, H, W), -1, dtype=np.int64)
        for b, grid_map in enumerate(self.maps):
            self._write_map(b, grid_map)
        if self.per_episode:
            self._build_drawn_pools()
        else:
            self._build_goal_pools()

    def _write_map(self, b: int, grid_map: GridMap) -> None:
        """World b's static arrays for ``grid_map``, in its top-left corner; every other cell an obstacle."""
        obstacles = grid_map.obstacles
        h, w = obstacles.shape
        P = self.pad
        self.static_pad[b] = 1
        self.static_pad[b, P : P + h, P : P + w] = obstacles
        self.cost[b] = np.inf
        self.cost[b, :h, :w] = np.where(obstacles, np.inf, 1.0)
        self.cost_pad[b, P : P + self.height, P : P + self.width] = self.cost[b]
        self.labels[b] = -1
        self.labels[b, :h, :w] = components(obstacles, corner_cutting=self.config.world.corner_cutting)
        self.map_shape[b] = (h, w)

    def _pool_of(self, grid_map: GridMap, rng: Callable[[], np.random.Generator]) -> np.ndarray:
        """The dynamic obstacles' goal cells of a map (all its free cells, or ``dynamic_goal_pool`` of them
        drawn by ``rng()``), as flat cells of the world's grid."""
        limit = self.config.world.dynamic_goal_pool
        free = np.flatnonzero(~grid_map.obstacles.reshape(-1))
        if len(free) > limit:
            free = np.sort(rng().choice(free, size=limit, replace=False))
        rows, cols = np.divmod(free, grid_map.obstacles.shape[1])
        return rows * self.width + cols

    def _allocate_pools(self, pools: list[np.ndarray], size: int) -> None:
        size = max([size] + [len(p) for p in pools])
        self.pool_cells = np.zeros((len(pools), size), dtype=np.int64)
        self.pool_count = np.array([len(p) for p in pools], dtype=np.int64)
        for m, pool in enumerate(pools):
            self.pool_cells[m, : len(pool)] = pool
        # np.zeros maps pages lazily: only the fields of goals actually drawn take memory.
        self.goal_fields = np.zeros((len(pools), size, self.height * self.width), dtype=np.float32)
        self.field_ready = np.zeros((len(pools), size), dtype=np.bool_)
        self.landmark_ready = np.zeros(len(pools), dtype=np.bool_)

    def _build_goal_pools(self) -> None:
        """Dynamic obstacles' goal cells per distinct map, with their cost-to-go fields (computed lazily in the
        step kernel, then shared by every world and obstacle on that map)."""
        keys: dict[tuple, int] = {}
        self.map_of = np.zeros(self.num_worlds, dtype=np.int64)
        pools = []
        for b, grid_map in enumerate(self.maps):
            key = (grid_map.obstacles.shape, grid_map.obstacles.tobytes())
            if key not in keys:
                keys[key] = len(pools)
                pools.append(self._pool_of(grid_map, lambda b=b: goal_pool_rng(self.seeds[b])))
            self.map_of[b] = keys[key]
        self._allocate_pools(pools, 0)

    def _build_drawn_pools(self) -> None:
        """Maps drawn per episode: one slot per fixed map of the pool (shared by every world, its goal fields
        and landmarks kept), then, when the pool has families, one private slot per world, rewritten whenever
        the world draws a new map (its goal fields computed afresh)."""
        fixed = self.source.fixed_maps()
        self._slot_of = {d.identity: m for m, d in enumerate(fixed)}
        pools = [self._pool_of(d.grid, lambda d=d: drawn_map_pool_rng(d.identity)) for d in fixed]
        self._first_private = len(pools)
        if self.source.varies:
            pools += [np.zeros(0, dtype=np.int64)] * self.num_worlds
        cells = min(self.config.world.dynamic_goal_pool, self.height * self.width)
        self._allocate_pools(pools, cells if self.source.varies else 0)
        self.map_of = np.zeros(self.num_worlds, dtype=np.int64)
        for b, grid_map in enumerate(self.maps):
            self._assign_slot(b, self.map_names[b], grid_map)

    def _assign_slot(self, b: int, identity: str, grid_map: GridMap) -> None:
        if identity in self._slot_of:
            self.map_of[b] = self._slot_of[identity]
            return
        m = self._first_private + b
        self.map_of[b] = m
        pool = self._pool_of(grid_map, lambda: drawn_map_pool_rng(identity))
        self.pool_cells[m, : len(pool)] = pool
        self.pool_count[m] = len(pool)
        self.map_stats["goal_fields"] += int(self.field_ready[m].sum())
        self.field_ready[m] = False
        self.landmark_ready[m] = False

    def _draw_episode_map(self, b: int) -> None:
        """Per-episode maps: install the map of world b's next episode unless it holds it already."""
        identity = self.source.identity(self.seeds[b], int(self.episode_index[b]))
        if identity == self.map_names[b]:
            return
        drawn = self.source.for_episode(self.seeds[b], int(self.episode_index[b]))
        self.maps[b] = drawn.grid
        self.map_names[b] = drawn.identity
        self._write_map(b, drawn.grid)
        self.work_cost[b] = self.cost[b]
        self._assign_slot(b, drawn.identity, drawn.grid)
        self.map_stats["maps_drawn"] += 1

    def episode_map_name(self, metrics: EpisodeMetrics) -> str:
        """The identity of the map a finished episode was played on (map_source): a function of its world's
        seed and episode index, so it is named without keeping the map."""
        if self.per_episode:
            return self.source.identity(metrics.seed, metrics.episode)
        return self.map_names[metrics.world]

    #: ALT landmarks per distinct map, for the agents' reference A* (2-3x fewer expansions on maze-like maps).
    NUM_LANDMARKS = 8

    def _landmarks_of(self, b: int) -> np.ndarray:
        m = int(self.map_of[b])
        if self.landmarks is None:
            self.landmarks = np.full((len(self.pool_count), self.NUM_LANDMARKS, self.height * self.width), np.inf,
                                     dtype=np.float32)
        if not self.landmark_ready[m]:
            from .planners.astar import landmark_fields

            self.landmarks[m] = np.inf
            first = int(np.flatnonzero(np.isfinite(self.cost[b].reshape(-1)))[0])
            landmark_fields(self.cost[b], first, self.NUM_LANDMARKS, self.config.world.corner_cutting,
                            self.state.search, self.landmarks[m])
            self.landmark_ready[m] = True
        return self.landmarks[m]

    def _allocate(self) -> None:
        B, N, D, H, W, P = self.num_worlds, self.num_agents, self.num_dynamic, self.height, self.width, self.pad
        V = 2 * self.view_radius + 1
        wcfg, ocfg, gcfg, rcfg = self.config.world, self.config.observation, self.config.guidance, self.config.reward
        positions = lambda count: np.zeros((B, count, 2), dtype=np.int64)  # noqa: E731
        cells = H * W
        state = WorldState(
            cost=self.cost, cost_pad=self.cost_pad, static_pad=self.static_pad, labels=self.labels,
            map_of=self.map_of, pool_cells=self.pool_cells, pool_count=self.pool_count,
            goal_fields=self.goal_fields, field_ready=self.field_ready,
            occupancy=np.zeros((B, H + 2 * P, W + 2 * P), dtype=np.int32),
            claim=np.zeros((B, H + 2 * P, W + 2 * P), dtype=np.int32), stamp=np.zeros(1, dtype=np.int64),
            agent_pos=positions(N), agent_prev=positions(N), agent_target=positions(N), agent_goal=positions(N),
            agent_done=np.zeros((B, N), dtype=np.bool_), agent_visible=np.ones((B, N), dtype=np.bool_),
            agent_visible_prev=np.ones((B, N), dtype=np.bool_),
            dyn_pos=positions(D), dyn_prev=positions(D), dyn_next=positions(D), dyn_target=positions(D),
            dyn_goal=positions(D), dyn_cooperative=np.zeros((B, D), dtype=np.bool_),
            dyn_slot=np.zeros((B, D), dtype=np.int64), dyn_wait=np.zeros((B, D), dtype=np.int64),
            rng_state=np.zeros(B, dtype=np.uint64), dyn_rng=np.zeros((B, max(D, 1)), dtype=np.uint64),
            actions=np.zeros((B, N), dtype=np.int64), reward=np.zeros((B, N), dtype=np.float32),
            reached=np.zeros((B, N), dtype=np.bool_), acted=np.zeros((B, N), dtype=np.bool_),
            collision=np.zeros((B, N), dtype=np.int8), moved=np.zeros((B, N), dtype=np.bool_),
            episode_return=np.zeros((B, N), dtype=np.float64),
            episode_discounted_return=np.zeros((B, N), dtype=np.float64),
            collision_counts=np.zeros((B, N, 3), dtype=np.int64),
            reach_time=np.full((B, N), -1, dtype=np.int64), t=np.zeros(B, dtype=np.int64),
            hist_agent=np.full((B, self.history, N, 2), -1, dtype=np.int64),
            hist_dyn=np.zeros((B, self.history, D, 2), dtype=np.int64), hist_count=np.zeros(B, dtype=np.int64),
            path=np.zeros((B, N, cells, 2), dtype=np.int64), path_len=np.ones((B, N), dtype=np.int64),
            waypoint_index=np.ones((B, N), dtype=np.int64), waypoint=positions(N), work_cost=self.cost.copy(),
            replans=np.zeros(B, dtype=np.int64), goal_draws=np.zeros(B, dtype=np.int64),
            search=search_scratch(cells), path_buf=np.zeros((cells, 2), dtype=np.int64),
            order_buf=np.zeros(max(N, D, 1), dtype=np.int64),
            obj_buf=np.zeros((H + 2 * P, W + 2 * P), dtype=np.float32),
            traj_buf=np.zeros((H + 2 * P, W + 2 * P), dtype=np.float32),
            images=np.zeros((B * N, 3, V, V), dtype=np.float32), vectors=np.zeros((B * N, 3), dtype=np.float32))
        self.state = state
        for name in WorldState._fields:  # the same arrays, as attributes (read by tests, env and rollouts)
            setattr(self, name, getattr(state, name))
        patience = wcfg.dynamic_patience
        order = slice(None, None, -1) if ocfg.trail_order == "paper" else slice(None)
        self.rules = StepRules(
            pad=P, view_radius=self.view_radius, dynamic_view_radius=wcfg.dynamic_view_radius,
            corner_cutting=wcfg.corner_cutting,
            # Budget of one local repair: a few times the cells an obstacle sees.
            repair_expansions=4 * (2 * wcfg.dynamic_view_radius + 1) ** 2,
            # None (never give up a goal) reaches the kernel as the int64 maximum.
            patience=np.iinfo(np.int64).max if patience is None else int(patience),
            disappear=wcfg.done_agents == "disappear", guidance=gcfg.enabled,
            heuristic=HEURISTIC_OCTILE if wcfg.heuristic == "octile" else HEURISTIC_EUCLIDEAN,
            waypoint_interval=gcfg.waypoint_interval, waypoint_reach=float(gcfg.waypoint_reach),
            replan_interval=gcfg.replan_interval, carrot=gcfg.mode == "carrot",
            carrot_lookahead=gcfg.carrot_lookahead, trajectory=ocfg.trajectory,
            agent_trail=np.array(ocfg.agent_trail[order], dtype=np.float32),
            dynamic_trail=np.array(ocfg.dynamic_trail[order], dtype=np.float32),
            r_move=float(rcfg.move), r_wait=float(rcfg.wait),
            r_collision=np.array([rcfg.collision_static, rcfg.collision_agent, rcfg.collision_dynamic],
                                 dtype=np.float64),
            r_oscillation=float(rcfg.oscillation), oscillation_on_wait=rcfg.oscillation_on_wait,
            off_route_weight=float(rcfg.off_route_weight), r_goal=float(rcfg.goal), discount=self.discount)
        self.agent_start = positions(N)
        self.astar_len = np.ones((B, N), dtype=np.int64)
        self.done = np.zeros((B, N), dtype=np.bool_)
        self.episode_over = np.zeros(B, dtype=np.bool_)
        self.time_limit = np.ones(B, dtype=np.int64)
        self.landmarks: np.ndarray | None = None  # built on the first reset (needs the compiled kernels)
        self._phases = {name: _Phase(name, view, self.rules) for name, view in phase_states(state).items()}

    # ------------------------------------------------------------------ episodes
    @property
    def image_shape(self) -> tuple[int, int, int]:
        return self.config.observation.image_shape

    def reset(self, tasks: list[Task | None] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Start a new episode in every world; ``tasks[b]`` places world b by hand (None = sample)."""
        for b in range(self.num_worlds):
            self._reset_world(b, None if tasks is None else tasks[b])
        self.episode_over[:] = False
        self._started = True
        self._observe()
        return self.images, self.vectors

    def reset_world(self, b: int, task: Task | None = None) -> None:
        """Start a new episode in world ``b`` only (observations are rebuilt)."""
        self._reset_world(b, task)
        self.episode_over[b] = False
        self._observe()

    def _episode_rng(self, b: int) -> np.random.Generator:
        return episode_rng(self.seeds[b], int(self.episode_index[b]))

    def _reset_world(self, b: int, task: Task | None) -> None:
        if self.per_episode:
            map_time = time.perf_counter()
            self._draw_episode_map(b)
            self._landmarks_of(b)
            self.timings["map"] += time.perf_counter() - map_time
        start_time = time.perf_counter()
        wcfg = self.config.world
        rng = self._episode_rng(b)
        obstacles = self.maps[b].obstacles
        labels = self.labels[b, : obstacles.shape[0], : obstacles.shape[1]]
        if task is None:
            try:
                task = sample_task(obstacles, labels, self.num_agents, self.num_dynamic, wcfg.goal_range, rng)
            except MapError as error:
                raise MapError(f"map {self.map_names[b]!r}: {error}") from None
        else:
            if len(task.agent_starts) != self.num_agents or len(task.dynamic_starts) != self.num_dynamic:
                raise MapError(f"task: {len(task.agent_starts)} agents and {len(task.dynamic_starts)} dynamic "
                               f"obstacles, the world is configured for {self.num_agents} and {self.num_dynamic}")
            task.validate(obstacles, labels)
        N, D, P = self.num_agents, self.num_dynamic, self.pad
        self.rng_state[b] = np.uint64(rng.integers(0, 2**63))
        self.dyn_rng[b] = rng.integers(0, 2**63, size=self.dyn_rng.shape[1]).astype(np.uint64)
        self.agent_pos[b] = task.agent_starts
        self.agent_start[b] = task.agent_starts
        self.agent_goal[b] = task.agent_goals
        self.agent_done[b] = False
        self.agent_visible[b] = True
        self.dyn_pos[b] = task.dynamic_starts
        if task.dynamic_cooperative is not None:
            self.dyn_cooperative[b] = task.dynamic_cooperative
        else:
            num_blind = int(round(wcfg.non_cooperative_share * D))
            coop = np.ones(D, dtype=bool)
            coop[rng.permutation(D)[:num_blind]] = False
            self.dyn_cooperative[b] = coop
        # Obstacles draw their first goal in the first step (they start "arrived").
        self.dyn_goal[b] = task.dynamic_starts
        self.dyn_prev[b] = task.dynamic_starts
        self.dyn_slot[b] = 0
        self.dyn_wait[b] = 0
        self.occupancy[b] = 0
        self.occupancy[b, self.agent_pos[b, :, 0] + P, self.agent_pos[b, :, 1] + P] = np.arange(1, N + 1)
        if D:
            self.occupancy[b, self.dyn_pos[b, :, 0] + P, self.dyn_pos[b, :, 1] + P] = -np.arange(1, D + 1)
        self.hist_agent[b] = -1
        self.hist_dyn[b] = 0
        self.hist_count[b] = 0
        starts = np.ascontiguousarray(task.agent_starts, dtype=np.int64)
        goals = np.ascontiguousarray(task.agent_goals, dtype=np.int64)
        failed = self._phases["plan_reference_paths"](b, starts, goals, self._landmarks_of(b))
        if failed >= 0:
            (sr, sc), (gr, gc) = task.agent_starts[failed], task.agent_goals[failed]
            raise MapError(f"task: agent {failed} has no path from (row {sr}, col {sc}) to (row {gr}, col {gc})")
        self.astar_len[b] = np.maximum(self.path_len[b] - 1, 1)
        self.waypoint_index[b] = 1
        self.episode_return[b] = 0.0
        self.episode_discounted_return[b] = 0.0
        self.collision_counts[b] = 0
        self.reach_time[b] = -1
        self.replans[b] = 0
        self.goal_draws[b] = 0
        self.t[b] = 0
        if wcfg.time_limit is not None:
            self.time_limit[b] = wcfg.time_limit
        else:
            self.time_limit[b] = max(1, math.ceil(wcfg.time_limit_factor * int(self.astar_len[b].max())))
        self._update_guidance(b, b + 1)
        self.timings["reset"] += time.perf_counter() - start_time

    # ------------------------------------------------------------------ stepping
    def step(self, actions: np.ndarray) -> StepResult:
        """Advance every world by one step. ``actions``: ints 0..8, shape [B*N] or [B, N]."""
        if not self._started:
            raise RuntimeError("step() before reset(): call reset() first")
        acts = np.asarray(actions)
        if acts.size != self.num_worlds * self.num_agents:
            raise ValueError(f"actions: got {acts.size} values, expected {self.num_worlds * self.num_agents} "
                             f"({self.num_worlds} worlds x {self.num_agents} agents)")
        np.copyto(self.actions, acts.reshape(self.num_worlds, self.num_agents), casting="unsafe")
        if self.actions.min() < 0 or self.actions.max() > 8:
            raise ValueError(f"actions: values must lie in 0..8, got {self.actions.min()}..{self.actions.max()}")
        wcfg = self.config.world
        t0 = time.perf_counter()
        self._phases["dynamic_obstacles_propose"]()
        t1 = time.perf_counter()
        self._phases["move_and_score"]()  # also advances t
        needed = math.ceil(wcfg.done_fraction * self.num_agents - 1e-9)
        self.episode_over[:] = (self.agent_done.sum(axis=1) >= needed) | (self.t >= self.time_limit)
        np.logical_or(self.reached, self.episode_over[:, None] & self.acted, out=self.done)
        t2 = time.perf_counter()
        self.timings["dynamic"] += t1 - t0
        self.timings["move"] += t2 - t1
        ended = np.flatnonzero(self.episode_over)
        for b in ended:
            self._finished.append(self._metrics(int(b)))
            self.episode_index[b] += 1
            if self.auto_reset:
                self._reset_world(int(b), None)
        self._update_guidance(0, self.num_worlds)
        self._observe()
        return StepResult(self.reward.reshape(-1), self.reached.reshape(-1), self.done.reshape(-1),
                          self.acted.reshape(-1), self.collision.reshape(-1), self.moved.reshape(-1),
                          self.episode_over)

    def _update_guidance(self, lo: int, hi: int) -> None:
        t0 = time.perf_counter()
        self._phases["update_guidance"](lo, hi)
        self.timings["guidance"] += time.perf_counter() - t0

    def _observe(self) -> None:
        t0 = time.perf_counter()
        self._phases["build_observations"]()
        self.timings["observation"] += time.perf_counter() - t0

    def _metrics(self, b: int) -> EpisodeMetrics:
        steps = int(self.t[b])
        done = self.agent_done[b]
        arrival = np.where(done, self.reach_time[b], steps)
        counts = self.collision_counts[b]
        if done.any():
            extra = float(np.mean((self.reach_time[b][done] - self.astar_len[b][done]) / self.astar_len[b][done]))
        else:
            extra = float("nan")
        returns = self.episode_return[b].copy()
        return EpisodeMetrics(
            world=b, seed=self.seeds[b], episode=int(self.episode_index[b]), steps=steps,
            num_agents=self.num_agents, success_rate=float(done.mean()), all_success=bool(done.all()),
            collision_rate=float((counts.sum(axis=1) > 0).mean()), collisions_static=int(counts[:, 0].sum()),
            collisions_agent=int(counts[:, 1].sum()), collisions_dynamic=int(counts[:, 2].sum()),
            makespan=int(arrival.max()), sum_of_costs=int(arrival.sum()), extra_time_ratio=extra,
            mean_return=float(returns.mean()), returns=returns, reached=int(done.sum()),
            discounted_returns=self.episode_discounted_return[b].copy(),
            dynamic_replans=int(self.replans[b]), dynamic_goal_draws=int(self.goal_draws[b]),
            done=done.copy(), dynamic_stuck=int((self.dyn_wait[b] >= STUCK_STEPS).sum()))

    def pop_finished(self) -> list[EpisodeMetrics]:
        """Metrics of the episodes that ended since the last call."""
        finished, self._finished = self._finished, []
        return finished

    # ------------------------------------------------------------------ snapshots
    #: What an episode in progress is made of (module doc of ``state.py``): every array a step reads and the
    #: step before wrote. Left out: the maps and their caches (a function of the seeds and episode indices,
    #: rebuilt on restore) and scratch (rewritten before it is read).
    SNAPSHOT_FIELDS = tuple(name for name in WorldState._fields if name not in (
        "cost", "cost_pad", "static_pad", "labels", "map_of", "pool_cells", "pool_count", "goal_fields",
        "field_ready", "search", "path_buf", "order_buf", "obj_buf", "traj_buf", "work_cost", "path"))
    SNAPSHOT_ATTRIBUTES = ("agent_start", "astar_len", "done", "episode_over", "time_limit", "episode_index")
    SNAPSHOT_DEFAULTS = {"episode_discounted_return": 0.0}  # what a snapshot older than the field starts from

    def get_state(self) -> dict[str, object]:
        """The worlds as they stand, episodes in progress included: :meth:`set_state` on a world of the same
        configuration and seeds continues every episode exactly where this one is (a resumed run then plays
        the steps the uninterrupted run plays). Copies of the arrays; the reference paths only up to their
        longest length."""
        state: dict[str, object] = {name: getattr(self, name).copy()
                                    for name in self.SNAPSHOT_FIELDS + self.SNAPSHOT_ATTRIBUTES}
        longest = int(self.path_len.max())
        state["path"] = self.path[:, :, :longest].copy()
        state["started"] = bool(self._started)
        state["seeds"] = [int(seed) for seed in self.seeds]
        return state

    def set_state(self, state: dict[str, object]) -> None:
        """Continue from a :meth:`get_state` snapshot. Raises ValueError (the world unchanged) when it does not
        fit: other world seeds, another number of worlds, agents or obstacles, another map size or history
        length."""
        seeds = [int(seed) for seed in state.get("seeds", ())]
        if seeds != [int(seed) for seed in self.seeds]:
            raise ValueError(f"world state: the worlds of seeds {seeds}, expected {list(self.seeds)}")
        arrays = {}
        for name in self.SNAPSHOT_FIELDS + self.SNAPSHOT_ATTRIBUTES:
            target = getattr(self, name)
            if name not in state and name in self.SNAPSHOT_DEFAULTS:  # a snapshot older than the attribute
                arrays[name] = np.full(target.shape, self.SNAPSHOT_DEFAULTS[name], dtype=target.dtype)
                continue
            value = np.asarray(state.get(name) if name in state else None)
            if value.shape != target.shape:
                raise ValueError(f"world state: {name} has shape {value.shape}, expected {target.shape}")
            arrays[name] = value
        path = np.asarray(state.get("path"))
        if path.ndim != 4 or path.shape[:2] != self.path.shape[:2] or path.shape[2] > self.path.shape[2]:
            raise ValueError(f"world state: path has shape {path.shape}, expected {self.path.shape[:2]} x at most "
                             f"{self.path.shape[2]} cells x 2")
        # In place: the phases' state tuples hold these very arrays.
        for name, value in arrays.items():
            np.copyto(getattr(self, name), value, casting="unsafe")
        self.path[:, :, : path.shape[2]] = path
        if self.per_episode:  # the map of each world's episode in progress
            for b in range(self.num_worlds):
                self._draw_episode_map(b)
        self._warm_goal_fields()
        self._finished = []
        self._started = bool(state.get("started", True))

    def _warm_goal_fields(self) -> None:
        # The cost-to-go field of every goal an obstacle holds: the step reads it without asking (a goal is
        # drawn with its field computed), and a restored world has only the goals, not the cache.
        from .planners.astar import distance_field_into

        width = self.width
        for b in range(self.num_worlds):
            m = int(self.map_of[b])
            for k in range(self.num_dynamic):
                slot = int(self.dyn_slot[b, k])
                if not self.field_ready[m, slot]:
                    cell = int(self.pool_cells[m, slot])
                    distance_field_into(self.cost[b], cell // width, cell % width, self.config.world.corner_cutting,
                                        True, self.state.search, self.goal_fields[m, slot])
                    self.field_ready[m, slot] = True

    # ------------------------------------------------------------------ views
    def frame_state(self, b: int = 0):
        """A renderable snapshot of world ``b`` (see :mod:`mapper_pbt.world.render`)."""
        from .render import FrameState

        paths = [self.path[b, i, : self.path_len[b, i]].copy() for i in range(self.num_agents)]
        return FrameState(
            obstacles=self.maps[b].obstacles, agent_pos=self.agent_pos[b].copy(),
            agent_goal=self.agent_goal[b].copy(), agent_done=self.agent_done[b].copy(),
            dynamic_pos=self.dyn_pos[b].copy(), dynamic_cooperative=self.dyn_cooperative[b].copy(),
            paths=paths if self.config.guidance.enabled else None, waypoints=self.waypoint[b].copy(),
            step=int(self.t[b]), agent_visible=self.agent_visible[b].copy())

    def view(self, b: int) -> WorldView:
        """World ``b`` as a controller may read it: read-only views of its current arrays (valid until the next
        step or reset)."""
        P, (H, W) = self.pad, self.map_shape[b]
        cost, occupancy = self.cost[b], self.occupancy[b, P : P + H, P : P + W]
        if (H, W) != (self.height, self.width):  # a map smaller than the world: the map alone, contiguous
            cost, occupancy = np.ascontiguousarray(cost[:H, :W]), np.ascontiguousarray(occupancy)
        return WorldView(
            world_id=id(self), seed=int(self.seeds[b]), episode=int(self.episode_index[b]), step=int(self.t[b]),
            corner_cutting=self.config.world.corner_cutting, obstacles=_read_only(self.maps[b].obstacles),
            cost=_read_only(cost), occupancy=_read_only(occupancy),
            agent_pos=_read_only(self.agent_pos[b]), agent_goal=_read_only(self.agent_goal[b]),
            agent_done=_read_only(self.agent_done[b]))
