"""The short chaos runs (tests/chaos.py): a loopback cluster of a head and two worker nodes, moto behind a TCP
relay, the smoke population trained once without faults and once under a few faults in combination (a member
killed busy and idle, the object store away, a node frozen, the driver killed; and on local disk the disk kept
full), the harness resuming the driver as needed: the same rows as the control, nothing left running. Every
kind, a worker node killed and the coordinator killed included, is in the long storms the harness runs
(ARCHITECTURE, "Faults and guarantees"). Nothing is skipped: a server that does not start fails."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.ray, pytest.mark.subprocess]

HARNESS = Path(__file__).resolve().parents[1] / "chaos.py"
SHORT_KINDS = "member_busy,member_idle,store_outage,node_freeze,driver_kill"


def test_a_short_storm_of_faults_in_combination_ends_with_the_rows_of_the_run_without_faults(tmp_path):
    """Five faults of five kinds in one 10-generation run: a member killed busy and idle, the object store away,
    a worker node frozen, the driver killed and resumed. The kinds that cost a minute each (a worker node
    killed and started again, the coordinator killed) are in the long storms (ARCHITECTURE, "Faults and
    guarantees") and in their own tests (tests/system/test_cluster_storage.py, tests/system/test_faults.py),
    so that this one stays within the issue's 3 minutes."""
    from runs import ray_env

    done = subprocess.run([sys.executable, str(HARNESS), "--seed", "3", "--faults", "5", "--generations", "10",
                           "--kinds", SHORT_KINDS, "--max-outage", "6", "--max-down", "7", "--work", str(tmp_path)],
                          env=ray_env(), capture_output=True, text=True, timeout=1500)
    out = done.stdout
    summary = [line for line in out.splitlines() if line.startswith("chaos seed 3:")]
    assert len(summary) == 1, out[-4000:] + done.stderr[-4000:]
    found = re.search(r"faults injected (\d) of 5, survived (\d), rows lost 0, rows doubled 0, rows extra 0, "
                      r"rows differing 0, processes left 0$", summary[0])
    assert found, out[-4000:]
    injected, survived = int(found[1]), int(found[2])
    # every fault that found its target was survived with the control's rows; a fault whose moment never came
    # (the run was faster than the schedule) is reported as not injected and costs coverage, not correctness
    assert survived == injected >= 4, out[-4000:]
    kinds = {line.split()[4] for line in out.splitlines() if line.startswith("fault ") and " injected:" in line
             and "NOT injected" not in line}
    assert len(kinds) == injected and kinds <= set(SHORT_KINDS.split(",")), out
    assert "driver_kill" in kinds, out  # the driver's kill always finds its target: resume is exercised


def test_a_storm_on_local_disk_with_the_disk_filled_ends_with_the_rows_of_the_run_without_faults(tmp_path):
    """--output local (both runs on a tmpfs the harness mounts): the disk kept full until the run stops on its
    one-line error (exit 2, not a completed run: a fill that came after the last write is reported as not
    injected), then freed and the run resumed by the harness, and a member killed busy. (The driver's kill is
    the short storm's above.)"""
    from runs import ray_env

    done = subprocess.run([sys.executable, str(HARNESS), "--seed", "3", "--output", "local", "--kinds",
                           "disk_full,member_busy", "--faults", "2", "--generations", "8",
                           "--work", str(tmp_path)], env=ray_env(), capture_output=True, text=True, timeout=1500)
    out = done.stdout
    found = re.search(r"^chaos seed 3: faults injected (\d) of 2, survived (\d), rows lost 0, rows doubled 0, "
                      r"rows extra 0, rows differing 0, processes left 0$", out, re.M)
    assert found and found[1] == found[2], out[-4000:] + done.stderr[-4000:]
    # the disk fault always finds its target; a busy member may not (the run was faster)
    full = [line for line in out.splitlines() if " disk_full " in line]
    assert len(full) == 1 and re.search(r"injected: local disk kept full \(\d+ MiB ballast\), the driver exited 2 "
                                        r"after [\d.]+ s, space freed$", full[0]), out
    stopped = (tmp_path.glob("chaos-3-*/chaos.stderr.log"))
    errors = [line for log in stopped for line in log.read_text().splitlines() if line.startswith("error:")]
    assert any("No space left on device" in line and "--resume chaos" in line for line in errors), errors


def test_the_harness_refuses_a_fault_kind_its_output_cannot_have():
    for output, kind in (("s3", "disk_full"), ("local", "store_outage"), ("s3", "nonsense")):
        done = subprocess.run([sys.executable, str(HARNESS), "--output", output, "--kinds", kind], text=True,
                              capture_output=True, timeout=60)
        assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
        assert f"--kinds = '{kind}': expected a comma-separated subset of" in done.stderr.strip().splitlines()[-1]
    done = subprocess.run([sys.executable, str(HARNESS), "--max-down", "3"], text=True, capture_output=True, timeout=60)
    assert done.returncode == 2 and done.stderr.strip().splitlines()[-1].endswith(
        "--max-down = 3: expected 5 to 600 seconds"), done.stderr


def test_a_coordinator_killed_by_rays_memory_monitor_is_the_one_line_error_with_the_resume_command(monkeypatch):
    """Seen in the chaos runs on a machine short of memory: Ray's memory monitor killed the coordinator, and
    the driver died with OutOfMemoryError's traceback (exit 1) instead of the coordinator's one-line error."""
    import ray
    from ray.exceptions import OutOfMemoryError

    from mapper_pbt.population import remote

    def oom(ref):
        raise OutOfMemoryError("Task was killed due to the node running low on memory.\nMemory on the node ...")

    monkeypatch.setattr(ray, "get", oom)
    with pytest.raises(remote.ActorDied, match=r"^the coordinator actor died \(OutOfMemoryError: Task was killed "
                                               r"due to the node running low on memory\.\)$"):
        remote.RayJob._result(object())
