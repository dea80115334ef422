"""Every trained variant of the paper goes through the real train and eval commands: MAPPER w/o traj,
MAPPER w/o guid and PRIMAL* (A3C), each trained for a moment from its jobs/ config (the real CLI, on Ray), then
evaluated beside LRA* on the first setting of the small Table I suite (one episode, with a short time limit;
the eval command runs in this process, with --workers 0). One test per variant, so one failure hides no other."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from mapper_pbt import results
from mapper_pbt.cli import main as cli_main

ROOT = Path(__file__).resolve().parents[2]
TINY = ["--set", "evolution.interval_episodes=2", "--set", "run.max_generations=1", "--set",
        "env.world.time_limit=12", "--set", "a2c.n_steps=4", "--set", "population.worlds_per_worker=1",
        "--set", "run.max_wall_time_s=120"]
VARIANTS = {
    "no_traj": ("jobs/ablation_no_traj.yaml", ["--set", "population.size=2", "--set", "population.member_cpus=0.5"]),
    "no_guid": ("jobs/ablation_no_guid.yaml", ["--set", "population.size=2", "--set", "population.member_cpus=0.5"]),
    "primal": ("jobs/primal_star.yaml", ["--set", "population.num_rollout_workers=1",
                                         "--set", "population.worker_cpus=0.5"]),
}


def cli(*args: object, timeout: float = 300, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mapper_pbt.cli", *map(str, args)], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout, env=env)


@pytest.mark.ray
@pytest.mark.subprocess
@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_the_variant_trains_and_runs_through_eval(name, tmp_path, capsys, ray_head):
    config, extra = VARIANTS[name]
    # Trained on the session's local Ray head (conftest.ray_head) rather than an embedded Ray of its own.
    out = cli("train", config, *TINY, *extra, "--output", tmp_path, "--run-id", name, "--quiet",
              "--address", ray_head.address, env=ray_head.env)
    assert out.returncode == 0, f"{name}: {out.stderr[-2000:]}"
    assert len(results.read(tmp_path / name, "episodes")) >= 1
    suite = yaml.safe_load((ROOT / "jobs/eval/table1_small.yaml").read_text())
    suite["settings"] = [{**suite["settings"][0], "time_limit": 24}]
    suite_path = tmp_path / "suite.yaml"
    suite_path.write_text(yaml.safe_dump(suite))
    code = cli_main(["eval", "--suite", str(suite_path), f"--method={name}={tmp_path / name}", "--method=lra_star",
                     "--output", str(tmp_path), "--run-id", "ev", "--workers", "0"])
    assert code == 0, capsys.readouterr().err[-2000:]
    rows = results.read(tmp_path / "ev", "eval")
    assert sorted(rows["method"].unique()) == sorted([name, "lra_star"])
    assert (rows["status"] == "ok").all(), rows[["method", "status", "error"]]
    assert set(rows["setting"]) == {suite["settings"][0]["name"]}
