"""The experiment run scripts in docs/experiments/<name>/ as they are run (bash, the real CLI, an embedded Ray): the
evaluation steps of paper_policies.sh start an evaluation, and started again they play only what is missing; its
more-<policy> step trains a shipped policy one more sitting (bounded by wall time or by agent-steps) and exports it
over itself, with both sittings' budgets."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from runs import TINY

from mapper_pbt import results
from mapper_pbt.learning import policies

pytestmark = [pytest.mark.ray, pytest.mark.subprocess]

ROOT = Path(__file__).resolve().parents[2]


def paper_policies(out: Path, *steps: str, **env: str) -> subprocess.CompletedProcess:
    variables = dict(os.environ, MAPPER_PBT=f"{sys.executable} -m mapper_pbt.cli", PYTHON=sys.executable, **env)
    variables.pop("RAY_ADDRESS", None)
    return subprocess.run(["bash", str(ROOT / "docs" / "experiments" / "paper_policies" / "run.sh"), str(out), *steps],
                          cwd=ROOT, env=variables, capture_output=True, text=True, timeout=600)


def test_paper_policies_evaluation_steps_resume_where_they_stopped(tmp_path):
    first = paper_policies(tmp_path, "goal-range", METHODS="lra_star", EPISODES="1")
    assert first.returncode == 0, first.stdout + first.stderr
    run_dir = tmp_path / "goal-range-sampled"
    rows = results.read(run_dir, "eval")
    assert len(rows) == 12 and set(rows["method"]) == {"lra_star"} and (rows["status"] == "ok").all()
    assert not (tmp_path / "goal-range-greedy").exists()  # no learned method asked for: no greedy run
    # Started again with more episodes per setting: the first sitting's rows stay, only the new ones are played.
    again = paper_policies(tmp_path, "goal-range", METHODS="lra_star", EPISODES="2")
    assert again.returncode == 0, again.stdout + again.stderr
    log = (tmp_path / "goal-range-sampled.log").read_text()
    assert "resuming goal-range-sampled: 12 of the plan's 24 episodes are there already" in log
    both = results.read(run_dir, "eval")
    assert sorted(both["episode"].value_counts()) == [12, 12]
    kept = both[both["episode"] == 0].reset_index(drop=True)
    assert kept.equals(rows.reset_index(drop=True))


def test_paper_policies_more_continues_a_shipped_policy_and_its_manifest_keeps_both_sittings(tmp_path, smoke_run):
    # The smoke run's policy stands in for the shipped `mapper`, in a policies directory of the test's own.
    root = tmp_path / "policies"
    exported = subprocess.run([sys.executable, "-m", "mapper_pbt.cli", "policy", "export", str(smoke_run.run_dir),
                               "--name", "mapper", "--to", str(root)], capture_output=True, text=True, timeout=120)
    assert exported.returncode == 0, exported.stderr
    first = json.loads((root / "mapper" / "manifest.json").read_text())
    tiny = ["curriculum.0.world.map=20_20", "curriculum.0.world.num_agents=2", "curriculum.0.world.num_dynamic=2",
            "curriculum.0.world.goal_range=5", *[s for s in TINY if not s.startswith("run.")]]
    # MORE_STEPS bounds the sitting by agent-steps (one is reached by the first generation) instead of MORE_S.
    done = paper_policies(tmp_path / "runs", "more-mapper", MAPPER_PBT_POLICIES=str(root), TRAIN_SETS=" ".join(tiny),
                          MORE_STEPS="1")
    assert done.returncode == 0, done.stdout + done.stderr
    run_id = f"mapper-s2-from-{first['weights_sha256'][:8]}"  # named after the weights it started from
    assert (tmp_path / "runs" / run_id / "run").is_dir()
    after = policies.read_manifest(root / "mapper")  # exported over the policy
    assert after["weights_sha256"] != first["weights_sha256"] and after["source"]["run_id"] == run_id
    assert after["source"]["init_from"]["name"] == "mapper"
    assert after["config"]["a2c"]["value_coef"] == 0.001  # jobs/stage2.yaml, the preset of mapper's stage 2
    assert after["seed"] == 1  # seeded by the sittings before it (one), so its worlds are not the first's
    assert after["config"]["run"]["max_agent_steps"] == 1 and after["config"]["run"]["max_wall_time_s"] is None
    assert after["generations"] == 1  # stopped by the agent-steps bound, after the generation that reached it
    chain = policies.lineage(after)
    assert [link["run_id"] for link in chain] == [run_id, "smoke"]
    assert chain[1]["wall_time_s"] == first["wall_time_s"] and chain[1]["generations"] == first["generations"]


def test_code_recipe_trains_an_arm_to_its_budget_and_started_again_skips_it(tmp_path):
    """docs/experiments/code_recipe/run.sh (through common.sh's budget_run, as recipe.sh and fig3.sh): one arm, a
    budget the first generation reaches, the arm's overrides in the run's config; a second start skips it."""
    env = dict(os.environ, MAPPER_PBT=f"{sys.executable} -m mapper_pbt.cli", PYTHON=sys.executable,
               ONLY="^code-mask-s0$", EXTRA="--set evolution.interval_episodes=2 --set population.worlds_per_worker=1 "
               "--set env.world.time_limit=16")
    env.pop("RAY_ADDRESS", None)
    command = ["bash", str(ROOT / "docs" / "experiments" / "code_recipe" / "run.sh"), str(tmp_path), "1"]
    first = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stdout + first.stderr
    manifest = results.read(tmp_path / "code-mask-s0", "run")
    assert manifest.status.iloc[0] == "completed", (tmp_path / "code-mask-s0.log").read_text()[-2000:]
    config = json.loads(manifest.config_json.iloc[0])
    assert config["model"]["mask_blocked_moves"] is True and config["env"]["reward"]["preset"] == "code"
    assert config["run"]["max_agent_steps"] == 1 and config["run"]["seed"] == 0
    assert set(results.read(tmp_path / "code-mask-s0", "selection").generation) == {0}
    again = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and "skip code-mask-s0 (completed)" in again.stdout, again.stdout + again.stderr
