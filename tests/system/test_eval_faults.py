"""Evaluation under real faults (issue 28): an eval worker SIGKILLed mid-chunk (Ray retries the chunk), and
the eval driver SIGKILLed (with its embedded Ray) after its first rows were flushed, then ``eval --resume``:
every episode once, with the metrics of an uninterrupted evaluation (timing columns aside)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from faults import children, title
from runs import ray_env
from test_faults import kill_tree

from mapper_pbt import cli
from mapper_pbt.results import tables as results

pytestmark = [pytest.mark.ray, pytest.mark.subprocess]

ROOT = Path(__file__).resolve().parents[2]
KEY = ["method", "setting", "episode"]
# lra_star (no torch, no weights) on small worlds: many chunks of a few episodes each.
SUITE = """
name: faults
seed: 5
episodes_per_chunk: 3
observation: {view_radius: 7}
settings:
  - {name: a, map: "20_20", num_agents: 6, num_dynamic: 4, goal_range: 6, episodes: %d, time_limit: 40}
  - {name: b, map: "20_20", num_agents: 10, num_dynamic: 6, goal_range: null, episodes: %d, time_limit: 60}
"""


def eval_command(suite, out, run_id, *extra):
    return [sys.executable, "-m", "mapper_pbt.cli", "eval", "--suite", str(suite), "--method", "lra_star",
            "--output", str(out), "--run-id", run_id, "--flush-s", "0", *extra]


def measured(frame):
    frame = frame.sort_values(KEY).reset_index(drop=True)
    return frame[[c for c in frame.columns if c not in ("run_id", "step_time_ms")]]


def assert_same_eval(whole, candidate):
    assert not candidate.duplicated(KEY).any()
    assert (candidate["status"] == "ok").all(), candidate[candidate["status"] != "ok"]["error"].tolist()
    assert measured(candidate).equals(measured(whole))


def test_an_eval_worker_killed_mid_chunk_and_a_killed_eval_driver_resumed_end_as_one_uninterrupted_eval(tmp_path):
    suite = tmp_path / "suite.yaml"
    suite.write_text(SUITE % (30, 30))
    out = tmp_path / "out"
    assert cli.main(["eval", "--suite", str(suite), "--method", "lra_star", "--output", str(out),
                     "--run-id", "whole", "--workers", "0"]) == 0  # the oracle, in this process
    whole = results.read(out / "whole", "eval")
    assert len(whole) == 60

    # 1. One worker (embedded Ray, --workers 1): its process SIGKILLed while it plays a chunk.
    with open(tmp_path / "worker.err", "w+") as err:
        driver = subprocess.Popen(eval_command(suite, out, "worker", "--workers", "1"), env=ray_env(),
                                  stdout=subprocess.PIPE, stderr=err, text=True)
        killed = None
        try:
            deadline = time.monotonic() + 240
            while killed is None and driver.poll() is None and time.monotonic() < deadline:
                busy = [p for p in children(driver.pid) if title(p).startswith("ray::run_chunk")]
                if busy:
                    time.sleep(0.3)  # into the chunk
                    os.kill(busy[0], signal.SIGKILL)
                    killed = busy[0]
                time.sleep(0.05)
            assert killed is not None, "no eval worker seen playing a chunk"
            driver.wait(timeout=400)
        finally:
            if driver.poll() is None:
                kill_tree(driver.pid)
        err.seek(0)
        assert driver.returncode == 0, err.read()[-3000:]
    assert_same_eval(whole, results.read(out / "worker", "eval"))

    # 2. The eval driver SIGKILLed (its embedded Ray with it) once its first rows are on disk (--flush-s 0:
    # rows are written after every chunk), then --resume.
    with open(tmp_path / "driver.err", "w+") as err:
        command = eval_command(suite, out, "driver", "--workers", "1")
        driver = subprocess.Popen(command, env=ray_env(),
                                  stdout=subprocess.PIPE, stderr=err, text=True)
        try:
            deadline = time.monotonic() + 300
            while driver.poll() is None and time.monotonic() < deadline:
                if list((out / "driver" / "eval").rglob("*.parquet")):
                    break
                time.sleep(0.1)
            assert driver.poll() is None, "the eval ended before it was killed: make the suite larger"
            kill_tree(driver.pid)
            driver.wait(timeout=30)
        finally:
            if driver.poll() is None:
                kill_tree(driver.pid)
    first = results.read(out / "driver", "eval")
    assert 0 < len(first) < 60 and not first.duplicated(KEY).any()
    resumed = subprocess.run(eval_command(suite, out, "driver", "--workers", "0", "--resume"), env=ray_env(),
                             capture_output=True, text=True, timeout=400)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert f"resuming driver: {len(first)} of the plan's 60 episodes are there already" in resumed.stdout
    assert_same_eval(whole, results.read(out / "driver", "eval"))


@pytest.mark.parametrize("value", ["-1", "nan", "inf"])
def test_a_bad_flush_interval_is_one_line_naming_it(tmp_path, capsys, value):
    suite = tmp_path / "suite.yaml"
    suite.write_text(SUITE % (1, 1))
    code = cli.main(["eval", "--suite", str(suite), "--method", "lra_star", "--output", str(tmp_path / "out"),
                     "--flush-s", value, "--workers", "0"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith(f"error: --flush-s {float(value):g}: expected a number of seconds >= 0"), err
    assert not (tmp_path / "out").exists()
