"""The configuration tree: paper defaults, overrides, and errors that name field, value and range."""

from __future__ import annotations

import pytest

from mapper_pbt.config import Config, load_config
from mapper_pbt.errors import ConfigError


def test_defaults_are_the_papers_numbers():
    cfg = Config()
    assert cfg.env.observation.view_radius == 7 and cfg.env.observation.image_shape == (3, 15, 15)
    r = cfg.env.reward
    assert (r.move, r.wait, r.collision_static, r.oscillation, r.off_route_weight, r.goal) == (
        -0.1, -0.5, -5.0, -0.3, 0.3, 30.0)
    assert cfg.evolution.eta == 2.0 and cfg.evolution.interval_episodes == 50
    assert cfg.a2c.gamma == 0.99 and cfg.a2c.lr == 3e-4
    assert cfg.env.world.non_cooperative_share == 0.5
    s1, s2 = cfg.curriculum
    assert (s1.world["map"], s1.world["num_agents"], s1.world["num_dynamic"], s1.world["goal_range"]) == (
        "20_20", 4, 10, 7)
    assert (s2.world["map"], s2.world["num_agents"], s2.world["num_dynamic"], s2.world["goal_range"]) == (
        "32_32", 20, 30, None)


def test_code_reward_preset_fills_values_and_explicit_fields_win():
    cfg = load_config(None, ["env.reward.preset=code", "env.reward.goal=10"])
    assert cfg.env.reward.move == -0.01 and cfg.env.reward.collision_agent == -0.25
    assert cfg.env.reward.goal == 10.0


def test_overrides_parse_yaml_scalars(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("population:\n  size: 3\n")
    cfg = load_config(path, ["population.size=64", "env.world.goal_range=null", "a2c.bf16=true"])
    assert cfg.population.size == 64 and cfg.env.world.goal_range is None and cfg.a2c.bf16 is True


@pytest.mark.parametrize("override, words", [
    ("a2c.gamma=1.5", ["a2c.gamma", "1.5", "less than or equal to 1"]),
    ("population.size=0", ["population.size", "0", "greater than or equal to 1"]),
    ("env.world.corner_cuting=true", ["corner_cuting", "Extra inputs are not permitted"]),
    ("env.guidance.mode=teleport", ["env.guidance.mode", "teleport", "waypoints"]),
])
def test_bad_values_name_the_field_the_value_and_the_expectation(override, words):
    with pytest.raises(ConfigError) as info:
        load_config(None, [override])
    for word in words:
        assert word in str(info.value)


def test_a_stage_with_a_bad_world_override_fails_at_load(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("curriculum:\n  - name: s\n    world: {num_agents: -1}\n")
    with pytest.raises(ConfigError, match="curriculum"):
        load_config(path)


def test_config_is_frozen_and_bad_files_are_clear_errors(tmp_path):
    cfg = Config()
    with pytest.raises(Exception, match="frozen"):
        cfg.population.size = 3  # type: ignore[misc]
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_config(bad)
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        load_config(None, ["population.size"])


def test_stage_env_merges_the_stage_world():
    cfg = Config()
    env = cfg.stage_env(1)
    assert env.world.map == "32_32" and env.world.num_agents == 20 and env.world.goal_range is None
    assert env.reward == cfg.env.reward


def test_map_names_survive_yaml_number_parsing(tmp_path):
    assert load_config(None, ["env.world.map=32_32"]).env.world.map == "32_32"
    path = tmp_path / "c.yaml"
    path.write_text("env:\n  world:\n    map: 20_20\n")
    with pytest.raises(ConfigError, match="quote map names"):
        load_config(path)


def test_overrides_index_curriculum_stages(tmp_path):
    cfg = load_config(None, ["curriculum.0.generations=5", "curriculum.1.world.num_agents=8"])
    assert cfg.curriculum[0].generations == 5 and cfg.curriculum[1].world["num_agents"] == 8
    assert cfg.curriculum[1].world["map"] == "32_32"  # the rest of the default stage stays
    with pytest.raises(ConfigError, match="index 0..1"):
        load_config(None, ["curriculum.7.generations=5"])


@pytest.mark.parametrize("override, words", [
    ("env.reward.goal=.nan", ["env.reward.goal", "nan", "finite"]),
    ("env.reward.move=.nan", ["env.reward.move", "nan", "finite"]),
    ("env.world.time_limit_factor=.inf", ["time_limit_factor", "inf", "finite"]),
    ("a2c.lr=-.inf", ["a2c.lr", "-inf"]),
    ("env.observation.agent_trail=[.nan, 0.1, 0.2]", ["agent_trail", "finite"]),
    ("env.world.time_limit=1.0e+20", ["env.world.time_limit", "1e+20"]),
    ("env.world.time_limit=3000000000", ["env.world.time_limit", "3000000000", "-2147483648..2147483647"]),
    ("evolution.interval_episodes=99999999999", ["interval_episodes", "2147483647"]),
    ("env.world.time_limit_factor=1e300", ["time_limit_factor", "less than or equal to 1000"]),
    ("run.seed=99999999999999999999", ["run.seed", "64-bit integer"]),
    ("run.max_agent_steps=99999999999999999999", ["run.max_agent_steps", "64-bit integer"]),
])
def test_non_finite_and_out_of_range_numbers_are_refused_at_load(override, words):
    with pytest.raises(ConfigError) as info:
        load_config(None, [override])
    for word in words:
        assert word in str(info.value)
    assert "\n" not in str(info.value)


def test_wide_seeds_and_int32_values_still_load():
    cfg = load_config(None, ["run.seed=9223372036854775807", "env.world.time_limit=2147483647"])
    assert cfg.run.seed == 2**63 - 1 and cfg.env.world.time_limit == 2**31 - 1


def test_binary_and_empty_config_files_are_one_line_errors(tmp_path):
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(ConfigError, match="not UTF-8 text"):
        load_config(binary)
    for text in ("", "# only a comment\n"):
        empty = tmp_path / "empty.yaml"
        empty.write_text(text)
        with pytest.raises(ConfigError, match=r"empty .*'\{\}' to run the defaults"):
            load_config(empty)
    explicit = tmp_path / "defaults.yaml"
    explicit.write_text("{}\n")
    assert load_config(explicit) == load_config(None)


def test_what_a3c_means_for_the_population_is_derived_once_on_the_config():
    # every entry point that loads a config (train, check, eval of a training config, bench train) gets the rule
    with pytest.raises(ConfigError, match=r"population.size = 2: run.algorithm 'a3c' trains one shared network"):
        load_config(None, ["run.algorithm=a3c", "population.size=2"])
    a3c = load_config(None, ["run.algorithm=a3c", "population.size=1", "population.interaction=mixed",
                             "population.mixed_share=0.5"])
    assert a3c.asynchronous and not a3c.evolves
    assert a3c.effective_interaction == "self" and a3c.effective_mixed_share == 0.0
    mixed = load_config(None, ["population.interaction=mixed", "population.mixed_share=0.5"])
    assert not mixed.asynchronous and mixed.evolves == mixed.evolution.enabled
    assert mixed.effective_interaction == "mixed" and mixed.effective_mixed_share == 0.5
    frozen = load_config(None, ["evolution.enabled=false"])
    assert not frozen.evolves and frozen.effective_interaction == frozen.population.interaction


# ---------------------------------------------------------------------- removed fields, stored trees
@pytest.mark.parametrize(("section", "field", "value", "hint"), [
    ("a2c", "greedy_eval", True, "eval --greedy"),
    ("run", "checkpoint_every", 5, "every generation is checkpointed"),
])
def test_a_removed_field_in_a_file_or_override_is_one_line_naming_it(tmp_path, section, field, value, hint):
    path = tmp_path / "job.yaml"
    path.write_text(f"{section}:\n  {field}: {str(value).lower()}\n")
    with pytest.raises(ConfigError) as caught:
        load_config(path)
    message = str(caught.value)
    assert "\n" not in message and str(path) in message and f"{section}.{field}" in message
    assert "removed" in message and hint in message
    with pytest.raises(ConfigError, match=rf"override '{section}\.{field}=1': {section}\.{field}: removed; "):
        load_config(None, [f"{section}.{field}=1"])
    with pytest.raises(ValueError, match=rf"{field} = .*removed"):  # validated directly, not through a file
        Config.model_validate({section: {field: value}})


def test_a_stored_tree_with_removed_fields_loads_without_them():
    """A run's manifest (config_json) or a checkpoint written before the fields went still loads."""
    import json

    from mapper_pbt.config import REMOVED_FIELDS, load_stored

    stored = json.loads(Config().model_dump_json())
    stored["a2c"]["greedy_eval"] = True
    stored["run"]["checkpoint_every"] = 1
    assert load_stored(stored, "stored") == Config()
    assert set(REMOVED_FIELDS) == {"a2c.greedy_eval", "run.checkpoint_every"}
    stored["a2c"]["lr"] = "fast"  # everything else is still validated
    with pytest.raises(ConfigError, match=r"stored: field 'a2c.lr' = 'fast'"):
        load_stored(stored, "stored")


def test_a_policy_manifest_written_before_fields_were_removed_still_loads(tmp_path):
    # The manifest `mapper` was first shipped with (2026-12-15), kept as it was written: its config still has
    # fields removed since. Beside the shipped weights (the same network) it loads as a policy.
    import json
    import shutil
    from pathlib import Path

    from mapper_pbt.learning.policies import load_policy_checkpoint

    root = Path(__file__).resolve().parents[2]
    directory = tmp_path / "mapper-2026-12-15"
    directory.mkdir()
    shutil.copy(root / "tests" / "data" / "mapper-manifest-2026-12-15.json", directory / "manifest.json")
    shutil.copy(root / "policies" / "mapper" / "weights.pt", directory / "weights.pt")
    tree = json.loads((directory / "manifest.json").read_text())["config"]
    assert "greedy_eval" in tree["a2c"] and "checkpoint_every" in tree["run"]  # written before they went
    ckpt = load_policy_checkpoint(directory)
    assert ckpt.config.a2c.lr == tree["a2c"]["lr"] and ckpt.image_shape == (3, 15, 15)


def test_table_ii_and_the_stable_recipe_are_stated_once():
    """The reward defaults are the 'paper' preset (Table II) and the A2C defaults the 'stable' recipe: the
    same objects, so neither can drift from the other."""
    from mapper_pbt.config import A2C_RECIPES, PAPER_REWARD, REWARD_PRESETS, STABLE_RECIPE, A2CConfig, RewardConfig

    assert REWARD_PRESETS["paper"] is PAPER_REWARD and A2C_RECIPES["stable"] is STABLE_RECIPE
    assert {name: RewardConfig.model_fields[name].default for name in PAPER_REWARD} == PAPER_REWARD
    assert {name: A2CConfig.model_fields[name].default for name in STABLE_RECIPE} == STABLE_RECIPE
    assert RewardConfig(preset="paper") == RewardConfig() and A2CConfig(recipe="stable") == A2CConfig()


def test_the_move_mask_refuses_a_world_with_corner_cutting():
    with pytest.raises(ConfigError, match=r"model.mask_blocked_moves = true .* curriculum\[0\] \(.*\) has "
                                          r"world.corner_cutting = true"):
        load_config(None, ["model.mask_blocked_moves=true", "env.world.corner_cutting=true"])
    assert load_config(None, ["model.mask_blocked_moves=true"]).model.mask_blocked_moves


def write(folder, name, text):
    path = folder / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_extends_merges_mappings_and_replaces_lists_and_scalars_along_a_chain(tmp_path):
    write(tmp_path, "base/a.yaml", "a2c: {lr: 1.0e-4, gamma: 0.9}\ncurriculum:\n  - stage: stage1\n  - stage: stage2\n")
    write(tmp_path, "base/b.yaml", "extends: a.yaml\na2c: {gamma: 0.95}\nrun: {max_wall_time_s: 60}\n")
    path = write(tmp_path, "c.yaml", "extends: base/b.yaml\nrun: {max_wall_time_s: null}\n"
                                     "curriculum:\n  - {stage: stage2, world: {goal_range: 15}}\n")
    cfg = load_config(path)
    assert (cfg.a2c.lr, cfg.a2c.gamma, cfg.run.max_wall_time_s) == (1e-4, 0.95, None)
    [stage] = cfg.curriculum  # the list replaced a.yaml's two stages; the named stage's world merged
    assert stage.name == "stage2"
    assert stage.world == {"map": "32_32", "num_agents": 20, "num_dynamic": 30, "goal_range": 15}
    assert "extends" not in cfg.model_dump() and "stage" not in cfg.model_dump()["curriculum"][0]


def test_a_named_stage_is_the_papers_and_env_world_overrides_reach_it(tmp_path):
    path = write(tmp_path, "c.yaml", "curriculum:\n  - stage: stage1\n    generations: 3\n")
    cfg = load_config(path, ["env.world.num_agents=6"])
    assert cfg.curriculum[0].model_dump() == {"name": "stage1", "generations": 3, "success_threshold": None,
                                              "world": {"map": "20_20", "num_agents": 6, "num_dynamic": 10,
                                                        "goal_range": 7}}


@pytest.mark.parametrize("files, words", [
    ({"a.yaml": "extends: b.yaml\n", "b.yaml": "extends: a.yaml\n"},
     ["a.yaml", "extends makes a cycle", "a.yaml -> ", "b.yaml -> ", "a.yaml)"]),
    ({"a.yaml": "extends: a.yaml\n"}, ["extends makes a cycle", "a.yaml -> "]),
    ({"a.yaml": "extends: nowhere.yaml\n"},
     ["a.yaml", "extends = 'nowhere.yaml'", "no such file", "expected the path of a YAML preset"]),
    ({"a.yaml": "extends: [b.yaml]\n"}, ["extends = ['b.yaml']", "expected the path of a YAML preset"]),
    ({"a.yaml": "extends: 3\n"}, ["extends = 3", "expected the path of a YAML preset"]),
    ({"a.yaml": "extends: b.yaml\n", "b.yaml": "a2c: [\n"}, ["b.yaml", "not valid YAML"]),
    ({"a.yaml": "extends: b.yaml\n", "b.yaml": "run: {checkpoint_every: 5}\n"},
     ["b.yaml", "run.checkpoint_every = 5: removed"]),
    ({"a.yaml": "curriculum:\n  - stage: stage3\n"},
     ["curriculum.0.stage = 'stage3': unknown", "['stage1', 'stage2']"]),
    ({"a.yaml": "a2c:\n  extends: b.yaml\n", "b.yaml": "{}\n"}, ["a2c.extends", "Extra inputs are not permitted"]),
])
def test_extends_and_named_stages_are_refused_in_one_line(tmp_path, files, words):
    for name, text in files.items():
        write(tmp_path, name, text)
    with pytest.raises(ConfigError) as info:
        load_config(tmp_path / "a.yaml")
    message = str(info.value)
    assert "\n" not in message
    for word in words:
        assert word in message, message
