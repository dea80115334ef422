"""The experiment scripts in jobs/experiments/ as they are run (bash, the real CLI, an embedded Ray): the evaluation
steps of paper_policies.sh start an evaluation, and started again they play only what is missing."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from mapper_pbt import results

pytestmark = [pytest.mark.ray, pytest.mark.subprocess]

ROOT = Path(__file__).resolve().parent.parent


def paper_policies(out: Path, *steps: str, **env: str) -> subprocess.CompletedProcess:
    variables = dict(os.environ, MAPPER_PBT=f"{sys.executable} -m mapper_pbt.cli", PYTHON=sys.executable, **env)
    variables.pop("RAY_ADDRESS", None)
    return subprocess.run(["bash", str(ROOT / "jobs" / "experiments" / "paper_policies.sh"), str(out), *steps],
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
