"""The planners against the pure-Python Dijkstra oracle, on seeded random maps and small hand-drawn ones."""

from __future__ import annotations

import math
import subprocess
import sys

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapper_pbt.world.maps import from_ascii
from mapper_pbt.world.planners import (
    DStarLite,
    astar_kernel,
    astar_path,
    components,
    distance_field,
    distance_field_kernel,
    reachable,
    to_cost_grid,
)
from mapper_pbt.world.planners.astar import (
    HEURISTIC_LANDMARKS,
    Blockers,
    astar_search,
    distance_field_into,
    search_scratch,
)
from mapper_pbt.world.planners.oracle import oracle_cost, oracle_costs

WEIGHTS = np.array([1.0, 2.0, 5.0, 500.0])


def random_grid(rng: np.random.Generator, weighted: bool, density: float | None = None) -> np.ndarray:
    """A bool obstacle grid, or (weighted) a cost grid with costs in {1, 2, 5, 500} and inf obstacles."""
    height, width = (int(v) for v in rng.integers(5, 26, size=2))
    density = float(rng.uniform(0.0, 0.4)) if density is None else density
    obstacles = rng.random((height, width)) < density
    if not weighted:
        return obstacles
    costs = rng.choice(WEIGHTS, size=(height, width))
    costs[obstacles] = np.inf
    return costs


def free_cells(grid: np.ndarray) -> np.ndarray:
    return np.argwhere(np.isfinite(to_cost_grid(grid)))


def path_cost(costs: np.ndarray, cells: np.ndarray, corner_cutting: bool) -> float:
    """Check that ``cells`` is a legal path and return the sum of its step costs."""
    total = 0.0
    for (r0, c0), (r1, c1) in zip(cells[:-1], cells[1:], strict=True):
        dr, dc = int(r1 - r0), int(c1 - c0)
        assert max(abs(dr), abs(dc)) == 1, f"({r0}, {c0}) -> ({r1}, {c1}) is not a king's move"
        assert np.isfinite(costs[r1, c1]), f"path enters the impassable cell ({r1}, {c1})"
        if dr and dc and not corner_cutting:
            assert np.isfinite(costs[r0 + dr, c0]) and np.isfinite(costs[r0, c0 + dc]), (
                f"({r0}, {c0}) -> ({r1}, {c1}) cuts a corner")
        total += (math.sqrt(2.0) if dr and dc else 1.0) * costs[r1, c1]
    return total


def assert_path(costs, cells, start, goal, corner_cutting, expected_cost) -> None:
    assert cells.dtype == np.int64 and cells.ndim == 2 and cells.shape[1] == 2
    assert tuple(cells[0]) == tuple(start) and tuple(cells[-1]) == tuple(goal)
    assert np.isfinite(costs[tuple(cells[0])])
    assert math.isclose(path_cost(costs, cells, corner_cutting), expected_cost, rel_tol=1e-9, abs_tol=1e-9)


# ---------------------------------------------------------------------------------------------------------
# A* and distance fields


@pytest.mark.parametrize("weighted", [False, True])
@pytest.mark.parametrize("corner_cutting", [False, True])
@pytest.mark.parametrize("heuristic", ["octile", "euclidean"])
def test_astar_matches_oracle_on_random_maps(weighted, corner_cutting, heuristic):
    rng = np.random.default_rng([7, weighted, corner_cutting, heuristic == "octile"])
    unreachable = 0
    for index in range(8):
        grid = random_grid(rng, weighted, density=0.6 if index == 0 else None)
        costs = to_cost_grid(grid)
        free = free_cells(grid)
        for goal in free[rng.choice(len(free), size=min(2, len(free)), replace=False)]:
            goal = tuple(int(v) for v in goal)
            truth = oracle_costs(grid, goal, corner_cutting)
            for start in free[rng.choice(len(free), size=min(5, len(free)), replace=False)]:
                start = tuple(int(v) for v in start)
                planned = astar_path(grid, start, goal, corner_cutting=corner_cutting, heuristic=heuristic)
                if start not in truth:
                    assert planned is None
                    unreachable += 1
                    continue
                assert planned is not None, f"A* found no path {start} -> {goal}; oracle {truth[start]}"
                assert math.isclose(planned.cost, truth[start], rel_tol=1e-9)
                assert_path(costs, planned.cells, start, goal, corner_cutting, planned.cost)
    assert unreachable > 0  # the seeds do exercise the unreachable case


@settings(max_examples=40, deadline=None, database=None)
@given(data=st.data(), height=st.integers(1, 8), width=st.integers(1, 8), corner_cutting=st.booleans())
def test_astar_matches_forward_oracle_property(data, height, width, corner_cutting):
    grid = np.array(data.draw(st.lists(st.booleans(), min_size=height * width, max_size=height * width)),
                    dtype=bool).reshape(height, width)
    free = np.argwhere(~grid)
    if len(free) == 0:
        return
    start = tuple(int(v) for v in free[data.draw(st.integers(0, len(free) - 1))])
    goal = tuple(int(v) for v in free[data.draw(st.integers(0, len(free) - 1))])
    truth = oracle_cost(grid, start, goal, corner_cutting)
    planned = astar_path(grid, start, goal, corner_cutting=corner_cutting)
    if math.isinf(truth):
        assert planned is None
    else:
        assert planned is not None and math.isclose(planned.cost, truth, rel_tol=1e-9)
        assert_path(to_cost_grid(grid), planned.cells, start, goal, corner_cutting, planned.cost)


@pytest.mark.parametrize("corner_cutting", [False, True])
def test_distance_field_equals_oracle_everywhere(corner_cutting):
    rng = np.random.default_rng(11 + corner_cutting)
    for index in range(10):
        grid = random_grid(rng, weighted=index % 2 == 1)
        free = free_cells(grid)
        goal = tuple(int(v) for v in free[rng.integers(len(free))])
        field = distance_field(grid, goal, corner_cutting)
        truth = oracle_costs(grid, goal, corner_cutting)
        expected = np.full(field.shape, np.inf)
        for cell, value in truth.items():
            expected[cell] = value
        assert field.dtype == np.float64
        np.testing.assert_array_equal(np.isinf(field), np.isinf(expected))
        np.testing.assert_allclose(field[np.isfinite(field)], expected[np.isfinite(expected)], rtol=1e-9)


@pytest.mark.parametrize("corner_cutting", [False, True])
def test_astar_with_distance_field_heuristic_stays_optimal_with_extra_obstacles(corner_cutting):
    rng = np.random.default_rng(23 + corner_cutting)
    for index in range(10):
        base = random_grid(rng, weighted=index % 2 == 1)
        base_costs = to_cost_grid(base)
        free = free_cells(base)
        goal = tuple(int(v) for v in free[rng.integers(len(free))])
        field = distance_field(base_costs, goal, corner_cutting)
        blocked = base_costs.copy()
        extra = rng.random(blocked.shape) < 0.15
        extra[goal] = False
        blocked[extra] = np.inf
        truth = oracle_costs(blocked, goal, corner_cutting)
        out = np.empty((blocked.size, 2), dtype=np.int64)
        candidates = free_cells(blocked)
        for start in candidates[rng.choice(len(candidates), size=min(12, len(candidates)), replace=False)]:
            start = tuple(int(v) for v in start)
            length, cost = astar_kernel(blocked, start[0], start[1], goal[0], goal[1], corner_cutting, 2,
                                        field, out)
            if start not in truth:
                assert (length, cost) == (0, math.inf)
                continue
            assert math.isclose(cost, truth[start], rel_tol=1e-9)
            assert_path(blocked, out[:length], start, goal, corner_cutting, cost)
            via_wrapper = astar_path(blocked, start, goal, corner_cutting=corner_cutting, heuristic=field)
            assert via_wrapper is not None and math.isclose(via_wrapper.cost, cost, rel_tol=1e-12)


def occupancy_around(rng, costs, start, pad):
    """A padded occupancy grid (the world's codes) with random agents and dynamic obstacles on free cells, the
    planner itself (obstacle 0, code -1) on ``start``."""
    height, width = costs.shape
    occupancy = np.zeros((height + 2 * pad, width + 2 * pad), dtype=np.int32)
    free = [tuple(int(v) for v in cell) for cell in np.argwhere(np.isfinite(costs)) if tuple(cell) != start]
    picks = rng.choice(len(free), size=min(len(free), int(rng.integers(1, 14))), replace=False)
    for n, index in enumerate(picks):
        r, c = free[index]
        occupancy[r + pad, c + pad] = n + 1 if rng.random() < 0.5 else -(n + 2)
    occupancy[start[0] + pad, start[1] + pad] = -1
    return occupancy


@pytest.mark.parametrize("tolerant", [True, False])
@pytest.mark.parametrize("corner_cutting", [False, True])
def test_the_repair_around_occupied_cells_is_optimal_against_the_oracle(corner_cutting, tolerant):
    """The dynamic obstacles' local repair: A* round the entities within its view, the goal's exact static
    field as landmark (ALT), with and without a budget. The oracle never enters exactly the cells the repair
    must respect (other obstacles always, agents when it respects them, only within the view; its own cell
    and everything beyond the view stay open)."""
    rng = np.random.default_rng([53, corner_cutting, tolerant])
    pad = 4
    checked = 0
    for index in range(40):
        costs = to_cost_grid(random_grid(rng, weighted=False, density=0.2))
        free = free_cells(costs)
        if len(free) < 3:
            continue
        start, goal = (tuple(int(v) for v in free[i]) for i in rng.choice(len(free), size=2, replace=False))
        occupancy = occupancy_around(rng, costs, start, pad)
        occupancy[goal[0] + pad, goal[1] + pad] = 0  # the world repairs only towards a free goal
        agents, radius = bool(index % 2), int(rng.integers(1, pad + 1))
        blocked = set()
        for r, c in np.argwhere(np.isfinite(costs)):
            code = occupancy[r + pad, c + pad]
            near = abs(r - start[0]) <= radius and abs(c - start[1]) <= radius
            if near and ((code < 0 and code != -1) or (code > 0 and agents)):
                blocked.add((int(r), int(c)))
        field = np.empty(costs.size, dtype=np.float32)
        distance_field_into(costs, goal[0], goal[1], corner_cutting, True, search_scratch(costs.size), field)
        truth = oracle_cost(costs, start, goal, corner_cutting, blocked=blocked)
        blockers = Blockers(occupancy, pad, -1, agents, radius)
        out = np.empty((costs.size, 2), dtype=np.int64)
        scratch = search_scratch(costs.size)
        for budget in (0, 4):
            length, cost = astar_search(costs, start[0], start[1], goal[0], goal[1], corner_cutting,
                                        HEURISTIC_LANDMARKS, costs, field.reshape(1, -1), budget, blockers,
                                        tolerant, scratch, out)
            if math.isinf(truth) or (budget and length == 0):
                assert (length, cost) == (0, math.inf)
                continue
            assert length > 0, f"no path from {start} to {goal}, the oracle's cost {truth}"
            assert math.isclose(cost, truth, rel_tol=1e-9)
            assert_path(costs, out[:length], start, goal, corner_cutting, truth)
            assert not blocked & {tuple(int(v) for v in cell) for cell in out[:length]}
            checked += 1
    assert checked >= 30  # most cases have a detour to check, not only a budget that ran out


CORNER_MAP = """
    A.@
    .@.
    ..B
"""


def test_corner_cutting_changes_the_answer_on_a_hand_drawn_map():
    grid_map = from_ascii(CORNER_MAP)
    (start,), (goal,) = grid_map.markers["A"], grid_map.markers["B"]
    # Cutting: A -> (0, 1) -> (1, 2) -> B slips between the two '@'. Without: around the bottom-left.
    cutting = astar_path(grid_map.obstacles, start, goal, corner_cutting=True)
    no_cutting = astar_path(grid_map.obstacles, start, goal, corner_cutting=False)
    assert cutting is not None and math.isclose(cutting.cost, 2.0 + math.sqrt(2.0))
    assert no_cutting is not None and no_cutting.cost == 4.0
    assert len(no_cutting) == 5
    for corner_cutting, expected in [(True, 2.0 + math.sqrt(2.0)), (False, 4.0)]:
        assert math.isclose(distance_field(grid_map.obstacles, goal, corner_cutting)[start], expected)
        assert math.isclose(DStarLite(grid_map.obstacles, start, goal, corner_cutting=corner_cutting)
                            .cost_to_goal(), expected)
        assert math.isclose(oracle_cost(grid_map.obstacles, start, goal, corner_cutting), expected)


def test_a_diagonal_gap_is_a_wall_without_corner_cutting():
    grid_map = from_ascii("""
        A@
        @B
    """)
    (start,), (goal,) = grid_map.markers["A"], grid_map.markers["B"]
    assert astar_path(grid_map.obstacles, start, goal, corner_cutting=False) is None
    assert math.isclose(astar_path(grid_map.obstacles, start, goal, corner_cutting=True).cost, math.sqrt(2.0))
    assert not reachable(components(grid_map.obstacles, corner_cutting=False), start, goal)
    assert reachable(components(grid_map.obstacles, corner_cutting=True), start, goal)


def test_weighted_cells_are_paid_on_entry_and_detoured_around():
    costs = np.ones((3, 3))
    costs[1, :2] = 500.0
    # Straight down the left column enters (1, 0) at 500; the detour via column 2 costs 1 + sqrt2 + sqrt2 + 1.
    planned = astar_path(costs, (0, 0), (2, 0))
    assert planned is not None and math.isclose(planned.cost, 2.0 + 2.0 * math.sqrt(2.0))
    assert astar_path(costs, (1, 0), (0, 0)).cost == 1.0  # leaving an expensive cell is free


@numba.njit
def _plan_inside_numba(cost, goal_r, goal_c, out_path):
    """What the world's step kernel does: both kernels called from compiled code."""
    field = np.empty(cost.shape)
    distance_field_kernel(cost, goal_r, goal_c, False, field)
    length, path_cost = astar_kernel(cost, 0, 0, goal_r, goal_c, False, 2, field, out_path)
    return length, path_cost, field[0, 0]


def test_kernels_are_callable_from_other_numba_kernels():
    costs = to_cost_grid(from_ascii(CORNER_MAP).obstacles)
    out = np.empty((9, 2), dtype=np.int64)
    length, cost, field_cost = _plan_inside_numba(costs, 2, 2, out)
    assert (length, cost, field_cost) == (5, 4.0, 4.0)
    assert out[:length].tolist() == [[0, 0], [1, 0], [2, 0], [2, 1], [2, 2]]
    # Outside the grid is answered, not read out of bounds.
    assert astar_kernel(costs, 0, 0, 3, 0, False, 0, np.zeros((1, 1)), out) == (0, math.inf)


def test_start_equal_goal_and_short_buffer():
    grid = np.zeros((4, 6), dtype=bool)
    planned = astar_path(grid, (2, 3), (2, 3))
    assert planned is not None and planned.cost == 0.0 and planned.cells.tolist() == [[2, 3]]
    costs = to_cost_grid(grid)
    short = np.empty((3, 2), dtype=np.int64)
    length, cost = astar_kernel(costs, 0, 0, 0, 5, False, 0, np.zeros((1, 1)), short)
    assert length == -1 and cost == 5.0  # 6 cells do not fit in 3 rows, but the cost is still reported


def test_same_call_twice_gives_identical_paths():
    rng = np.random.default_rng(5)
    grid = rng.random((25, 25)) < 0.2
    grid[0, 0] = grid[24, 24] = False
    for corner_cutting in (False, True):
        first = astar_path(grid, (0, 0), (24, 24), corner_cutting=corner_cutting)
        second = astar_path(grid.copy(), (0, 0), (24, 24), corner_cutting=corner_cutting)
        assert first is not None and second is not None
        np.testing.assert_array_equal(first.cells, second.cells)
        assert first.cost == second.cost
        np.testing.assert_array_equal(DStarLite(grid, (0, 0), (24, 24)).path(), DStarLite(grid, (0, 0),
                                      (24, 24)).path())
    # On an open grid many paths tie; the (f, h, g, cell) keys still pick one and always the same one.
    open_paths = {astar_path(np.zeros((9, 9), dtype=bool), (0, 0), (8, 4)).cells.tobytes() for _ in range(3)}
    assert len(open_paths) == 1


def test_errors_name_the_argument_the_value_and_the_expectation():
    grid = np.zeros((4, 5), dtype=bool)
    grid[1, 1] = True
    with pytest.raises(ValueError, match=r"start = \(4, 0\) is outside the 4x5 grid"):
        astar_path(grid, (4, 0), (0, 0))
    with pytest.raises(ValueError, match=r"goal = \(1, 1\) is on an impassable cell"):
        astar_path(grid, (0, 0), (1, 1))
    with pytest.raises(ValueError, match=r"heuristic = 'manhattan'"):
        astar_path(grid, (0, 0), (3, 4), heuristic="manhattan")
    with pytest.raises(ValueError, match=r"cost\[0, 2\] = 0.5; expected every cost >= 1.0 or inf"):
        to_cost_grid(np.array([[1.0, 1.0, 0.5]]))
    with pytest.raises(ValueError, match=r"cost\[0, 0\] = nan"):
        to_cost_grid(np.array([[np.nan]]))
    with pytest.raises(ValueError, match=r"start = \(1, 1\) is on an impassable cell"):
        DStarLite(grid, (1, 1), (0, 0))
    planner = DStarLite(grid, (0, 0), (3, 4))
    with pytest.raises(ValueError, match=r"new_costs\[0\] = 0.0; expected >= 1.0 or inf"):
        planner.update_costs(np.array([[2, 2]]), np.array([0.0]))
    with pytest.raises(ValueError, match=r"cell \(9, 2\) is outside the 4x5 grid"):
        planner.update_costs(np.array([[9, 2]]), np.array([1.0]))


def test_to_cost_grid_converts_bools_and_passes_costs_through():
    np.testing.assert_array_equal(to_cost_grid(np.array([[True, False]])), [[np.inf, 1.0]])
    costs = np.array([[1.0, 2.5, np.inf]])
    assert to_cost_grid(costs) is costs


# ---------------------------------------------------------------------------------------------------------
# D* Lite


@pytest.mark.parametrize("corner_cutting", [False, True])
@pytest.mark.parametrize("seed", range(12))
def test_dstar_lite_replans_like_a_fresh_oracle(corner_cutting, seed):
    rng = np.random.default_rng([31, seed, corner_cutting])
    height, width = (int(v) for v in rng.integers(8, 21, size=2))
    costs = np.where(rng.random((height, width)) < 0.2, np.inf, rng.choice(WEIGHTS[:3], size=(height, width)))
    free = np.argwhere(np.isfinite(costs))
    start, goal = (tuple(int(v) for v in free[i]) for i in rng.choice(len(free), size=2, replace=False))
    planner = DStarLite(costs, start, goal, corner_cutting=corner_cutting)
    blocked: list[tuple[int, int]] = []
    checks = 0
    for _ in range(25):
        planner.compute()
        truth = oracle_cost(costs, start, goal, corner_cutting)
        found = planner.cost_to_goal()
        checks += 1
        assert (math.isinf(found) and math.isinf(truth)) or math.isclose(found, truth, rel_tol=1e-9), (
            f"D* Lite {found} vs oracle {truth} from {start}")
        np.testing.assert_array_equal(planner.costs, costs)
        path = planner.path()
        if math.isinf(truth):
            assert path.shape == (0, 2) and planner.next_cell() is None
        else:
            assert_path(costs, path, start, goal, corner_cutting, found)
        # The agent advances up to 2 steps along its plan, then the world changes around it.
        for _ in range(int(rng.integers(0, 3))):
            step = planner.next_cell()
            if step is None:
                break
            planner.move_start(step)
            start = step
        changed_cells, changed_costs = [], []
        ahead = planner.path(max_len=6)[1:]
        if len(ahead) and rng.random() < 0.7:  # block a cell on the current plan
            cell = tuple(int(v) for v in ahead[rng.integers(len(ahead))])
            changed_cells.append(cell)
            changed_costs.append(np.inf)
            blocked.append(cell)
        if blocked and rng.random() < 0.4:  # and reopen an earlier one
            cell = blocked.pop(int(rng.integers(len(blocked))))
            changed_cells.append(cell)
            changed_costs.append(float(rng.choice(WEIGHTS[:3])))
        for _ in range(int(rng.integers(0, 3))):  # random re-weighting anywhere
            cell = (int(rng.integers(height)), int(rng.integers(width)))
            changed_cells.append(cell)
            changed_costs.append(float(rng.choice([1.0, 2.0, 5.0, 500.0, np.inf])))
        keep = [i for i, cell in enumerate(changed_cells) if cell != start]  # the agent's own cell stays free
        changed_cells = [changed_cells[i] for i in keep]
        changed_costs = [changed_costs[i] for i in keep]
        for cell, value in zip(changed_cells, changed_costs, strict=True):
            costs[cell] = value
        if changed_cells:
            planner.update_costs(np.array(changed_cells, dtype=np.int64), np.array(changed_costs))
    assert checks == 25


def test_dstar_lite_reaches_the_goal_by_next_cell():
    grid_map = from_ascii("""
        A...@.....
        .@@.@.@@@.
        .@..@...@.
        .@.@@@@.@.
        .@......@B
    """)
    (start,), (goal,) = grid_map.markers["A"], grid_map.markers["B"]
    planner = DStarLite(grid_map.obstacles, start, goal)
    expected = oracle_cost(grid_map.obstacles, start, goal)
    assert math.isfinite(expected)  # the maze winds, but it has a way through
    travelled = 0.0
    position = start
    while (step := planner.next_cell()) is not None:
        travelled += math.hypot(step[0] - position[0], step[1] - position[1])
        planner.move_start(step)
        position = step
    assert position == goal and planner.cost_to_goal() == 0.0
    assert math.isclose(travelled, expected)


def test_dstar_lite_repairs_incrementally():
    grid = np.zeros((40, 40), dtype=bool)
    grid[5:35, 20] = True
    planner = DStarLite(grid, (20, 2), (20, 37))
    planner.compute()
    full = planner.last_expanded
    # A far cell, off the plan, changes: the repair touches a handful of vertices, not the whole search.
    planner.move_start(planner.next_cell())
    planner.update_costs(np.array([[39, 0]]), np.array([np.inf]))
    planner.compute()
    assert planner.last_expanded < full // 10
    assert math.isclose(planner.cost_to_goal(), oracle_cost(planner.costs, planner.start, (20, 37)))


def test_dstar_lite_goal_cut_off_then_reopened():
    grid = np.zeros((5, 5), dtype=bool)
    ring = [(1, 1), (1, 2), (1, 3), (2, 1), (2, 3), (3, 1), (3, 2), (3, 3)]
    planner = DStarLite(grid, (0, 0), (2, 2))
    assert math.isclose(planner.cost_to_goal(), 2.0 * math.sqrt(2.0))
    planner.update_costs(np.array(ring), np.full(len(ring), np.inf))
    assert math.isinf(planner.cost_to_goal()) and planner.next_cell() is None
    planner.update_costs(np.array([[2, 3]]), np.array([5.0]))
    expected = oracle_cost(planner.costs, (0, 0), (2, 2))
    assert math.isfinite(expected) and math.isclose(planner.cost_to_goal(), expected)


# ---------------------------------------------------------------------------------------------------------
# Connectivity and the import contract


@pytest.mark.parametrize("corner_cutting", [False, True])
def test_components_agree_with_oracle_reachability(corner_cutting):
    rng = np.random.default_rng(41 + corner_cutting)
    for _ in range(6):
        grid = rng.random(tuple(int(v) for v in rng.integers(5, 16, size=2))) < 0.35
        labels = components(grid, corner_cutting)
        assert labels.dtype == np.int32
        np.testing.assert_array_equal(labels < 0, grid)
        free = [tuple(int(v) for v in cell) for cell in np.argwhere(~grid)]
        goal = free[int(rng.integers(len(free)))]
        truth = oracle_costs(grid, goal, corner_cutting)
        for cell in free:
            assert reachable(labels, cell, goal) == (cell in truth)
        assert grid.any(), "the case needs an obstacle"
        assert not reachable(labels, goal, tuple(np.argwhere(grid)[0]))


@pytest.mark.subprocess
def test_importing_the_planners_compiles_nothing_and_pulls_neither_torch_nor_ray():
    code = ("import sys, mapper_pbt.world.planners as p; "
            "assert not p.astar_kernel.signatures and not p.distance_field_kernel.signatures; "
            "assert 'torch' not in sys.modules and 'ray' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)
