"""Maps drawn per episode (issue 12): every episode plays the map its seed names, a world that changes maps
keeps every invariant and plays exactly the episode a world built on that map would, rows name the map, and
training map seeds never meet an evaluation suite's."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from mapper_pbt import results, seeds
from mapper_pbt.config import ConfigError, env_config_from_kwargs, load_config
from mapper_pbt.env import parallel_env
from mapper_pbt.world import BatchedWorld, generators
from mapper_pbt.world.map_source import MapSource, with_seed
from mapper_pbt.world.maps import load_map, random_map

ROOT = Path(__file__).resolve().parents[2]

#: A tiny pool of three sizes: a warehouse family whose size varies per seed, a rooms family and a fixed
#: bundled map; every map has well under dynamic_goal_pool free cells, so a directly built world's goal pool
#: (seeded by its world seed) is the drawn world's (seeded by the map) cell for cell.
POOL = ("generate:warehouse?height=12..16&width=14..19&shelf_length=3..5&margin=1",
        "generate:rooms?height=13&width=13..17&room=3..4", "20_20")
WORLD = dict(num_agents=4, num_dynamic=5, goal_range=None, time_limit=40)


def drawn_config(**world):
    return env_config_from_kwargs(**{**WORLD, "map_pool": POOL, "map_draw": "per_episode", **world})


def oracle_map(identity: str) -> np.ndarray:
    """The grid an identity names, built without the world or the source: the generator or the map file."""
    if identity.startswith("generate:"):
        spec, _, seed = identity.rpartition("&seed=")
        return generators.from_spec(spec, int(seed)).obstacles
    return load_map(identity).obstacles


def test_each_episode_plays_the_map_its_seed_names():
    config = drawn_config()
    world = BatchedWorld(config, num_worlds=3, seed=40, auto_reset=True)
    world.reset()
    rng = np.random.default_rng(0)
    seen = set()
    for _ in range(400):
        for b in range(world.num_worlds):
            episode = int(world.episode_index[b])
            entry, map_seed = seeds.episode_map(world.seeds[b], episode, len(POOL))
            spec = POOL[entry]
            identity = spec if spec == "20_20" else with_seed(spec, map_seed)
            assert world.map_names[b] == identity
            grid = oracle_map(identity)
            h, w = grid.shape
            assert np.array_equal(world.maps[b].obstacles, grid)
            # The world's own arrays hold that map in the corner, obstacles beyond it.
            P = world.pad
            assert np.array_equal(world.static_pad[b, P : P + h, P : P + w], grid)
            assert world.static_pad[b].sum() == world.static_pad[b].size - (~grid).sum()
            assert np.array_equal(np.isinf(world.cost[b, :h, :w]), grid) and np.isinf(world.cost[b, h:]).all()
            assert np.isinf(world.cost[b, :, w:]).all()
            seen.add((entry, grid.shape))
        world.step(rng.integers(0, 9, size=world.num_worlds * world.num_agents))
        for metrics in world.pop_finished():
            assert world.episode_map_name(metrics) == MapSource(config.world).identity(metrics.seed, metrics.episode)
    assert {entry for entry, _ in seen} == {0, 1, 2} and len({shape for _, shape in seen}) >= 4, seen
    assert world.height == 20 and world.width == 20  # the pool's bound: the bundled 20 x 20


def invariants(world, b):
    h, w = world.map_shape[b]
    obstacles = world.maps[b].obstacles
    for positions in (world.agent_pos[b], world.agent_goal[b], world.dyn_pos[b]):
        assert (positions[:, 0] < h).all() and (positions[:, 1] < w).all() and (positions >= 0).all()
        assert not obstacles[positions[:, 0], positions[:, 1]].any()
    P = world.pad
    occupied = world.occupancy[b, P : P + h, P : P + w]
    assert (world.occupancy[b] != 0).sum() == (occupied != 0).sum() == world.num_agents + world.num_dynamic
    assert (occupied[world.agent_pos[b, :, 0], world.agent_pos[b, :, 1]] > 0).all()


def test_a_world_that_changes_maps_plays_the_episode_of_a_world_built_on_that_map():
    """For episodes of every size, the drawn world's first observation and the whole episode (every output of
    every step) equal those of a world constructed directly on the episode's map."""
    config = drawn_config()
    fixed = env_config_from_kwargs(**WORLD)
    world = BatchedWorld(config, num_worlds=3, seed=7, auto_reset=False)
    shapes = set()
    for round_ in range(4):
        world.episode_index[:] = [3 * round_, 3 * round_ + 1, 3 * round_ + 2]
        world.reset()
        direct = []
        for b in range(world.num_worlds):
            invariants(world, b)
            shapes.add(world.maps[b].obstacles.shape)
            one = BatchedWorld(fixed, num_worlds=1, seed=world.seeds[b], auto_reset=False, maps=[world.maps[b]])
            one.episode_index[0] = world.episode_index[b]
            one.reset()
            n = world.num_agents
            assert np.array_equal(world.images[b * n : (b + 1) * n], one.images)
            assert np.array_equal(world.vectors[b * n : (b + 1) * n], one.vectors)
            direct.append(one)
        rng = np.random.default_rng(round_)
        over = np.zeros(world.num_worlds, dtype=bool)
        while not over.all():
            actions = rng.integers(0, 9, size=(world.num_worlds, world.num_agents))
            result = world.step(actions.reshape(-1))
            for b, one in enumerate(direct):
                if over[b]:
                    continue
                mine = one.step(actions[b])
                n = world.num_agents
                for name in ("reward", "reached", "done", "acted", "collision", "moved"):
                    assert np.array_equal(getattr(result, name)[b * n : (b + 1) * n], getattr(mine, name)), name
                assert np.array_equal(world.images[b * n : (b + 1) * n], one.images)
                assert np.array_equal(world.dyn_pos[b], one.dyn_pos[0])
                invariants(world, b)
            over |= result.episode_over
        drawn = sorted(world.pop_finished(), key=lambda m: m.world)
        for b, one in enumerate(direct):
            (alone,) = one.pop_finished()
            mine = drawn[b]
            assert (mine.steps, mine.reached, mine.dynamic_goal_draws, mine.dynamic_replans) == (
                alone.steps, alone.reached, alone.dynamic_goal_draws, alone.dynamic_replans)
            assert np.array_equal(mine.returns, alone.returns)
    assert len(shapes) >= 4, shapes


def test_lra_star_plays_a_drawn_map_as_it_plays_that_map():
    from mapper_pbt.evaluation.episode import play
    from mapper_pbt.evaluation.lra_star import LRAStarController

    config = drawn_config(num_agents=3, num_dynamic=3)
    fixed = env_config_from_kwargs(**{**WORLD, "num_agents": 3, "num_dynamic": 3})
    for seed in (5, 6):
        played = play(config, LRAStarController(config), seed=seed)
        grid = MapSource(config.world).for_episode(seed, 0).grid
        world = BatchedWorld(fixed, num_worlds=1, seed=seed, auto_reset=False, maps=[grid])
        world.reset()
        controller = LRAStarController(fixed)
        while True:
            result = world.step(controller(world))
            if result.episode_over[0]:
                break
        (alone,) = world.pop_finished()
        assert (played.metrics.steps, played.metrics.reached) == (alone.steps, alone.reached)
        assert np.array_equal(played.metrics.returns, alone.returns)


def test_episode_rows_name_the_map_the_episode_was_played_on():
    from mapper_pbt.config import A2CConfig, ModelConfig
    from mapper_pbt.population.rollout import RolloutWorker

    config = drawn_config(time_limit=12)
    worker = RolloutWorker(config, 2, seed=3, model_cfg=ModelConfig(), a2c_cfg=A2CConfig(n_steps=8))
    rows = []
    played = {}  # (world, episode) -> the grid the world held while playing it
    for _ in range(6):
        for b in range(2):
            played[(b, int(worker.world.episode_index[b]))] = worker.world.maps[b].obstacles
        _, episodes = worker.sample(8)
        rows += episodes
    assert len(rows) >= 4
    for row in rows:
        grid = oracle_map(row["map"])
        key = (row["world"], row["world_episode"])
        if key in played:
            assert np.array_equal(grid, played[key])
        assert row["map"] == MapSource(config.world).identity(worker.world.seeds[row["world"]], row["world_episode"])
    assert len({row["map"] for row in rows}) >= 3


def test_a_fixed_map_world_is_what_it_was():
    """map_draw per_world, no pool: the map every world keeps is load_map's, as before pools; rows name it."""
    config = env_config_from_kwargs(map="random", random_height=9, random_width=11, num_agents=2, num_dynamic=1)
    world = BatchedWorld(config, num_worlds=2, seed=4)
    assert world.map_names == ["random_9x11_0.15_4", "random_9x11_0.15_5"]
    assert np.array_equal(world.maps[1].obstacles, random_map(9, 11, 0.15, 5).obstacles)
    spec = "generate:rooms?height=13&width=15"
    world = BatchedWorld(env_config_from_kwargs(map=spec, num_agents=2, num_dynamic=1), num_worlds=2, seed=8)
    assert world.map_names == [f"{spec}&seed=8", f"{spec}&seed=9"] and not world.per_episode
    assert np.array_equal(world.maps[0].obstacles, load_map(world.map_names[0]).obstacles)


def test_a_per_world_pool_keeps_one_map_per_world_of_several_sizes():
    config = env_config_from_kwargs(**{**WORLD, "map_pool": ("20_20", "generate:rooms?height=11&width=11")})
    world = BatchedWorld(config, num_worlds=6, seed=0, auto_reset=True)
    names = list(world.map_names)
    for b, name in enumerate(names):
        rooms = f"generate:rooms?height=11&width=11&seed={world.seeds[b]}"
        assert name == ("20_20", rooms)[seeds.world_map_entry(world.seeds[b], 2)]
    assert {n == "20_20" for n in names} == {True, False}, names
    world.reset()
    rng = np.random.default_rng(1)
    for _ in range(60):
        world.step(rng.integers(0, 9, size=world.num_worlds * world.num_agents))
        for b in range(world.num_worlds):
            invariants(world, b)
    assert world.map_names == names


def test_parallel_env_draws_a_map_per_episode():
    env = parallel_env(config=drawn_config(), seed=11)
    shapes = []
    for episode in range(6):
        observations, _ = env.reset(seed=11 if episode == 0 else None)
        assert all(o["image"].shape == (3, 15, 15) for o in observations.values())
        world = env.world
        assert env.state().shape == world.maps[0].obstacles.shape
        assert np.array_equal(world.maps[0].obstacles, oracle_map(world.map_names[0]))
        shapes.append(env.state().shape)
        while env.agents:
            env.step({a: int(np.random.default_rng(episode).integers(9)) for a in env.agents})
    assert len(set(shapes)) >= 3, shapes


@pytest.mark.parametrize("world, message", [
    ({"map_pool": []}, "map_pool = []: expected at least one map"),
    ({"map_pool": "20_20"}, "map_pool = '20_20': expected a list"),
    ({"map_pool": ["20_20", 2020]}, "map_pool[1] = 2020: expected a map name"),
    ({"map_pool": ["generate:hall?x=1"]}, "map_pool[0]: map 'generate:hall?x=1'"),
    ({"map_draw": "per_episode"}, "map_draw = 'per_episode': map = '20_20' is one fixed map"),
    ({"map_draw": "per_episode", "map": "generate:rooms?seed=3"}, "is one fixed map"),
    ({"map_draw": "per_episode", "map": "random", "random_map_seed": 3}, "random_map_seed = 3"),
    ({"map_draw": "sometimes"}, "map_draw"),
])
def test_bad_pool_settings_are_one_line_errors_naming_the_field(world, message):
    stage = yaml.safe_dump(world, default_flow_style=True).strip()
    with pytest.raises(ConfigError) as error:
        load_config(None, [f"curriculum=[{{name: s, world: {stage}}}]"])
    assert message in str(error.value) and "\n" not in str(error.value), str(error.value)


def test_check_names_the_pool_entry_that_cannot_be_loaded_or_hold_the_task():
    from mapper_pbt.world.preflight import check_config

    bad = load_config(None, ['curriculum=[{name: s, world: {map_pool: ["20_20", "nowhere"], map_draw: per_episode}}]'])
    with pytest.raises(ConfigError, match=r"curriculum\[0\] \(s\).world.map_pool\[1\] = 'nowhere'"):
        check_config(bad)
    crowded = load_config(None, ['curriculum=[{name: s, world: {map_pool: ["generate:rooms?height=8&width=8"], '
                                 'map_draw: per_episode, num_agents: 40}}]'])
    with pytest.raises(ConfigError, match=r"map 'generate:rooms\?height=8&width=8&seed=\d+' .* cannot hold the task"):
        check_config(crowded)


@pytest.mark.parametrize("preset", ["general.yaml", "general_stage1.yaml"])
def test_map_seeds_drawn_in_training_never_meet_an_evaluation_suites(preset):
    """Every map seed a training world draws per episode has bit 45 and never bit 46, every per-world map seed
    (a training world seed) neither; every map seed of the generated-layouts suite has bit 46. Checked on the
    real seed tree of jobs/general.yaml and general_stage1.yaml (every member's worlds, their first 200
    episodes) against every episode of jobs/eval/generated.yaml, generator by generator."""
    from mapper_pbt.evaluation.suite import load_suite

    suite = load_suite(ROOT / "jobs" / "eval" / "generated.yaml")
    evaluation: dict[str, set[int]] = {}
    for setting in suite.settings:
        kind = generators.parse_spec(setting.map)[0]
        for episode in range(setting.episodes):
            seed = seeds.evaluation_seed(suite.seed, setting.name, episode)
            assert seed & seeds.EVAL_SEED_DOMAIN
            evaluation.setdefault(kind, set()).add(seed)
            # an evaluation world drawing per episode stays in the evaluation domain
            assert seeds.episode_map(seed, 0, 3)[1] & seeds.EVAL_SEED_DOMAIN
    config = load_config(ROOT / "jobs" / preset)
    training: dict[str, set[int]] = {}
    for index in range(len(config.curriculum)):
        world = config.stage_env(index).world
        source = MapSource(world)
        for member in range(config.population.size):
            world_seed, _ = seeds.rollout_seeds(seeds.member_seeds(seeds.member_seed(config.run.seed, member))[1])
            for b in range(config.population.worlds_per_worker):
                for episode in range(200 if source.per_episode else 1):
                    entry, map_seed = source._choice(world_seed + b, episode if source.per_episode else None)
                    if source.kinds[entry] == "fixed":
                        continue
                    kind = generators.parse_spec(source.entries[entry])[0]
                    assert not map_seed & seeds.EVAL_SEED_DOMAIN
                    training.setdefault(kind, set()).add(map_seed)
    assert set(training) == {"warehouse", "random", "rooms"}
    for kind, used in training.items():
        assert not used & evaluation.get(kind, set()), kind


def test_episode_map_draws_cover_the_pool_and_keep_their_domains():
    entries = [seeds.episode_map(123, e, 3)[0] for e in range(300)]
    assert sorted(set(entries)) == [0, 1, 2] and min(np.bincount(entries)) > 70
    for world_seed in (0, 2**32 + 5, seeds.EVAL_SEED_DOMAIN + 9):
        for episode in range(50):
            _, seed = seeds.episode_map(world_seed, episode, 2)
            assert seed & seeds.MAP_SEED_DOMAIN and seed < 2 * seeds.EVAL_SEED_DOMAIN
            assert bool(seed & seeds.EVAL_SEED_DOMAIN) == bool(world_seed & seeds.EVAL_SEED_DOMAIN)


def test_a_short_training_run_moves_from_a_fixed_map_onto_a_drawn_pool(tmp_path):
    """Real members in process: stage 0 on 20_20, stage 1 on a tiny pool drawn per episode; every episode row
    names its map, and each one of the pool stage rebuilds from its name alone."""
    from mapper_pbt.population.coordinator import Coordinator
    from mapper_pbt.population.local import LocalHandle
    from mapper_pbt.population.member import Member, member_seed

    pool = '["generate:rooms?height=9..11&width=9..13&room=3", "generate:random?height=8&width=10..12"]'
    config = load_config(None, [
        "env.world.time_limit=12", "a2c.n_steps=6", "evolution.interval_episodes=2", "population.size=2",
        "population.worlds_per_worker=2", "run.max_generations=3",
        'curriculum=[{name: fixed, generations: 1, world: {map: "20_20", num_agents: 2, num_dynamic: 1, '
        'goal_range: 4}}, {name: drawn, world: {map_pool: ' + pool + ', map_draw: per_episode, num_agents: 2, '
        'num_dynamic: 1, goal_range: null}}]'])

    members = {i: LocalHandle(Member(i, config, tmp_path, "run", member_seed(0, i))) for i in range(2)}
    Coordinator(config, tmp_path, "run", 0, members=members).run()
    episodes = results.read(tmp_path, "episodes")
    assert set(episodes.stage) == {"fixed", "drawn"}
    assert set(episodes[episodes.stage == "fixed"]["map"]) == {"20_20"}
    drawn = episodes[episodes.stage == "drawn"]["map"]
    assert len(drawn) >= 4 and drawn.str.contains("&seed=").all() and drawn.nunique() >= 3
    for name in drawn:
        kind = generators.parse_spec(name)[0]
        grid = load_map(name)
        assert grid.obstacles.shape[0] <= 11 and kind in ("rooms", "random")


def test_an_evaluation_setting_can_draw_from_a_pool(tmp_path):
    """Evaluation plays each episode in its own world (seeded with bit 46): a pool setting gives every episode
    a pool entry and a layout of its own, in the evaluation domain, and every method meets the same one."""
    from mapper_pbt.evaluation.suite import Method, load_suite, plan, run_chunk

    suite_file = tmp_path / "pool.yaml"
    suite_file.write_text(yaml.safe_dump({"name": "pool", "seed": 0, "episodes_per_chunk": 3, "settings": [
        {"name": "mixed", "map": "20_20", "num_agents": 3, "num_dynamic": 2, "episodes": 3,
         "map_pool": ["generate:rooms?height=11&width=11", "generate:random?height=9&width=12"]}]}))
    suite = load_suite(suite_file)
    chunks = plan(suite, [Method("lra_star", "lra_star"), Method("random", "random")], "run").chunks
    outcome = {chunk.method: run_chunk(chunk)["rows"] for chunk in chunks}
    assert [row["status"] for rows in outcome.values() for row in rows] == ["ok"] * 6
    source = MapSource(chunks[0].env.world)
    drawn = [source.for_world(row["seed"]) for row in outcome["lra_star"]]
    assert all(d.identity.endswith(f"&seed={row['seed']}") for d, row in zip(drawn, outcome["lra_star"],
                                                                                 strict=True))
    assert all(row["seed"] & seeds.EVAL_SEED_DOMAIN for row in outcome["random"])


def test_bench_pair_times_a_drawn_setting_beside_a_fixed_one():
    from mapper_pbt.commands.bench.env import bench_pair, format_pair

    common = dict(num_agents=2, num_dynamic=2, time_limit=5)
    result = bench_pair(dict(map="generate:rooms?height=9..11&width=9&room=3", map_draw="per_episode", **common),
                        dict(map="20_20", **common), seconds=0.3, repeats=2)
    assert result["first"]["maps_drawn_per_episode"] > 0.5 and result["against"]["maps_drawn_per_episode"] == 0
    assert len(result["first"]["agent_steps_per_cpu_s"]) == 2 and result["ratio"] > 0
    assert "ratio first / against" in format_pair(result)
