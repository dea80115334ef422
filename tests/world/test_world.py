"""Rules of the world on small hand-drawn maps, invariants on random ones, and reproducibility."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mapper_pbt.config import env_config_from_kwargs
from mapper_pbt.errors import MapError
from mapper_pbt.world.actions import NE, NW, SE, SW, WAIT, E, N, S, W
from mapper_pbt.world.batched import BatchedWorld
from mapper_pbt.world.maps import from_ascii
from mapper_pbt.world.tasks import Task

QUIET = dict(oscillation=0.0, off_route_weight=0.0)  # isolate the term under test


def make(ascii_map: str, *, seed: int = 0, reward: dict | None = None, **world) -> BatchedWorld:
    """A one-world BatchedWorld on a hand-drawn map: 'A'..'H' agent starts, 'a'..'h' their goals,
    'D' dynamic obstacles (cooperative), 'X' non-cooperative dynamic obstacles."""
    grid = from_ascii(ascii_map)
    letters = sorted(ch for ch in grid.markers if ch.isupper() and ch not in "DX")
    starts = [grid.markers[ch][0] for ch in letters]
    goals = [grid.markers[ch.lower()][0] for ch in letters]
    coop_cells = grid.markers.get("D", [])
    blind_cells = grid.markers.get("X", [])
    config = env_config_from_kwargs(num_agents=len(starts), num_dynamic=len(coop_cells) + len(blind_cells),
                                    reward={**QUIET, **(reward or {})}, **world)
    w = BatchedWorld(config, num_worlds=1, seed=seed, auto_reset=False, maps=[grid])
    task = Task(np.array(starts), np.array(goals), np.array(coop_cells + blind_cells).reshape(-1, 2),
                dynamic_cooperative=np.array([True] * len(coop_cells) + [False] * len(blind_cells)))
    w.reset(tasks=[task])
    return w


def pos(w: BatchedWorld, i: int) -> tuple[int, int]:
    return tuple(int(v) for v in w.agent_pos[0, i])


def test_moves_follow_the_action_table_clockwise_from_north():
    w = make("""
        .....
        .....
        ..A..
        .....
        ....a
    """)
    expected = {N: (1, 2), NE: (1, 3), E: (2, 3), SE: (3, 3), S: (3, 2), SW: (3, 1), W: (2, 1), NW: (1, 1),
                WAIT: (2, 2)}
    for action, cell in expected.items():
        w = make("""
            .....
            .....
            ..A..
            .....
            ....a
        """)
        w.step(np.array([action]))
        assert pos(w, 0) == cell, action


def test_static_obstacle_and_map_edge_block_with_the_collision_penalty():
    w = make("""
        A@.
        ...
        ..a
    """)
    r = w.step(np.array([E]))  # into the obstacle
    assert pos(w, 0) == (0, 0) and r.collision[0] == 1
    assert r.reward[0] == pytest.approx(-0.1 - 5.0)
    r = w.step(np.array([N]))  # off the map
    assert pos(w, 0) == (0, 0) and r.collision[0] == 1


def test_wait_costs_more_than_a_move_and_goal_pays_once():
    w = make("""
        A.a
    """)
    assert w.step(np.array([WAIT])).reward[0] == pytest.approx(-0.5)
    assert w.step(np.array([E])).reward[0] == pytest.approx(-0.1)
    r = w.step(np.array([E]))
    assert r.reached[0] and r.done[0] and r.reward[0] == pytest.approx(-0.1 + 30.0)
    assert r.episode_over[0]


def test_swap_is_blocked_for_both_agents():
    w = make("""
        .AB.
        b..a
    """)
    r = w.step(np.array([E, W]))
    assert pos(w, 0) == (0, 1) and pos(w, 1) == (0, 2)
    assert list(r.collision) == [2, 2]


def test_following_into_a_cell_vacated_in_the_same_step_is_blocked():
    # The authors' rule: a target occupied at the previous step blocks the mover.
    w = make("""
        AB..
        ..ba
    """)
    r = w.step(np.array([E, E]))
    assert pos(w, 1) == (0, 2) and pos(w, 0) == (0, 0) and r.collision[0] == 2


def test_contested_cell_goes_to_a_random_agent_not_the_lowest_index():
    winners = set()
    for seed in range(30):
        w = make("""
            A.B
            a.b
        """, seed=seed)
        r = w.step(np.array([E, W]))
        moved = [i for i in range(2) if r.moved[i]]
        assert len(moved) == 1 and pos(w, moved[0]) == (0, 1)
        assert r.collision[1 - moved[0]] == 2
        winners.add(moved[0])
    assert winners == {0, 1}


def test_diagonal_crossing_is_a_conflict():
    for seed in range(10):
        w = make("""
            AB.
            ...
            ab.
        """, seed=seed)
        r = w.step(np.array([SE, SW]))
        assert int(r.moved.sum()) == 1
        assert int((r.collision == 2).sum()) == 1


@pytest.mark.parametrize("corner_cutting", [False, True])
def test_corner_cutting_is_an_option(corner_cutting):
    w = make("""
        A@.
        ..a
    """, corner_cutting=corner_cutting)
    r = w.step(np.array([SE]))
    if corner_cutting:
        assert pos(w, 0) == (1, 1) and r.collision[0] == 0
    else:
        assert pos(w, 0) == (0, 0) and r.collision[0] == 1


def test_done_agents_stay_on_goal_block_others_and_stop_paying():
    w = make("""
        Aa.B
        ..b.
    """)
    w.step(np.array([E, WAIT]))
    assert w.agent_done[0, 0]
    r = w.step(np.array([E, W]))  # agent 0 is done: its action is ignored
    assert pos(w, 0) == (0, 1) and r.reward[0] == 0.0 and not r.acted[0]
    assert pos(w, 1) == (0, 2)
    r = w.step(np.array([WAIT, W]))  # agent 1 walks into the done agent
    assert r.collision[1] == 2 and pos(w, 1) == (0, 2)


def test_done_agents_can_disappear():
    w = make("""
        Aa.B
        ..b.
    """, done_agents="disappear")
    w.step(np.array([E, W]))
    assert w.agent_done[0, 0] and not w.agent_visible[0, 0]
    w.step(np.array([WAIT, W]))
    assert pos(w, 1) == (0, 1)  # walked through the cell agent 0 left


def test_oscillation_penalty_on_returning_to_the_cell_of_two_steps_ago():
    w = make("""
        A...
        ...a
    """, reward={"oscillation": -0.3})
    assert w.step(np.array([E])).reward[0] == pytest.approx(-0.1)
    assert w.step(np.array([W])).reward[0] == pytest.approx(-0.1 - 0.3)
    assert w.step(np.array([E])).reward[0] == pytest.approx(-0.1 - 0.3)
    assert w.step(np.array([E])).reward[0] == pytest.approx(-0.1)


def test_off_route_penalty_is_lambda_times_euclidean_distance_to_the_reference_path():
    w = make("""
        ......
        A....a
        ......
        ......
    """, reward={"off_route_weight": 0.3})
    assert w.step(np.array([S])).reward[0] == pytest.approx(-0.1 - 0.3 * 1.0)
    assert w.step(np.array([S])).reward[0] == pytest.approx(-0.1 - 0.3 * 2.0)
    w2 = make("""
        ......
        A....a
        ......
        ......
    """, reward={"off_route_weight": 0.3}, guidance={"enabled": False})
    assert w2.step(np.array([S])).reward[0] == pytest.approx(-0.1)


def test_time_limit_defaults_to_four_times_the_longest_initial_astar_path():
    w = make("""
        A....a
        B.b...
    """)
    assert w.time_limit[0] == 4 * 5
    for _ in range(19):
        assert not w.step(np.array([WAIT, WAIT])).episode_over[0]
    r = w.step(np.array([WAIT, WAIT]))
    assert r.episode_over[0] and r.done.all()
    (m,) = w.pop_finished()
    assert m.steps == 20 and m.success_rate == 0.0 and m.makespan == 20 and m.sum_of_costs == 40


def test_episode_metrics_of_a_scripted_episode():
    w = make("""
        A.a@
        B@.b
        ....
    """)
    w.step(np.array([E, E]))  # agent 1 hits the obstacle
    w.step(np.array([E, S]))  # agent 0 arrives at step 2
    w.step(np.array([WAIT, E]))
    w.step(np.array([WAIT, E]))
    w.step(np.array([WAIT, NE]))  # agent 1 arrives at step 5 (A* length 4: no corner cutting past '@')
    assert w.astar_len[0].tolist() == [2, 4]
    (m,) = w.pop_finished()
    assert m.success_rate == 1.0 and m.all_success and m.makespan == 5 and m.sum_of_costs == 7
    assert m.collisions_static == 1 and m.collision_rate == 0.5
    assert m.extra_time_ratio == pytest.approx(np.mean([(2 - 2) / 2, (5 - 4) / 4]))


def test_observation_channels_on_a_hand_drawn_map():
    w = make("""
        .@....
        .A..D.
        ......
        .....a
    """, view_radius=2)
    image, vector = w.images[0], w.vectors[0]
    c = 2  # the ego agent sits in the centre of the 5x5 window
    ch0 = image[0]
    assert ch0[c, c] == 0.5  # ego agent
    assert ch0[c - 1, c] == -1.0  # the obstacle north of it
    assert ch0[c - 2, c] == -1.0 and ch0[c, c - 2] == -1.0  # outside the map reads as obstacle
    assert ch0[c + 1, c + 1] == 1.0
    assert image[1][c, c] == 1.0  # the ego is not one of the "other agents"
    # Channel 2: the reference path and the current waypoint.
    path = {tuple(p) for p in w.path[0, 0, : w.path_len[0, 0]]}
    wp = tuple(w.waypoint[0, 0])
    for y in range(5):
        for x in range(5):
            cell = (1 + y - c, 1 + x - c)
            want = 0.5 if cell == wp else (0.2 if cell in path else 1.0)
            assert image[2][y, x] == pytest.approx(want), (y, x)
    dy, dx = wp[0] - 1, wp[1] - 1
    assert vector == pytest.approx([dx / 20, dy / 20, math.atan2(dy, dx)])


def test_trajectory_channel_fades_with_age_and_the_ablations():
    w = make("""
        A.....
        ......
        ......
        .....a
    """, view_radius=5, seed=3)
    moves = [E, E, E]
    for m in moves:
        w.step(np.array([m]))
    # Agent 0 walked (0,0) -> (0,3). Its own trail shows in its channel 1 at t-1, t-2, t-3.
    image = w.images[0]
    c = 5
    assert image[1][c, c - 1] == pytest.approx(1.0 - 0.3)
    assert image[1][c, c - 2] == pytest.approx(1.0 - 0.2)
    assert image[1][c, c - 3] == pytest.approx(1.0 - 0.1)
    no_traj = make("""
        A.....
        ......
        ......
        .....a
    """, view_radius=5, seed=3, observation={"trajectory": False})
    for m in moves:
        no_traj.step(np.array([m]))
    assert (no_traj.images[0, 1] == 1.0).all()
    np.testing.assert_array_equal(no_traj.images[0, 0], image[0])
    no_guid = make("""
        A.....
        ......
        ......
        .....a
    """, view_radius=5, guidance={"enabled": False})
    assert (no_guid.images[0, 2] == 1.0).all()
    assert no_guid.vectors[0] == pytest.approx([5 / 20, 3 / 20, math.atan2(3, 5)])


def test_dynamic_obstacle_trail_is_darker_than_agents():
    w = make("""
        A.......
        ........
        ....D...
        .......a
    """, view_radius=7, seed=1)
    start = tuple(w.dyn_pos[0, 0])
    w.step(np.array([WAIT]))
    now = tuple(w.dyn_pos[0, 0])
    assert now != start  # it drew a goal and moved
    image = w.images[0]
    y, x = start[0] - 0 + 7, start[1] - 0 + 7
    assert image[1][y, x] == pytest.approx(1.0 - 0.8)
    assert image[1][now[0] + 7, now[1] + 7] == 0.0 and image[0][now[0] + 7, now[1] + 7] == 0.0


def test_waypoints_advance_along_the_reference_path():
    w = make("""
        A..........a
    """, guidance={"waypoint_interval": 3, "waypoint_reach": 0.0})
    assert tuple(w.waypoint[0, 0]) == (0, 3)
    for _ in range(3):
        w.step(np.array([E]))
    assert tuple(w.waypoint[0, 0]) == (0, 6)
    for _ in range(5):
        w.step(np.array([E]))
    assert tuple(w.waypoint[0, 0]) == (0, 9)
    w.step(np.array([E]))
    assert tuple(w.waypoint[0, 0]) == (0, 11)  # the goal is the last waypoint


def test_cooperative_obstacles_never_propose_agent_cells_and_blind_ones_do():
    config = env_config_from_kwargs(map="20_20", num_agents=45, num_dynamic=30, goal_range=None)
    w = BatchedWorld(config, num_worlds=2, seed=5)
    w.reset()
    rng = np.random.default_rng(0)
    blind_into_agent = 0
    for _ in range(150):
        occ_before, coop = w.occupancy.copy(), w.dyn_cooperative.copy()
        r = w.step(rng.integers(0, 9, size=w.num_worlds * w.num_agents))
        # The proposals (dyn_next) against the occupancy they were made on; a world that ended this step
        # has been reset, so it is left out.
        e = occ_before[np.arange(2)[:, None], w.dyn_next[:, :, 0] + w.pad, w.dyn_next[:, :, 1] + w.pad]
        moved = (w.dyn_next != w.dyn_prev).any(axis=2) & ~r.episode_over[:, None]
        assert not (moved & coop & (e > 0)).any()
        assert not (moved & (e < 0)).any()
        blind_into_agent += int((moved & ~coop & (e > 0)).sum())
    assert blind_into_agent > 0


@pytest.mark.parametrize("seed", [0, 1])
def test_no_two_entities_share_a_cell_and_nobody_leaves_the_free_cells(seed):
    config = env_config_from_kwargs(map="random", random_height=12, random_width=17, random_density=0.2,
                                    num_agents=12, num_dynamic=12, goal_range=None, corner_cutting=bool(seed))
    w = BatchedWorld(config, num_worlds=3, seed=seed)
    w.reset()
    rng = np.random.default_rng(seed)
    for _ in range(200):
        w.step(rng.integers(0, 9, size=36))
        for b in range(3):
            vis = w.agent_visible[b]
            cells = [tuple(c) for c in w.agent_pos[b][vis]] + [tuple(c) for c in w.dyn_pos[b]]
            assert len(set(cells)) == len(cells)
            obstacles = w.maps[b].obstacles
            assert not obstacles[w.agent_pos[b, :, 0], w.agent_pos[b, :, 1]].any()
            assert not obstacles[w.dyn_pos[b, :, 0], w.dyn_pos[b, :, 1]].any()
            # the occupancy grid agrees with the positions
            occupied = (w.occupancy[b] != 0).sum()
            assert occupied == len(cells)


def _trajectory(w: BatchedWorld, steps: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        r = w.step(rng.integers(0, 9, size=w.num_worlds * w.num_agents))
        out.append(np.concatenate([w.images.ravel(), w.vectors.ravel(), r.reward, w.dyn_pos.ravel()]))
    return out


def test_same_seed_same_episode_bit_for_bit_and_other_seeds_differ():
    config = env_config_from_kwargs(map="32_32", num_agents=8, num_dynamic=10, goal_range=None)
    runs = []
    for seed in (7, 7, 8):
        w = BatchedWorld(config, num_worlds=1, seed=seed)
        w.reset()
        runs.append(_trajectory(w, 60, seed=0))
    for a, b in zip(runs[0], runs[1], strict=True):
        np.testing.assert_array_equal(a, b)
    assert any(not np.array_equal(a, b) for a, b in zip(runs[0], runs[2], strict=True))


def test_a_world_does_not_depend_on_the_worlds_beside_it():
    config = env_config_from_kwargs(map="20_20", num_agents=4, num_dynamic=10)
    alone = BatchedWorld(config, num_worlds=1, seed=11)
    batch = BatchedWorld(config, num_worlds=3, seed=[11, 3, 4])
    alone.reset()
    batch.reset()
    rng = np.random.default_rng(0)
    for _ in range(80):
        actions = rng.integers(0, 9, size=12)
        ra = alone.step(actions[:4])
        rb = batch.step(actions)
        np.testing.assert_array_equal(alone.images, batch.images[:4])
        np.testing.assert_array_equal(ra.reward, rb.reward[:4])


def test_task_sampling_respects_goal_range_and_reachability():
    config = env_config_from_kwargs(map="60_65_hard", num_agents=40, num_dynamic=20, goal_range=4)
    w = BatchedWorld(config, num_worlds=1, seed=2)
    for episode in range(3):
        w.episode_index[0] = episode
        w.reset()
        starts, goals = w.agent_start[0], w.agent_goal[0]
        assert (np.abs(starts - goals).max(axis=1) <= 4).all()
        assert len({tuple(g) for g in goals}) == 40
        cells = {tuple(s) for s in starts} | {tuple(d) for d in w.dyn_pos[0]}
        assert len(cells) == 60
        labels = w.labels[0]
        assert (labels[starts[:, 0], starts[:, 1]] == labels[goals[:, 0], goals[:, 1]]).all()


def test_impossible_tasks_are_clear_errors():
    config = env_config_from_kwargs(num_agents=3, num_dynamic=0)
    tiny = from_ascii("""
        ..
        @@
    """)
    with pytest.raises(MapError, match="3 agents"):
        BatchedWorld(config, maps=[tiny]).reset()
    with pytest.raises(MapError, match="no free cell"):
        from_ascii("@@\n@@")
    w = BatchedWorld(env_config_from_kwargs(num_agents=1, num_dynamic=0), maps=[from_ascii("...\n.@.")])
    with pytest.raises(MapError, match="on a static obstacle"):
        w.reset(tasks=[Task(np.array([[1, 1]]), np.array([[0, 0]]), np.zeros((0, 2)))])
    split = from_ascii("""
        .@.
        .@.
    """)
    w = BatchedWorld(env_config_from_kwargs(num_agents=1, num_dynamic=0), maps=[split])
    with pytest.raises(MapError, match="cannot be reached"):
        w.reset(tasks=[Task(np.array([[0, 0]]), np.array([[0, 2]]), np.zeros((0, 2)))])


def test_reference_path_can_be_replanned_every_n_steps():
    w = make("""
        A.........
        ..........
        .........a
    """, guidance={"replan_interval": 2})
    before = w.path[0, 0, : w.path_len[0, 0]].copy()
    w.step(np.array([S]))
    w.step(np.array([S]))  # t = 2: re-planned from the agent's new cell
    after = w.path[0, 0, : w.path_len[0, 0]]
    assert tuple(after[0]) == (2, 0) and tuple(before[0]) == (0, 0)
    assert w.waypoint_index[0, 0] >= 1


def test_carrot_mode_plans_around_seen_entities_and_aims_a_few_cells_ahead():
    w = make("""
        ..........b
        A.B.......a
        ...........
    """, guidance={"mode": "carrot", "carrot_lookahead": 3})
    w.step(np.array([WAIT, WAIT]))
    path = [tuple(p) for p in w.path[0, 0, : w.path_len[0, 0]]]
    assert (1, 2) not in path  # agent B blocks the straight line; the carrot path goes around it
    assert tuple(w.waypoint[0, 0]) == path[3]


def test_step_result_reports_the_episode_end_even_when_the_world_auto_resets():
    w = make("""
        A.a
    """)
    w.auto_reset = True
    w.step(np.array([E]))
    r = w.step(np.array([E]))
    assert r.episode_over[0] and r.done[0] and r.reached[0]
    assert w.t[0] == 0 and len(w.pop_finished()) == 1  # the next episode has begun


@pytest.mark.parametrize("seed", range(6))
def test_an_unhindered_dynamic_obstacle_walks_an_optimal_astar_path_to_its_goal(seed):
    from mapper_pbt.world.planners import astar_path

    w = make("""
        Aa@.........
        @@@...@@@...
        ......@.....
        ..X...@..@@.
        ..........@.
    """, seed=seed)  # the agent is walled in: nothing hinders the obstacle
    cells = [tuple(w.dyn_pos[0, 0])]
    w.step(np.array([WAIT]))
    goal = tuple(w.dyn_goal[0, 0])
    cells.append(tuple(w.dyn_pos[0, 0]))
    while cells[-1] != goal and len(cells) < 100:
        w.step(np.array([WAIT]))
        cells.append(tuple(w.dyn_pos[0, 0]))
    assert cells[-1] == goal
    cost = sum(math.dist(a, b) for a, b in zip(cells, cells[1:], strict=False))
    assert cost == pytest.approx(astar_path(w.maps[0].obstacles, cells[0], goal).cost)


def test_trajectory_memory_resets_every_episode():
    config = env_config_from_kwargs(map="20_20", num_agents=4, num_dynamic=10, time_limit=5)
    w = BatchedWorld(config, num_worlds=1, seed=0)
    w.reset()
    for _ in range(4):
        w.step(np.zeros(4, dtype=np.int64))
    assert (w.images[:, 1] < 1.0).sum() > 0  # trails of moving obstacles are visible
    r = w.step(np.zeros(4, dtype=np.int64))
    assert r.episode_over[0] and w.hist_count[0] == 0
    # The new episode's first observation shows current entities only: no value between the encodings.
    assert set(np.unique(w.images[:, 1])) <= {0.0, 0.5, 1.0}


def test_done_fraction_ends_the_episode_early():
    w = make("""
        Aa..
        ....
        B..b
    """, done_fraction=0.5)
    r = w.step(np.array([E, WAIT]))
    assert r.episode_over[0] and r.done.all()


@pytest.mark.parametrize("corner_cutting", [False, True])
def test_reference_paths_are_optimal_a_star_paths(corner_cutting):
    """The reference A* uses ALT landmarks on top of the octile bound: still optimal (against the planners)."""
    from mapper_pbt.world.planners import astar_path

    config = env_config_from_kwargs(map="random", random_height=23, random_width=31, random_density=0.3,
                                    num_agents=30, num_dynamic=0, goal_range=None, corner_cutting=corner_cutting)
    w = BatchedWorld(config, num_worlds=2, seed=3)
    w.reset()
    for b in range(2):
        for i in range(30):
            cells = w.path[b, i, : w.path_len[b, i]]
            steps = np.abs(np.diff(cells, axis=0))
            assert (steps.max(axis=1) == 1).all()
            cost = float(np.where(steps.sum(axis=1) == 2, math.sqrt(2), 1.0).sum())
            expected = astar_path(w.maps[b].obstacles, tuple(cells[0]), tuple(cells[-1]),
                                  corner_cutting=corner_cutting).cost
            assert cost == pytest.approx(expected)


def test_paper_trail_order_gives_the_earlier_point_the_smaller_value():
    # The paper: a trajectory point "in the earlier time has a smaller value than the later one".
    w = make("""
        A.....
        ......
        ......
        .....a
    """, view_radius=5, seed=3, observation={"trail_order": "paper"})
    for m in [E, E, E]:
        w.step(np.array([m]))
    image, c = w.images[0], 5
    assert image[1][c, c - 1] == pytest.approx(1.0 - 0.1)  # t-1: the latest point, the largest value
    assert image[1][c, c - 3] == pytest.approx(1.0 - 0.3)  # t-3: the earliest, the smallest
    assert image[1][c, c - 3] < image[1][c, c - 2] < image[1][c, c - 1]


@pytest.mark.parametrize("patience", [3, None])
def test_a_blocked_dynamic_obstacle_gives_up_after_patience_steps_or_never(patience):
    # The cooperative obstacle D's only way to any other cell is through the agent A, which waits forever.
    w = make("""
        ########
        #DAa####
        ########
    """, dynamic_patience=patience)
    draws = []
    for _ in range(20):
        w.step(np.array([0]))
        draws.append(int(w.goal_draws[0]))
    if patience is None:
        assert draws[-1] == draws[0] and w.dyn_wait[0, 0] >= 19  # holds on to its goal, never moves
    else:
        assert draws[-1] > draws[0]  # gave up and drew new goals, every patience + 1 steps


def _play(world: BatchedWorld, steps: int, rng: np.random.Generator, record: list | None = None) -> list:
    """Random moves for ``steps`` steps; the finished episodes' metrics, and (record) each step's float32 rewards
    with the step index t each world was at."""
    finished = []
    for _ in range(steps):
        t = world.t.copy()
        result = world.step(rng.integers(0, 9, size=world.num_worlds * world.num_agents))
        if record is not None:
            record.append((t, result.reward.reshape(world.num_worlds, world.num_agents).copy(),
                           world.episode_over.copy()))
        finished += world.pop_finished()
    return finished


def test_episode_discounted_returns_are_the_sum_of_gamma_to_the_t_times_each_steps_reward():
    config = env_config_from_kwargs(map="20_20", num_agents=4, num_dynamic=3, goal_range=4, time_limit=30)
    world = BatchedWorld(config, num_worlds=3, seed=5, discount=0.9)
    world.reset()
    record: list = []
    finished = _play(world, 200, np.random.default_rng(0), record)
    # The slow oracle: per world, the rewards since its episode began, each times 0.9 ** (its step index).
    sums = {b: (np.zeros(4), np.zeros(4)) for b in range(3)}
    expected = []
    for t, reward, over in record:
        for b in range(3):
            plain, discounted = sums[b]
            plain += reward[b]
            discounted += reward[b] * 0.9 ** t[b]
            if over[b]:
                expected.append((b, plain.copy(), discounted.copy()))
                sums[b] = (np.zeros(4), np.zeros(4))
    assert len(finished) == len(expected) >= 6
    for metrics, (b, plain, discounted) in zip(sorted(finished, key=lambda m: (m.world, m.episode)),
                                               sorted(expected, key=lambda e: e[0]), strict=True):
        assert metrics.world == b
        np.testing.assert_allclose(metrics.discounted_returns, discounted, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(metrics.returns, plain, rtol=1e-5, atol=1e-5)  # float64 sums of float32 rewards
        assert not np.allclose(metrics.discounted_returns, metrics.returns)
    # discount 1 (the default, eval's worlds): the return itself
    undiscounted = BatchedWorld(config, num_worlds=3, seed=5)
    undiscounted.reset()
    for m in _play(undiscounted, 200, np.random.default_rng(0)):
        np.testing.assert_allclose(m.discounted_returns, m.returns, rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match=r"discount = 1.5: expected 0 < discount <= 1"):
        BatchedWorld(config, num_worlds=1, discount=1.5)


def test_a_world_restored_mid_episode_continues_its_discounted_returns_and_an_older_snapshot_still_loads():
    config = env_config_from_kwargs(map="20_20", num_agents=4, num_dynamic=3, goal_range=4, time_limit=30)
    plain = BatchedWorld(config, num_worlds=2, seed=9, discount=0.95)
    plain.reset()
    rng = np.random.default_rng(1)
    _play(plain, 13, rng)  # mid-episode (time limit 30)
    state = plain.get_state()
    restored = BatchedWorld(config, num_worlds=2, seed=9, discount=0.95)
    restored.set_state(state)
    after = _play(plain, 100, np.random.default_rng(2))
    again = _play(restored, 100, np.random.default_rng(2))
    assert [m.discounted_returns.tolist() for m in after] == [m.discounted_returns.tolist() for m in again]
    # a snapshot from before the field: the episodes in progress start their discounted sums at 0
    older = {k: v for k, v in state.items() if k != "episode_discounted_return"}
    restored_old = BatchedWorld(config, num_worlds=2, seed=9, discount=0.95)
    restored_old.set_state(older)
    assert not restored_old.episode_discounted_return.any()
    assert [m.returns.tolist() for m in _play(restored_old, 100, np.random.default_rng(2))] == \
        [m.returns.tolist() for m in after]
