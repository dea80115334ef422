"""Shipped policies end to end, on one real smoke run: `mapper-pbt policy export` into a policies directory,
the README's example, `eval --method NAME` (sampled by default, `--greedy`), `render --policy NAME`, the
Table I report on those rows, `train --init-from`, the run budget in the manifest, and `--resume` of a run
directory copied to another place.

The policies directory is a temporary one (MAPPER_PBT_POLICIES), so the checkout's `policies/` is never
written; the smoke policy is exported as `mapper` only there.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from runs import TINY

from mapper_pbt import cli, results
from mapper_pbt.analysis import frames as report
from mapper_pbt.learning import checkpoint, policies
from mapper_pbt.learning.model import ActorCritic
from mapper_pbt.learning.policy_io import load_checkpoint, weights_digest

pytestmark = pytest.mark.ray

ROOT = Path(__file__).resolve().parents[2]
SMOKE = ROOT / "jobs" / "smoke.yaml"
SUITE = """
name: tiny
seed: 0
episodes_per_chunk: 2
observation: {view_radius: 7}
settings:   # a Table I row's map, agents and obstacles (short episodes), and a small one
  - {name: 20x20_a15_d10, map: "20_20", num_agents: 15, num_dynamic: 10, goal_range: null, episodes: 2,
     time_limit: 24}
  - {name: small, map: "20_20", num_agents: 4, num_dynamic: 2, goal_range: 5, episodes: 3, time_limit: 24}
"""


def environ(**extra: str) -> dict[str, str]:
    env = dict(os.environ, RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER="0", OMP_NUM_THREADS="1", **extra)
    env.pop("RAY_ADDRESS", None)
    return env


def mapper_pbt(*args: object, timeout: float = 300, **extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mapper_pbt.cli", *map(str, args)], cwd=ROOT,
                          env=environ(**extra), capture_output=True, text=True, timeout=timeout)


def sets(overrides: list[str]) -> list[str]:
    return [item for value in overrides for item in ("--set", value)]


def manifest_of(run_dir: Path) -> dict:
    row = results.read(run_dir, "run").iloc[0]
    def parsed(value):
        return json.loads(value) if isinstance(value, str) else None

    return {"status": row["status"], "init_from": parsed(row["init_from_json"]), "budget": parsed(row["budget_json"])}


@pytest.fixture(scope="module")
def shipped(tmp_path_factory, smoke_run):
    """The finished smoke run (conftest.smoke_run: TINY, run id `smoke`), exported as the policy `mapper` into
    a temporary policies directory."""
    base = tmp_path_factory.mktemp("policies")
    root = base / "policies"
    exported = mapper_pbt("policy", "export", smoke_run.run_dir, "--name", "mapper", "--to", root, timeout=120)
    assert exported.returncode == 0, exported.stderr
    return base, smoke_run.run_dir, root


@pytest.fixture
def policies_env(shipped, monkeypatch):
    base, run_dir, root = shipped
    monkeypatch.setenv("MAPPER_PBT_POLICIES", str(root))
    return base, run_dir, root


# ---------------------------------------------------------------------- export and the registry
def test_export_writes_weights_only_and_a_manifest_of_how_it_was_trained(shipped):
    _, run_dir, root = shipped
    directory = root / "mapper"
    assert sorted(p.name for p in directory.iterdir()) == ["manifest.json", "weights.pt"]
    assert sum(p.stat().st_size for p in directory.iterdir()) < 5e6  # a few MB for all four
    state = torch.load(directory / "weights.pt", map_location="cpu", weights_only=True)
    manifest = json.loads((directory / "manifest.json").read_text())
    config = load_checkpoint(run_dir).config
    model = ActorCritic(config.model, tuple(manifest["image_shape"]), 3, 9)
    model.load_state_dict(state)  # a plain state dict: nothing but tensors
    best = load_checkpoint(run_dir)  # the best member of the latest complete generation
    assert (manifest["generation"], manifest["member_id"]) == (1, best.member_id) == (best.generation, best.member_id)
    for name, value in best.weights.items():
        np.testing.assert_array_equal(state[name].numpy(), value)
    # The weights' digest (in every eval row) is the same for the policy and the checkpoint it came from, and
    # changes with any parameter.
    digest = weights_digest(policies.load_policy_checkpoint(directory).weights)
    assert digest == weights_digest(best.weights)
    changed = dict(best.weights)
    first = sorted(changed)[0]
    changed[first] = np.nextafter(changed[first], np.inf)
    assert weights_digest(changed) != digest
    assert manifest["config"]["run"]["seed"] == manifest["seed"] == config.run.seed
    assert manifest["member_seed"] is not None and manifest["method"] == "MAPPER"
    assert manifest["git_revision"] == results.read(run_dir, "run")["git_revision"].iloc[0]
    assert manifest["member_agent_steps"] > 0 and manifest["agent_steps"] >= manifest["member_agent_steps"]
    assert manifest["generations"] == 2 and manifest["wall_time_s"] > 0
    assert manifest["machine"]["hostname"] and manifest["machine"]["cpu_count"] >= 1
    assert manifest["source"]["run_id"] == "smoke" and manifest["source"]["checkpoint"] == str(best.path)
    listed = mapper_pbt("policy", "list", "--root", root, "--json", timeout=60)
    rows = {row["name"]: row for row in json.loads(listed.stdout)["policies"]}
    assert rows["mapper"]["present"] and not rows["primal-star"]["present"]
    assert [link["run_id"] for link in rows["mapper"]["lineage"]] == ["smoke"]
    assert rows["mapper"]["lineage"][0]["wall_time_s"] == manifest["wall_time_s"]
    assert set(policies.SHIPPED) <= set(rows)
    again = mapper_pbt("policy", "export", run_dir, "--name", "mapper", "--to", root, timeout=60)
    assert again.returncode == 2 and "--force" in again.stderr


def test_an_unknown_or_unexported_name_is_one_line_listing_the_known_ones(policies_env, capsys, tmp_path):
    for args in (["eval", "--suite", "jobs/eval/table1_small.yaml", "--method", "nope", "--workers", "0"],
                 ["render", "--policy", "nope", "--output", str(tmp_path / "x.gif")]):
        assert cli.main(args) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and err.startswith("error: ")
        assert "'nope'" in err and all(name in err for name in policies.SHIPPED)
    assert cli.main(["render", "--policy", "primal-star", "--output", str(tmp_path / "x.gif")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "not exported yet" in err and "policy export" in err


# ---------------------------------------------------------------------- the public API, as the README shows it
def test_the_readme_example_runs_as_written(policies_env):
    _, _, root = policies_env
    readme = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", readme, flags=re.DOTALL)
    snippet = next(b for b in blocks if "load_policy" in b)
    assert len(snippet.strip().splitlines()) <= 6
    check = ("\nassert not env.agents and len(terminations) >= 1\n"
             "assert policy.checkpoint.path.parent.name == 'mapper'\nprint('episode over')\n")
    done = subprocess.run([sys.executable, "-c", snippet + check], cwd=ROOT, capture_output=True, text=True,
                          timeout=300, env=environ(MAPPER_PBT_POLICIES=str(root)))
    assert done.returncode == 0, done.stderr[-3000:]
    assert "episode over" in done.stdout


def test_act_samples_by_default_from_its_seed_and_greedy_is_the_argmax(policies_env):
    policy = policies.load_policy("mapper", seed=1)
    env = policy.parallel_env(map="20_20", num_agents=12, num_dynamic=4, seed=3)
    observations, _ = env.reset()
    first = [policies.load_policy("mapper", seed=1).act(observations) for _ in range(2)]
    assert first[0] == first[1] and set(first[0]) == set(observations)  # same seed, same draws
    draws = [policy.act(observations) for _ in range(20)]
    assert len({tuple(d.values()) for d in draws}) > 1  # sampled: not always the same actions
    greedy = policies.load_policy("mapper", greedy=True)
    images = np.stack([observations[a]["image"] for a in observations])
    vectors = np.stack([observations[a]["vector"] for a in observations])
    probabilities, _ = greedy.policy.probabilities(images, vectors)
    assert list(greedy.act(observations).values()) == probabilities.argmax(axis=1).tolist()
    assert all(0 <= a < 9 for a in first[0].values())


# ---------------------------------------------------------------------- eval, render and the Table I report
_EVALUATED: dict[Path, tuple[list[str], tuple[int, int]]] = {}


def evaluate_tiny(base: Path) -> tuple[list[str], tuple[int, int]]:
    """The tiny suite evaluated into `base/eval/t1`, mapper sampled beside LRA*, then mapper greedy: once per
    module, by whichever test asks first (so each test also runs alone). The eval command and the two exit codes."""
    if base not in _EVALUATED:
        suite = base / "tiny.yaml"
        suite.write_text(SUITE)
        common = ["eval", "--suite", str(suite), "--output", str(base / "eval"), "--run-id", "t1", "--workers", "0"]
        codes = (cli.main([*common, "--method", "mapper", "--method", "lra_star"]),
                 cli.main([*common, "--method", "mapper", "--greedy"]))
        _EVALUATED[base] = (common, codes)
    return _EVALUATED[base]


def test_eval_by_name_samples_by_default_and_greedy_rows_join_them(policies_env, capsys):
    base, _, _ = policies_env
    out = base / "eval"
    common, codes = evaluate_tiny(base)
    assert codes == (0, 0)
    capsys.readouterr()
    assert cli.main([*common, "--method", "mapper", "--greedy"]) == 2  # those rows are there already
    assert "already holds eval rows" in capsys.readouterr().err
    frame = results.read(out / "t1", "eval")
    assert (frame["status"] == "ok").all()
    mapper = frame[frame["method"] == "mapper"]
    assert sorted(mapper["acting"].unique()) == ["greedy", "sampled"]
    assert frame.loc[frame["method"] == "lra_star", "acting"].isna().all()
    assert set(mapper["checkpoint"]) == {str(policies_env[2] / "mapper" / "weights.pt")}
    by = frame.set_index(["method", "acting", "setting", "episode"])["seed"].sort_index()
    lra = frame[frame["method"] == "lra_star"].set_index(["setting", "episode"])["seed"]
    for acting in ("sampled", "greedy"):  # every method meets the same episodes
        assert by.loc[("mapper", acting)].sort_index().equals(lra.sort_index())
    summary = report.eval_summary(frame)
    assert len(summary) == 2 * 3  # (mapper sampled, mapper greedy, lra_star) x 2 settings
    row = summary[(summary["method"] == "mapper") & (summary["acting"] == "sampled")].iloc[0]
    assert row["paper_method"] == "MAPPER"
    assert row["success_low"] <= row["success_rate"] <= row["success_high"]
    assert row["all_success_low"] <= row["all_success"] <= row["all_success_high"]
    details = report.table1_details(summary)
    t1 = details[details["setting"] == "20x20_a15_d10"].set_index(["method", "acting"])
    assert t1.loc[("lra_star", "-"), "paper success"] == "0.996"
    assert t1.loc[("mapper", "greedy"), "paper success"] == "1.000"
    assert {"CSR [95% CI]", "collisions static / agent / dynamic", "makespan", "extra-time ratio"} <= set(details)
    comparison = report.table1_comparison(summary)
    assert {"MAPPER [mapper (sampled)] (ours)", "MAPPER [mapper (greedy)] (ours)", "MAPPER (paper)"} <= set(comparison)


def test_make_results_regenerates_the_markdown_from_packed_rows(policies_env, tmp_path):
    base, _, _ = policies_env
    assert evaluate_tiny(base)[1] == (0, 0)
    packed = tmp_path / "docs" / "results"
    done = mapper_pbt("report", base / "eval" / "t1", "--pack", packed, timeout=120)
    assert done.returncode == 0, done.stderr
    files = sorted(p.relative_to(packed).as_posix() for p in packed.rglob("*.parquet"))
    assert files == ["tiny/eval/setting=20x20_a15_d10/part-packed-000000.parquet",
                     "tiny/eval/setting=small/part-packed-000000.parquet"]
    assert len(results.read(packed / "tiny", "eval")) == len(results.read(base / "eval" / "t1", "eval"))
    markdown = tmp_path / "docs" / "results.md"
    made = mapper_pbt("report", packed, "--output", packed, "--markdown", markdown, timeout=600)
    assert made.returncode == 0, made.stdout + made.stderr
    text = markdown.read_text()
    assert "](results/table1.png)" in text and (packed / "table1.png").is_file()
    assert "Table I in full" in text and "bootstrap" in text and "Wilson" in text
    assert "mapper (sampled)" in text and "mapper (greedy)" in text and "0.996" in text
    assert (packed / "table1.ipynb").is_file()  # executed, with its outputs


def test_render_by_name(policies_env, tmp_path, capsys):
    out = tmp_path / "mapper.gif"
    assert cli.main(["render", "--policy", "mapper", "--map", "20_20", "--agents", "4", "--dynamic", "2",
                     "--steps", "6", "--output", str(out)]) == 0
    assert out.stat().st_size > 0 and "7 frames" in capsys.readouterr().out


# ---------------------------------------------------------------------- train --init-from, budget, resume
def test_the_manifest_records_the_budget(shipped):
    _, run_dir, _ = shipped
    budget = manifest_of(run_dir)["budget"]
    updates = results.read(run_dir, "updates")
    assert budget["agent_steps"] == int(updates.groupby("member_id")["env_steps"].max().sum()) > 0
    assert budget["generations"] == 2 and budget["episodes"] == len(results.read(run_dir, "episodes"))
    assert budget["wall_time_s"] > 0 and len(budget["sessions"]) == 1
    machine = budget["machine"]
    assert machine["hostname"] and machine["cpu_count"] == os.cpu_count() and "cpu_model" in machine
    assert budget["sessions"][0]["status"] == "completed" and budget["sessions"][0]["cluster_cpus"] > 0


def on_head(ray_head) -> tuple[list[str], dict[str, str]]:
    """The arguments and variables that run a train command on the session's local Ray head."""
    return ["--address", ray_head.address], {"RAY_AUTH_MODE": ray_head.env["RAY_AUTH_MODE"]}


def test_init_from_a_shipped_policy_starts_every_member_from_its_weights(policies_env, ray_head):
    base, _, root = policies_env
    source = policies.load_policy_checkpoint(root / "mapper").weights
    # A learning rate of 1e-12 leaves the weights where they started: so they started from the policy's.
    address, head_env = on_head(ray_head)
    done = mapper_pbt("train", SMOKE, "--output", base / "runs", "--run-id", "init", "--quiet",
                      "--init-from", "mapper", *sets(TINY), "--set", "run.max_generations=1",
                      "--set", "a2c.lr=1e-12", *address, MAPPER_PBT_POLICIES=str(root), **head_env)
    assert done.returncode == 0, done.stdout + done.stderr
    run_dir = base / "runs" / "init"
    init = manifest_of(run_dir)["init_from"]
    assert (init["kind"], init["name"], init["spec"]) == ("policy", "mapper", "mapper")
    assert init["source"]["run_id"] == "smoke" and init["source"]["generation"] == 1
    assert init["member_id"] == init["source"]["member_id"] is not None
    # The record keeps what the weights had cost, so a policy trained over several sittings (a shipped policy
    # continued with --init-from it) still says every sitting's budget: its lineage, newest run first.
    first = policies.read_manifest(root / "mapper")
    assert init["budget"] == {key: first[key] for key in ("agent_steps", "generations", "wall_time_s", "machine")}
    assert init["budget"]["agent_steps"] > 0 and init["budget"]["wall_time_s"] > 0
    continued = policies.read_manifest(policies.export(run_dir, "continued", root=base / "more"))
    chain = policies.lineage(continued)
    assert [(link["run_id"], link["kind"]) for link in chain] == [("init", "run"), ("smoke", "policy")]
    assert chain[0]["generations"] == 1 and chain[1]["generations"] == first["generations"] == 2
    assert chain[1]["wall_time_s"] == first["wall_time_s"] and chain[0]["wall_time_s"] > 0
    for member in (0, 1):
        weights = checkpoint.load_member(run_dir, 0, member)["learner"]["model"]
        for name, value in source.items():
            np.testing.assert_allclose(weights[name].numpy(), value, atol=1e-6, err_msg=f"member {member} {name}")


def test_lineage_follows_init_from_through_policies_and_runs_and_says_none_where_an_old_record_is_silent():
    # policy "b" was trained from shipped policy "a", whose run started from run "s1"'s directory (a record
    # written before init_from kept budgets: no "budget" key).
    old_run = {"spec": "/runs/s1", "kind": "run", "name": None, "source": {"run_id": "s1", "init_from": None}}
    a_source = {"run_id": "s2", "init_from": old_run}
    from_a = {"spec": "a", "kind": "policy", "name": "a", "source": a_source,
              "budget": {"agent_steps": 100, "generations": 3, "wall_time_s": 60.0, "machine": {"cpu_count": 2}}}
    b = {"agent_steps": 40, "generations": 2, "wall_time_s": 30.0, "machine": {"cpu_count": 16},
         "source": {"run_id": "s2-more", "init_from": from_a}}
    chain = policies.lineage(b)
    assert [(c["run_id"], c["kind"], c["wall_time_s"]) for c in chain] == [
        ("s2-more", "run", 30.0), ("s2", "policy", 60.0), ("s1", "run", None)]
    assert chain[1]["machine"] == {"cpu_count": 2} and chain[2]["agent_steps"] is None


def test_init_from_a_run_with_another_network_is_one_line_naming_both(shipped, tmp_path):
    _, run_dir, _ = shipped
    done = mapper_pbt("train", SMOKE, "--output", tmp_path, "--run-id", "x", "--init-from", run_dir,
                      *sets(TINY), "--set", "env.observation.view_radius=5", timeout=120)
    assert done.returncode == 2
    err = done.stderr.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: --init-from")
    assert "image 3x15x15" in err and "image 3x11x11" in err and "network shapes differ" in err
    assert not (tmp_path / "x").exists()  # refused before anything is written
    both = mapper_pbt("train", SMOKE, "--output", tmp_path, "--resume", "x", "--init-from", run_dir, timeout=120)
    assert both.returncode == 2 and "--init-from" in both.stderr and "--resume" in both.stderr


def test_resume_continues_a_run_directory_copied_to_another_place(shipped, ray_head, tmp_path):
    _, source, _ = shipped
    elsewhere = tmp_path / "another" / "machine"
    shutil.copytree(source, elsewhere / "smoke")  # e.g. a run committed to the repository and checked out
    before = results.read(source, "episodes")
    address, head_env = on_head(ray_head)
    done = mapper_pbt("train", SMOKE, "--output", elsewhere, "--resume", "smoke", "--quiet", *sets(TINY),
                      "--set", "run.max_generations=3", *address, **head_env)
    assert done.returncode == 0, done.stdout + done.stderr
    run_dir = elsewhere / "smoke"
    episodes = results.read(run_dir, "episodes")
    assert not episodes.duplicated(["member_id", "episode"]).any()
    assert sorted(episodes["generation"].unique()) == [0, 1, 2]
    kept = episodes[episodes["generation"] <= 1].reset_index(drop=True)
    assert kept.equals(before.reset_index(drop=True))  # the copied rows, once each
    selection = results.read(run_dir, "selection")
    assert sorted(zip(selection.generation, selection.member_id, strict=True)) == [(g, m) for g in range(3)
                                                                                 for m in (0, 1)]
    assert checkpoint.latest_complete(run_dir) == 2
    manifest = manifest_of(run_dir)
    assert manifest["status"] == "completed"
    budget = manifest["budget"]
    assert budget["generations"] == 3 and len(budget["sessions"]) == 2 and budget["sessions"][1]["resumed"]
    assert budget["agent_steps"] > manifest_of(source)["budget"]["agent_steps"]


def test_the_shipped_mapper_general_is_mappers_first_policy_with_carrot_guidance_and_masked_moves():
    # What docs/experiments/general/README.md says it is: the policy weights of mapper's first stage-2 sitting (only
    # the value head was trained on them), acting with the authors' code's carrot guidance and with blocked
    # moves masked. `mapper` has since trained a second sitting from those same weights.
    repo = Path(__file__).resolve().parents[2] / "policies"
    general = policies.load_policy_checkpoint(repo / "mapper-general")
    paper = policies.load_policy_checkpoint(repo / "mapper")
    assert general.config.env.guidance.mode == "carrot" and general.config.model.mask_blocked_moves
    assert paper.config.env.guidance.mode == "waypoints" and not paper.config.model.mask_blocked_moves
    manifest = policies.read_manifest(repo / "mapper-general")
    assert manifest["method"] == "MAPPER-general" and manifest["source"]["init_from"]["name"] == "mapper"
    first = manifest["source"]["init_from"]["source"]  # the mapper it started from: its first sitting's export
    assert (first["run_id"], first["generation"]) == ("mapper-s2", 52)
    sittings = [m["run_id"] for m in policies.lineage(policies.read_manifest(repo / "mapper"))]
    assert sittings[:2] == ["mapper-s2-from-2663c83c", "mapper-s2"]  # the same first sitting, then one more
    differ = {k for k in paper.weights if not np.array_equal(paper.weights[k], general.weights[k])}
    assert any(not k.startswith("value_head.") for k in differ)  # so they are no longer mapper's weights


def test_training_env_plays_a_policy_in_another_world_and_keeps_how_it_sees():
    # A policy trained on maps drawn from a pool: one map given replaces the pool; the observation, guidance
    # and reward stay the policy's own unless replaced, and a bad field is one line naming it.
    import dataclasses

    from mapper_pbt.errors import ConfigError
    from mapper_pbt.learning.policy_io import training_env

    general = load_checkpoint(ROOT / "policies" / "mapper-general")
    world = general.config.env.world.model_copy(update={"map_pool": ("20_20", "32_32"), "map_draw": "per_episode"})
    pooled = dataclasses.replace(general, config=general.config.model_copy(update={
        "env": general.config.env.model_copy(update={"world": world})}))
    trained = training_env(pooled)
    assert trained.world.map_pool == ("20_20", "32_32") and trained.guidance.mode == "carrot"
    env = training_env(pooled, world={"map": "20_20", "num_agents": 6})
    assert (env.world.map, env.world.map_pool, env.world.map_draw, env.world.num_agents) == (
        "20_20", None, "per_world", 6)
    assert env.world.num_dynamic == trained.world.num_dynamic
    assert (env.observation, env.guidance, env.reward) == (trained.observation, trained.guidance, trained.reward)
    crowd = training_env(pooled, world={"num_agents": 3})
    assert crowd.world.map_pool == trained.world.map_pool and crowd.world.num_agents == 3
    near = training_env(pooled, guidance={"carrot_lookahead": 1})
    assert near.guidance.carrot_lookahead == 1 and near.guidance.mode == "carrot" and near.world == trained.world
    with pytest.raises(ConfigError, match=r"probe.*num_agents"):
        training_env(pooled, world={"map": "20_20", "num_agents": 0}, where="probe")
