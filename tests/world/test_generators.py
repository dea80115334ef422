"""Procedural maps (mapper_pbt.world.generators): seeded, connected (against a plain flood fill), the layouts they
promise, .map files the world reads back, and clear errors."""

from __future__ import annotations

import subprocess
import sys
from collections import deque
from pathlib import Path

import numpy as np
import pytest

from mapper_pbt.errors import MapError
from mapper_pbt.world import generators
from mapper_pbt.world.maps import from_ascii, load_map, parse_movingai


def regions_oracle(obstacles: np.ndarray) -> int:
    """Connected regions of free cells under the strict motion rule (a diagonal step needs both orthogonal
    neighbours free, so 8-connectivity without corner cutting is 4-connectivity): a plain BFS."""
    h, w = obstacles.shape
    seen = np.zeros_like(obstacles)
    count = 0
    for start in zip(*np.nonzero(~obstacles), strict=True):
        if seen[start]:
            continue
        count += 1
        seen[start] = True
        queue = deque([start])
        while queue:
            r, c = queue.popleft()
            for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                nr, nc = r + dr, c + dc
                if 0 <= nr < h and 0 <= nc < w and not obstacles[nr, nc] and not seen[nr, nc]:
                    seen[nr, nc] = True
                    queue.append((nr, nc))
    return count


@pytest.mark.parametrize("kind", generators.KINDS)
def test_every_kind_is_seeded_and_connected_over_many_seeds(kind):
    names = set()
    for seed in range(12):
        grid = generators.generate(kind, seed, num_agents=10, num_dynamic=5)
        again = generators.generate(kind, seed)
        assert np.array_equal(grid.obstacles, again.obstacles), "the same seed must give the same map"
        assert regions_oracle(grid.obstacles) == 1, (kind, seed)
        assert grid.name.startswith(f"{kind}_{grid.height}x{grid.width}_s{seed}")
        names.add(grid.obstacles.tobytes())
    assert len(names) == 12, "different seeds should give different maps"


def test_the_drawn_parameters_stay_in_their_ranges():
    for seed in range(20):
        p = generators.resolve("warehouse", {"height": (30, 40), "shelf_length": (4, 6)}, seed)
        assert 30 <= p["height"] <= 40 and 4 <= p["shelf_length"] <= 6
        assert 30 <= generators.generate("warehouse", seed, {"height": (30, 40)}).height <= 40


def test_warehouse_without_pallets_is_rows_of_equal_shelf_blocks():
    params = {"height": 41, "width": 57, "pallets": 0.0, "shelf_depth": 2, "shelf_length": 7, "aisle": 2,
              "cross_aisle": 3, "margin": 2}
    grid = generators.generate("warehouse", 5, params).obstacles
    assert grid.shape == (41, 57)
    # Every horizontal run of obstacles is one shelf long, every vertical run one shelf deep.
    for row in grid:
        runs = np.diff(np.flatnonzero(np.diff(np.r_[0, row.astype(int), 0])))[::2]
        assert set(runs.tolist()) <= {7}
    for col in grid.T:
        runs = np.diff(np.flatnonzero(np.diff(np.r_[0, col.astype(int), 0])))[::2]
        assert set(runs.tolist()) <= {2}
    # The racks fill the space inside the margin: 9 rows of blocks ((41 - 4 + 2) // 4) by 5 columns.
    assert grid.sum() == 9 * 5 * 2 * 7
    assert not grid[:2].any() and not grid[-2:].any() and not grid[:, :2].any() and not grid[:, -2:].any()


def test_pallets_never_cut_the_floor():
    params = {"height": 25, "width": 25, "aisle": 1, "cross_aisle": 1, "margin": 1, "shelf_length": 5}
    racks = generators.generate("warehouse", 1, {**params, "pallets": 0.0}).obstacles
    grid = generators.generate("warehouse", 1, {**params, "pallets": 0.2}).obstacles
    assert regions_oracle(grid) == 1
    assert (grid & ~racks).sum() > 0.1 * (~racks).sum()  # many pallets were placed, yet the floor is one region
    assert (racks & ~grid).sum() == 0


def test_rooms_without_loops_are_a_perfect_maze_of_rooms():
    """loops = 0: the doors form a spanning tree, so closing any one door cuts the map in two."""
    params = {"height": 25, "width": 31, "room": 5, "door": 1, "loops": 0.0}
    grid = generators.generate("rooms", 3, params).obstacles.copy()
    rooms = (25 // 6) * (31 // 6)
    walls_inside = np.zeros_like(grid)
    walls_inside[0::6, :] = True
    walls_inside[:, 0::6] = True
    doors = list(zip(*np.nonzero(walls_inside & ~grid), strict=True))
    assert len(doors) == rooms - 1
    for cell in doors:
        grid[cell] = True
        assert regions_oracle(grid) == 2, cell
        grid[cell] = False


def test_a_map_file_reads_back_as_the_same_grid(tmp_path):
    grid = generators.generate("rooms", 7)
    parsed = parse_movingai(generators.write_movingai(grid), "x")
    assert np.array_equal(parsed.obstacles, grid.obstacles)


def test_check_map_refuses_split_floors_and_tasks_that_do_not_fit():
    split = from_ascii("""
        ..#..
        ..#..
        ..#..
    """)
    with pytest.raises(MapError, match="2 regions"):
        generators.check_map(split)
    with pytest.raises(MapError, match="free cells"):
        generators.check_map(generators.generate("random", 0, {"height": 4, "width": 4, "density": 0.0}),
                             num_agents=10, num_dynamic=10)


@pytest.mark.parametrize(("kind", "params", "words"), [
    ("mazes", {}, "expected one of warehouse, random, rooms"),
    ("random", {"colour": 3}, "unknown parameter 'colour'"),
    ("random", {"density": (0.4, 0.2)}, "random.density = (0.4, 0.2); expected 0.0 <= low <= high <= 0.45"),
    ("warehouse", {"shelf_length": 2.5}, "warehouse.shelf_length = 2.5; expected whole numbers"),
    ("rooms", {"door": "wide"}, "rooms.door = 'wide'; expected a number or a [low, high] pair"),
])
def test_bad_parameters_are_one_line_errors(kind, params, words):
    with pytest.raises(MapError) as error:
        generators.generate(kind, 0, params)
    assert words in str(error.value) and "\n" not in str(error.value)


@pytest.mark.subprocess
def test_the_cli_writes_a_map_the_world_loads_and_render_draws(tmp_path):
    out = tmp_path / "site.map"
    cli = [sys.executable, "-m", "mapper_pbt.cli"]
    done = subprocess.run([*cli, "maps", "generate", "warehouse", "--seed", "4", "--param", "height=21",
                           "--param", "width=30", "--param", "shelf_length=4,6", "--agents", "8",
                           "--output", str(out)], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    assert "wrote" in done.stdout and out.is_file()
    expected = generators.generate("warehouse", 4, {"height": 21, "width": 30, "shelf_length": (4, 6)})
    assert np.array_equal(load_map(str(out)).obstacles, expected.obstacles)
    svg = tmp_path / "site.svg"
    done = subprocess.run([*cli, "render", "--map", str(out), "--agents", "8", "--dynamic", "4", "--steps", "3",
                           "--output", str(svg)], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    assert svg.read_text().startswith("<svg") or "<svg" in svg.read_text()[:500]
    bad = subprocess.run([*cli, "maps", "generate", "random", "--param", "density=lots"], capture_output=True,
                         text=True, check=False)
    assert bad.returncode == 2 and bad.stderr.startswith("error: --param 'density=lots'")
    assert "Traceback" not in bad.stderr


@pytest.mark.subprocess
def test_maps_without_a_subcommand_still_lists_the_bundled_maps():
    done = subprocess.run([sys.executable, "-m", "mapper_pbt.cli", "maps"], capture_output=True, text=True,
                          check=True)
    assert "60_65_hard" in done.stdout and "32_32" in done.stdout


# ---------------------------------------------------------------------- generated maps wherever a map is named
def _world_config(map_spec: str, **fields):
    from mapper_pbt.config import WorldConfig, load_config, validate

    env = load_config(None, []).stage_env(0)
    world = validate(WorldConfig, {**env.world.model_dump(), "map": map_spec, **fields}, "test")
    return env.model_copy(update={"world": world})


def test_a_spec_names_a_generated_map_in_the_world_seeded_by_each_world():
    from mapper_pbt.world.batched import BatchedWorld

    env = _world_config("generate:warehouse?height=21&width=30&shelf_length=4..6", num_agents=8, num_dynamic=4)
    world = BatchedWorld(env, num_worlds=3, seed=[11, 12, 11])
    world.reset()
    expected = [generators.generate("warehouse", s, {"height": 21, "width": 30, "shelf_length": (4, 6)})
                for s in (11, 12)]
    assert np.array_equal(world.maps[0].obstacles, expected[0].obstacles)
    assert np.array_equal(world.maps[1].obstacles, expected[1].obstacles)
    assert np.array_equal(world.maps[2].obstacles, expected[0].obstacles)
    fixed = BatchedWorld(_world_config("generate:rooms?height=19&width=19&seed=4", num_agents=4, num_dynamic=2),
                         num_worlds=2, seed=[1, 2])
    assert fixed.maps[0].name == fixed.maps[1].name == generators.generate("rooms", 4, {"height": 19,
                                                                                        "width": 19}).name


@pytest.mark.parametrize(("spec", "words"), [
    ("generate:mazes", "map generator 'mazes': unknown"),
    ("generate:warehouse?height=2", "warehouse.height = 2; expected 8 <= low <= high <= 1024"),
    ("generate:rooms?door=wide", "door = 'wide'; expected a number or LOW..HIGH"),
    ("generate:random?seed=1..2", "seed = '1..2'; expected an integer >= 0"),
])
def test_a_bad_spec_is_refused_by_the_config_naming_the_part(spec, words):
    from mapper_pbt.errors import ConfigError

    with pytest.raises(ConfigError) as error:
        _world_config(spec)
    assert words in str(error.value) and spec in str(error.value)


def test_the_generated_suite_plays_every_episode_on_its_own_unseen_layout():
    """Each setting's map seed is its episode's seed (>= EVAL_SEED_DOMAIN, which no training world's seed
    reaches: tests/evaluation/test_evaluation.py checks the training side from the real constructors)."""
    from mapper_pbt.evaluation import suite as evaluation

    root = Path(__file__).resolve().parents[2]
    suite = evaluation.load_suite(root / "jobs" / "eval" / "generated.yaml")
    kinds = set()
    for setting in suite.settings:
        world = setting.world_config()
        assert world.map.startswith("generate:") and world.random_map_seed is None, setting.name
        kind, _, fixed = generators.parse_spec(world.map)
        assert fixed is None, setting.name
        kinds.add(kind)
        env = evaluation.method_env(evaluation.parse_method("lra_star"), setting, suite)
        seeds = [evaluation.episode_seed(suite.seed, setting.name, e) for e in range(setting.episodes)]
        assert min(seeds) >= evaluation.EVAL_SEED_DOMAIN
        name = evaluation.make_world(env, seeds[0]).maps[0].name
        assert name.startswith(f"{kind}_") and f"_s{seeds[0]}_" in name, (setting.name, name)
    assert kinds == set(generators.KINDS)


def test_the_validation_suites_share_no_episode_with_the_reported_suites():
    """Choosing a policy on jobs/eval/validation.yaml or validation_crowd.yaml tunes on none of Table I's or the
    generated suite's episodes: every seed is an evaluation seed, no seed of one suite is a seed of another, and
    every validation episode is played on a generated map (no Table I map)."""
    import itertools

    from mapper_pbt.evaluation import suite as evaluation

    root = Path(__file__).resolve().parents[2] / "jobs" / "eval"
    suites = {name: evaluation.load_suite(root / f"{name}.yaml")
              for name in ("validation", "validation_crowd", "table1", "generated")}
    seeds = {}
    for name, suite in suites.items():
        seeds[name] = {evaluation.episode_seed(suite.seed, s.name, e)
                       for s in suite.settings for e in range(s.episodes)}
        assert len(seeds[name]) == sum(s.episodes for s in suite.settings), name
        assert min(seeds[name]) >= evaluation.EVAL_SEED_DOMAIN, name
    for one, other in itertools.combinations(seeds, 2):
        assert not seeds[one] & seeds[other], (one, other)
    for name in ("validation", "validation_crowd"):
        assert all(s.world_config().map.startswith("generate:") for s in suites[name].settings), name
