"""The LRA* baseline on hand-drawn maps: shortest paths alone, a coordinator that never lets agents meet,
replanning around what it sees, and every goal reached on an easy setting."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapper_pbt.config import env_config_from_kwargs
from mapper_pbt.evaluation.lra_star import LRAStarController, LRAStarOptions, coordinate_moves
from mapper_pbt.world.actions import ACTION_DELTAS, E
from mapper_pbt.world.batched import BatchedWorld
from mapper_pbt.world.maps import from_ascii
from mapper_pbt.world.planners import astar_path
from mapper_pbt.world.tasks import Task


def make(ascii_map: str, *, seed: int = 0, **world) -> tuple[BatchedWorld, dict]:
    """A one-world BatchedWorld on a hand-drawn map: 'A'..'H' agent starts, 'a'..'h' their goals (a capital
    alone means the agent starts on its goal), 'D' dynamic obstacles."""
    grid = from_ascii(ascii_map)
    letters = sorted(ch for ch in grid.markers if ch.isupper() and ch != "D")
    starts = [grid.markers[ch][0] for ch in letters]
    goals = [grid.markers.get(ch.lower(), grid.markers[ch])[0] for ch in letters]
    dynamic = grid.markers.get("D", [])
    config = env_config_from_kwargs(num_agents=len(starts), num_dynamic=len(dynamic), **world)
    w = BatchedWorld(config, num_worlds=1, seed=seed, auto_reset=False, maps=[grid])
    w.reset(tasks=[Task(np.array(starts), np.array(goals), np.array(dynamic).reshape(-1, 2))])
    return w, grid.markers


def play(w: BatchedWorld, controller, max_steps: int = 500):
    """Step until the episode ends; returns (metrics, positions [T + 1, N, 2], actions [T, N])."""
    positions, actions = [w.agent_pos[0].copy()], []
    for _ in range(max_steps):
        a = controller(w)
        actions.append(a.copy())
        r = w.step(a)
        positions.append(w.agent_pos[0].copy())
        assert not np.any(r.collision == 2), "the coordinator let an agent run into another agent"
        if r.episode_over[0]:
            (metrics,) = w.pop_finished()
            return metrics, np.array(positions), np.array(actions)
    raise AssertionError(f"episode did not end in {max_steps} steps")


def travelled_cost(positions: np.ndarray, agent: int) -> float:
    steps = np.abs(np.diff(positions[:, agent], axis=0)).sum(axis=1)
    return float(np.sum(np.where(steps == 2, math.sqrt(2.0), steps)))


@pytest.mark.parametrize("corner_cutting", [False, True])
def test_a_lone_agent_follows_a_shortest_path(corner_cutting):
    ascii_map = """
        A.......@.......
        .@@@@@..@..@@@..
        .....@..@..@....
        ..@..@.....@..@.
        ..@..@@@@@@@..@.
        ..@...........@a
    """
    w, markers = make(ascii_map, corner_cutting=corner_cutting, time_limit=200)
    metrics, positions, _ = play(w, LRAStarController(w.config))
    assert metrics.all_success
    grid = from_ascii(ascii_map).obstacles
    best = astar_path(grid, markers["A"][0], markers["a"][0], corner_cutting=corner_cutting)
    assert travelled_cost(positions, 0) == pytest.approx(best.cost)
    assert metrics.steps == len(best) - 1  # never waited


def test_it_replans_around_an_agent_that_blocks_the_gap_it_meant_to_use():
    # B sits on its goal in the only gap of the wall, 10 cells from A: out of A's 7-cell view at the start,
    # so A's first plan runs through the gap; once A sees B it repairs its plan and goes round the wall.
    ascii_map = """
        .....................
        .....................
        ..........@..........
        ..........@..........
        ..........@..........
        A.........B.........a
        ..........@..........
        ..........@..........
        ..........@..........
        ..........@..........
        ..........@..........
        ..........@..........
        ..........@..........
    """
    w, markers = make(ascii_map, time_limit=100)
    metrics, positions, actions = play(w, LRAStarController(w.config))
    assert metrics.success_rate == 1.0
    assert actions[0, 0] == E  # the static shortest path: straight through the gap
    gap = markers["B"][0]
    assert not any(tuple(p) == gap for p in positions[:, 0])
    assert positions[:, 0, 0].min() <= 1  # it went over the top of the wall
    closed = from_ascii(ascii_map).obstacles.copy()
    closed[gap] = True
    detour = astar_path(closed, markers["A"][0], markers["a"][0]).cost
    assert detour > 20.0  # the gap was the shortcut
    assert travelled_cost(positions, 0) == pytest.approx(detour, abs=2.0)  # a few cells spent before it saw B


def test_agents_in_a_crowd_never_meet_and_all_arrive():
    # Eight agents cross one another through a 3-wide passage: contests, would-be swaps and crossings.
    w, _ = make("""
        A.B.C.D.@@@.h.g.f.e
        ...................
        ...................
        ...................
        E.F.G.H.@@@.d.c.b.a
    """, time_limit=200)
    metrics, positions, _ = play(w, LRAStarController(w.config))
    assert metrics.all_success
    assert metrics.collisions_agent == 0
    for t in range(1, len(positions)):
        before, after = positions[t - 1], positions[t]
        assert len({tuple(p) for p in after}) == len(after)
        for i in range(len(after)):  # nobody entered a cell another agent held the step before
            if tuple(after[i]) != tuple(before[i]):
                assert tuple(after[i]) not in {tuple(p) for j, p in enumerate(before) if j != i}


def test_easy_20x20_every_goal_is_reached():
    config = env_config_from_kwargs(map="20_20", num_agents=8, num_dynamic=4, goal_range=7)
    for seed in range(3):
        w = BatchedWorld(config, num_worlds=1, seed=seed, auto_reset=False)
        w.reset()
        metrics, _, _ = play(w, LRAStarController(config), max_steps=1000)
        assert metrics.all_success, seed
        assert metrics.collisions_agent == 0


def test_new_episodes_get_new_planners_with_auto_reset():
    config = env_config_from_kwargs(map="20_20", num_agents=4, num_dynamic=2, goal_range=4)
    w = BatchedWorld(config, num_worlds=2, seed=5, auto_reset=True)
    w.reset()
    controller = LRAStarController(config)
    finished = []
    for _ in range(400):
        w.step(controller(w))
        finished += w.pop_finished()
        if len(finished) >= 6:
            break
    assert len(finished) >= 6
    assert all(m.all_success for m in finished)


# ---------------------------------------------------------------------- the coordinator alone
@st.composite
def proposals(draw):
    height, width = draw(st.integers(2, 7)), draw(st.integers(2, 7))
    cells = [(r, c) for r in range(height) for c in range(width)]
    n = draw(st.integers(1, min(12, len(cells))))
    chosen = draw(st.permutations(cells))
    positions = np.array(chosen[:n])
    others = [cell for cell in chosen[n:] if draw(st.booleans())][:5]  # dynamic obstacles, say
    targets = positions.copy()
    for i in range(n):
        dr, dc = ACTION_DELTAS[draw(st.integers(0, 8))]
        targets[i] = (min(max(positions[i, 0] + dr, 0), height - 1),
                      min(max(positions[i, 1] + dc, 0), width - 1))
    occupied = np.zeros((height, width), dtype=bool)
    occupied[positions[:, 0], positions[:, 1]] = True
    for cell in others:
        occupied[cell] = True
    order = np.array(draw(st.permutations(list(range(n)))))
    return positions, targets, occupied, order


@settings(max_examples=300, deadline=None)
@given(proposals())
def test_the_coordinator_never_lets_two_agents_into_one_cell_swap_or_cross(case):
    positions, targets, occupied, order = case
    final = coordinate_moves(positions, targets, occupied, order)
    n = len(positions)
    assert len({tuple(p) for p in final}) == n  # one agent per cell
    movers = [i for i in range(n) if tuple(final[i]) != tuple(positions[i])]
    for i in movers:
        assert tuple(final[i]) == tuple(targets[i])  # a mover goes where it asked, or waits
        assert not occupied[tuple(final[i])]  # never into a cell held now (so never a swap)
    for i in movers:
        for j in movers:
            if i < j:  # no diagonal crossing: two moves sharing a midpoint
                mid_i = positions[i] + final[i]
                mid_j = positions[j] + final[j]
                assert not np.array_equal(mid_i, mid_j)
    # The first agent in the order that asks for a free, unclaimed cell always gets it.
    for i in order:
        if tuple(targets[i]) != tuple(positions[i]):
            if not occupied[tuple(targets[i])]:
                assert tuple(final[i]) == tuple(targets[i])
            break


def test_the_coordinator_gives_a_contested_cell_to_the_first_in_line():
    positions = np.array([[0, 0], [0, 2]])
    targets = np.array([[0, 1], [0, 1]])
    occupied = np.zeros((1, 3), dtype=bool)
    occupied[0, [0, 2]] = True
    assert coordinate_moves(positions, targets, occupied, np.array([1, 0])).tolist() == [[0, 0], [0, 1]]
    assert coordinate_moves(positions, targets, occupied, np.array([0, 1])).tolist() == [[0, 1], [0, 2]]


def test_options_are_checked():
    with pytest.raises(ValueError, match="dynamic_cost"):
        LRAStarOptions(dynamic_cost=float("inf"))
    with pytest.raises(ValueError, match="patience"):
        LRAStarOptions(patience=-1)
