"""The job presets in jobs/: every file loads and resolves to its pinned tree, each states only what differs
from what it extends, the smoke run is small, and the paper's numbers are pinned."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest
import yaml

from mapper_pbt.cli import main
from mapper_pbt.config import Config, load_config, read_preset

JOBS = Path(__file__).resolve().parents[2] / "jobs"
PRESETS = sorted(JOBS.glob("*.yaml"))
#: Every preset's resolved tree (load_config(...).model_dump(mode="json")), one preset a line: a preset that
#: resolves otherwise (an edit of it, of a file it extends, of PAPER_STAGES or of a default) fails below.
RESOLVED = Path(__file__).resolve().parents[1] / "data" / "presets_resolved.json"
STAGE1_VARIANTS = ["ablation_no_traj", "ablation_no_guid", "primal_star"]


def load(name: str) -> Config:
    return load_config(JOBS / f"{name}.yaml")


def flat(tree: Any, prefix: str = "") -> dict[str, Any]:
    """{'a.b.c': value} of a nested dict (lists of stages keep their index: 'curriculum.0.world.map')."""
    if isinstance(tree, dict):
        items = tree.items()
    elif isinstance(tree, list | tuple) and tree and isinstance(tree[0], dict):
        items = enumerate(tree)
    else:
        return {prefix: tree}
    out: dict[str, Any] = {}
    for key, value in items:
        out.update(flat(value, f"{prefix}.{key}" if prefix else str(key)))
    return out


def differences(a: Config, b: Config) -> set[str]:
    left, right = flat(a.model_dump()), flat(b.model_dump())
    return {key for key in left.keys() | right.keys() if left.get(key, object()) != right.get(key, object())}


def test_the_expected_presets_exist() -> None:
    names = {path.stem for path in PRESETS}
    assert {"smoke", "stage1", "stage2", "curriculum", "cluster", *STAGE1_VARIANTS} <= names


@pytest.mark.parametrize("path", PRESETS, ids=lambda p: p.name)
def test_every_preset_loads(path: Path) -> None:
    config = load_config(path)
    assert isinstance(config, Config)
    for index in range(len(config.curriculum)):
        config.stage_env(index)  # every stage's world validates


def test_every_preset_resolves_to_its_pinned_tree() -> None:
    """Written with extends and named stages, each preset is still the tree it was written out as (the pins
    were taken before the presets were shortened); a change shows as the flat keys that differ. After an
    intended change, rewrite the pins with `python tests/system/test_jobs.py --pin` and say why in the commit."""
    pinned = json.loads(RESOLVED.read_text())
    assert sorted(pinned) == [path.stem for path in PRESETS]
    for path in PRESETS:
        tree, pin = flat(load_config(path).model_dump(mode="json")), flat(pinned[path.stem])
        changed = {key: (pin.get(key), tree.get(key)) for key in tree.keys() | pin.keys()
                   if tree.get(key) != pin.get(key)}
        assert not changed, f"{path.name}: (pinned, now) {changed}"


@pytest.mark.parametrize("path", PRESETS, ids=lambda p: p.name)
def test_every_preset_passes_check(path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(path)]) == 0, capsys.readouterr().err


@pytest.mark.parametrize("path", PRESETS, ids=lambda p: p.name)
def test_every_number_in_a_preset_has_a_comment(path: Path) -> None:
    """nanoGPT style: each number says why it has that value."""
    for number, line in enumerate(path.read_text().splitlines(), 1):
        code = line.split("#", 1)[0]
        if ":" in code and re.search(r":\s*-?[0-9.]+(e-?[0-9]+)?\s*$", code):
            assert "#" in line, f"{path.name}:{number}: {line.strip()!r} has no comment saying why"


@pytest.mark.parametrize("path", PRESETS, ids=lambda p: p.name)
def test_map_names_are_strings(path: Path) -> None:
    """YAML reads an unquoted 20_20 as the integer 2020: every map name must be a quoted string."""
    tree = yaml.safe_load(path.read_text()) or {}
    maps = [value for key, value in flat(tree).items() if key.endswith("world.map")]
    assert all(isinstance(value, str) for value in maps), maps


def restated(tree: dict[str, Any], inherited: dict[str, Any]) -> list[str]:
    """The keys of a preset's own tree, outside its curriculum, whose value it would have anyway: the value
    of the file it extends (``inherited``, that file's resolved tree), else the field's default."""
    base = flat(Config().model_dump())
    base.update(flat({k: v for k, v in inherited.items() if k != "curriculum"}))
    own = {k: v for k, v in tree.items() if k not in ("curriculum", "extends")}
    return sorted(key for key, value in flat(own).items() if key in base and base[key] == value)


@pytest.mark.parametrize("path", PRESETS, ids=lambda p: p.name)
def test_no_preset_restates_what_it_inherits(path: Path) -> None:
    """Each number lives once: the defaults in mapper_pbt/config/ are the paper's (Table II and "Training
    Details"), and a preset sets only what differs from them or from the preset it extends (a comment may
    point to the inherited value). A curriculum is left out: a stage names its whole world, or one of the
    paper's stages (PAPER_STAGES), so it reads alone, and the paper's numbers there are pinned below."""
    tree = yaml.safe_load(path.read_text()) or {}
    inherited = read_preset(path.parent / tree["extends"]) if "extends" in tree else {}
    assert restated(tree, inherited) == []


def test_the_restated_check_can_fail() -> None:
    assert restated({"a2c": {"lr": 3e-4, "gamma": 0.9}, "population": {"interaction": "self"}}, {}) == [
        "a2c.lr", "population.interaction"]
    assert restated({"extends": "stage1.yaml", "run": {"max_wall_time_s": 1800}},
                    read_preset(JOBS / "stage1.yaml")) == ["run.max_wall_time_s"]


def test_smoke_is_small() -> None:
    config = load("smoke")
    assert config.population.size <= 2
    assert config.run.max_generations is not None and config.run.max_generations <= 2
    assert config.run.max_wall_time_s is not None and config.run.max_wall_time_s < 120
    assert config.evolution.interval_episodes <= 2
    assert config.a2c.n_steps <= 16
    assert config.population.worlds_per_worker <= 2
    assert config.population.num_rollout_workers == 0  # in-process rollouts: no extra actors to start
    assert config.population.size * config.population.member_cpus <= 2  # fits a 2-core machine
    assert len(config.curriculum) == 1
    world = config.stage_env(0).world
    assert (world.map, world.num_agents, world.num_dynamic, world.goal_range) == ("20_20", 2, 2, 5)
    assert world.time_limit is not None and world.time_limit <= 64


def assert_paper_training_parameters(config: Config) -> None:
    """The paper's "Training Details": lambda 0.3, eta 2, K 50, gamma 0.99, lr 3e-4."""
    assert config.env.reward.off_route_weight == 0.3
    assert config.evolution.eta == 2.0
    assert config.evolution.interval_episodes == 50
    assert config.a2c.gamma == 0.99
    assert config.a2c.lr == 3e-4


def test_stage1_is_the_papers_first_stage() -> None:
    config = load("stage1")
    assert len(config.curriculum) == 1
    world = config.stage_env(0).world
    assert world.map == "20_20"
    assert world.num_agents == 4
    assert world.num_dynamic == 10
    assert world.goal_range == 7
    assert config.population.size == 4
    assert_paper_training_parameters(config)
    assert config.run.algorithm == "mapper"
    assert config.env.observation.trajectory and config.env.guidance.enabled
    assert config.run.max_wall_time_s == 1800
    assert config.population.interaction == "shared"  # the paper's population


def test_stage2_is_the_papers_second_stage() -> None:
    config = load("stage2")
    assert len(config.curriculum) == 1
    world = config.stage_env(0).world
    assert (world.map, world.num_agents, world.num_dynamic, world.goal_range) == ("32_32", 20, 30, None)
    assert_paper_training_parameters(config)
    assert config.population.interaction == "shared"
    # --init-from a stage-1 policy: the authors' code's value weight (0.5 collapsed it, docs/experiments/stage2/)
    assert config.a2c.value_coef == 0.001


def test_curriculum_runs_stage1_then_stage2_and_moves_on() -> None:
    config = load("curriculum")
    assert [stage.name for stage in config.curriculum] == ["stage1", "stage2"]
    first, second = config.stage_env(0).world, config.stage_env(1).world
    assert (first.map, first.num_agents, first.num_dynamic, first.goal_range) == ("20_20", 4, 10, 7)
    assert (second.map, second.num_agents, second.num_dynamic, second.goal_range) == ("32_32", 20, 30, None)
    stage = config.curriculum[0]
    assert stage.generations is not None or stage.success_threshold is not None
    assert config.population.size == 4
    assert_paper_training_parameters(config)
    assert config.population.interaction == "shared"


def test_algorithm1_is_stage1_with_monte_carlo_returns_and_the_discounted_fitness() -> None:
    algorithm1, stage1 = load("algorithm1"), load("stage1")
    assert set(differences(algorithm1, stage1)) == {"a2c.returns", "evolution.fitness"}
    assert algorithm1.a2c.returns == "monte_carlo" and algorithm1.evolution.fitness == "discounted_return"
    # one network per agent: as many members as agents in a world, every world shared by all of them
    assert algorithm1.population.interaction == "shared"
    assert algorithm1.population.size == algorithm1.stage_env(0).world.num_agents == 4


def test_cluster_is_the_curriculum_with_a_larger_population() -> None:
    cluster, curriculum = load("cluster"), load("curriculum")
    assert cluster.population.size == 64
    # The paper's scheme at 64 members: worlds of 4 or 20 agents draw their members (population/slots.py).
    assert cluster.population.interaction == curriculum.population.interaction == "shared"
    assert set(differences(cluster, curriculum)) == {"population.size"}


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("ablation_no_traj", {"env.observation.trajectory": False}),
        ("ablation_no_guid", {"env.guidance.enabled": False}),
        ("primal_star", {"run.algorithm": "a3c", "a2c.lr": 5e-5, "env.guidance.enabled": False}),
    ],
)
def test_ablations_and_baseline_are_stage1_otherwise(name: str, expected: dict[str, Any]) -> None:
    config, stage1 = load(name), load("stage1")
    values = flat(config.model_dump())
    for key, value in expected.items():
        assert values[key] == value, key
    allowed = set(expected)
    if name == "primal_star":  # one shared network with asynchronous workers instead of a population
        allowed |= {"population.size", "population.num_rollout_workers", "population.interaction"}
        assert config.population.num_rollout_workers >= 2
    assert differences(config, stage1) <= allowed, differences(config, stage1) - allowed


@pytest.mark.parametrize(
    ("name", "stage1_name", "expected"),
    [
        ("ablation_no_traj_stage2", "ablation_no_traj", {"curriculum.0.world.goal_range": 15}),
        ("ablation_no_guid_stage2", "ablation_no_guid", {"curriculum.0.world.goal_range": 15}),
        ("primal_star_stage2", "primal_star", {"curriculum.0.world.num_agents": 4, "a2c.lr": 5e-5}),
    ],
)
def test_stage2_of_the_ablations_and_baseline_is_the_papers(name: str, stage1_name: str,
                                                             expected: dict[str, Any]) -> None:
    """The paper's stage 2: 32x32, 30 dynamic obstacles; the ablations limit goals to 15 cells, PRIMAL* keeps
    the stage-1 agent count and learning rate. Otherwise the variant's stage 1 on the stage-2 map (the layout
    the stage-1 weights expect, for --init-from)."""
    config, stage1, stage2 = load(name), load(stage1_name), load("stage2")
    values = flat(config.model_dump())
    for key, value in expected.items():
        assert values[key] == value, key
    world = config.stage_env(0).world
    assert (world.map, world.num_dynamic) == ("32_32", 30)
    assert len(config.curriculum) == 1
    if name != "primal_star_stage2":
        assert world.num_agents == 20 and world.goal_range == 15
        assert_paper_training_parameters(config)
    else:
        assert world.goal_range is None and config.run.algorithm == "a3c"
    # The network's inputs match the stage-1 run the weights come from.
    assert config.env.observation == stage1.env.observation
    assert config.env.guidance == stage1.env.guidance
    assert config.model == stage1.model
    outside = {key for key in differences(config, stage2) if not key.startswith("curriculum.0.world.")}
    assert outside <= {"env.observation.trajectory", "env.guidance.enabled", "a2c.lr", "run.algorithm",
                       "population.size", "population.num_rollout_workers", "population.interaction"}, outside
    assert config.a2c.value_coef == stage2.a2c.value_coef == 0.001


if __name__ == "__main__":
    import sys

    if sys.argv[1:] != ["--pin"]:
        raise SystemExit("usage: python tests/system/test_jobs.py --pin   (rewrites tests/data/presets_resolved.json)")
    trees = {path.stem: load_config(path).model_dump(mode="json") for path in PRESETS}
    lines = ",\n".join(f"{json.dumps(name)}: {json.dumps(tree, sort_keys=True, separators=(',', ':'))}"
                       for name, tree in trees.items())
    RESOLVED.write_text("{\n" + lines + "\n}\n")
