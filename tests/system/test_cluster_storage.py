"""A run as a user's cluster has it: several Ray nodes (each its own `ray start`, its own temporary
directory, no shared disk), results and checkpoints on an S3-compatible object store (moto on loopback),
a population larger than one node, the driver killed (SIGKILL) after a generation and the run resumed with
the same command plus --resume, then read back with pandas through results.read."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from servers import end_group, exported, moto_s3, ray_cluster

from mapper_pbt.results import storage
from mapper_pbt.results import tables as results
from mapper_pbt.results.compare import compare_runs

pytestmark = [pytest.mark.ray, pytest.mark.subprocess]

ROOT = Path(__file__).resolve().parents[2]
SMOKE = ROOT / "jobs" / "smoke.yaml"
# 3 members of 0.5 CPU on worker nodes of 1 CPU each: the population does not fit on one node.
MEMBERS = (0, 1, 2)
TINY = ["env.world.time_limit=16", "population.size=3", "population.member_cpus=0.5",
        "population.worlds_per_worker=1", "evolution.interval_episodes=2", "a2c.n_steps=8",
        "run.max_generations=3", "run.max_wall_time_s=null", "population.member_timeout_s=120",
        "population.placement_timeout_s=120"]


def sets(overrides):
    return [item for value in overrides for item in ("--set", value)]


@pytest.fixture(scope="module")
def s3():
    with moto_s3() as server, exported(server.env):  # this process reads the run back too
        yield server


@pytest.fixture(scope="module")
def cluster(s3):
    # Every node gets the store's standard variables, as a cluster's nodes get an instance role or a secret.
    with ray_cluster([1, 1], env=dict(os.environ, **s3.env)) as running:
        yield running


def train_command(output, *extra, run_id="spread"):
    return [sys.executable, "-m", "mapper_pbt.cli", "train", str(SMOKE), "--output", output, "--run-id", run_id,
            *sets(TINY), *extra]


@pytest.fixture(scope="module")
def control(cluster, s3, tmp_path_factory):
    """The run that meets no fault, on the module's cluster: what every faulted run here must end with."""
    bucket = s3.make_bucket("control")
    done = subprocess.run(train_command(bucket, run_id="control"), cwd=tmp_path_factory.mktemp("control"),
                          env=dict(cluster.env, RAY_ADDRESS=cluster.address), capture_output=True, text=True,
                          timeout=400)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return f"{bucket}/control"


def assert_rows_once(run_uri, generations):
    expected = {(g, m) for g in generations for m in MEMBERS}
    selection = results.read(run_uri, "selection")
    assert sorted(zip(selection.generation, selection.member_id, strict=True)) == sorted(expected)
    episodes = results.read(run_uri, "episodes")
    assert not episodes.duplicated(["member_id", "episode"]).any()
    assert set(zip(episodes.generation, episodes.member_id, strict=True)) == expected
    for member in MEMBERS:  # counters continue over the kill and the resume
        own = episodes[episodes.member_id == member].sort_values("episode")
        assert own.episode.tolist() == list(range(len(own)))
    updates = results.read(run_uri, "updates")
    assert not updates.duplicated(["member_id", "update"]).any()
    return episodes


def test_members_spread_over_nodes_write_to_s3_survive_a_killed_driver_and_resume(cluster, s3, control, tmp_path,
                                                                                 tmp_path_factory):
    bucket = s3.make_bucket("runs")
    output = f"{bucket}/cluster"
    env = dict(cluster.env, RAY_ADDRESS=cluster.address)
    driver = subprocess.Popen(train_command(output), cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines = []
    try:
        for line in driver.stdout:
            lines.append(line)
            if line.startswith("gen    0 |"):
                break
        assert lines and lines[-1].startswith("gen    0 |"), "".join(lines)[-4000:]
        driver.send_signal(signal.SIGKILL)  # the driver only: the cluster, and the object store, stay
        driver.wait(timeout=30)
    finally:
        end_group(driver, grace_s=2)
    text = "".join(lines)
    placement = re.search(r"placement: 3 members on (\d+) node\(s\)", text)
    assert placement and int(placement.group(1)) == 2, text[-3000:]  # larger than a node: spread over both

    run_uri = f"{output}/spread"
    assert results.completed_generations(run_uri) >= {0}
    resumed = subprocess.run(train_command(output, "--resume", "spread"), cwd=tmp_path, env=env,
                             capture_output=True, text=True, timeout=400)
    assert resumed.returncode == 0, resumed.stdout[-3000:] + resumed.stderr[-3000:]
    assert "took over the lease" in resumed.stderr, resumed.stderr[-2000:]

    episodes = assert_rows_once(run_uri, (0, 1, 2))
    assert set(episodes.stage) == {"smoke"}
    report = compare_runs(control, run_uri)  # every value of the run that was never killed
    assert report.same, report.describe()
    assert results.read(run_uri, "run").status.tolist() == ["completed"]
    # Pandas straight on the store (through the same pyarrow filesystem) sees the same rows.
    location = storage.location(run_uri)
    raw = pd.read_parquet(f"{location.path}/episodes", filesystem=location.fs)
    assert len(raw) == len(episodes)
    # Compaction: one file per table and generation, nothing else in the partitions.
    for table in ("episodes", "updates", "selection"):
        for generation in (0, 1, 2):
            names = [p.name for p in (location / table / f"generation={generation}").iterdir()]
            assert names == [results.COMPACTED_NAME], (table, generation, names)
    # Nothing landed on local disk: no 's3:' folder, no run directory in the working directory.
    assert list(tmp_path.iterdir()) == []

    # The run on the store is a policy source for --init-from and eval --method, and eval writes there too.
    from mapper_pbt.cli import main
    from mapper_pbt.config import load_config
    from mapper_pbt.population.train import initial_weights

    _, record = initial_weights(run_uri, load_config(SMOKE, TINY))
    assert record["kind"] == "run" and record["run_dir"] == run_uri and record["path"].startswith(run_uri)
    suite = tmp_path_factory.mktemp("suite") / "suite.yaml"
    suite.write_text("name: tiny\nseed: 0\nsettings:\n  - {name: a, map: '20_20', num_agents: 2, num_dynamic: 0, "
                     "goal_range: 3, episodes: 1}\n")
    assert main(["eval", "--suite", str(suite), "--method", f"mine={run_uri}", "--output", f"{bucket}/evals",
                 "--run-id", "ev", "--workers", "0"]) == 0
    rows = results.read(f"{bucket}/evals/ev", "eval")
    assert rows.method.tolist() == ["mine"] and rows.checkpoint.iloc[0].startswith(f"{run_uri}/checkpoints/")


def test_a_population_the_cluster_cannot_hold_waits_then_fails_saying_what_is_missing(cluster, s3, tmp_path):
    bucket = s3.make_bucket("waits")
    env = dict(cluster.env, RAY_ADDRESS=cluster.address)
    done = subprocess.run(
        [sys.executable, "-m", "mapper_pbt.cli", "train", str(SMOKE), "--output", bucket, "--run-id", "big",
         *sets([*TINY, "population.size=5", "population.member_cpus=1", "population.placement_timeout_s=20"])],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=240)
    assert done.returncode == 2, done.stdout[-2000:] + done.stderr[-2000:]
    assert "waiting for the cluster to hold population 5" in done.stderr
    error = done.stderr.strip().splitlines()[-1]
    assert error.startswith("error: population.size = 5: the cluster could not hold the population"), error
    assert "CPU 5 needed, 2 in the cluster" in error, error
    # No generation ran without the members that could not start.
    assert results.completed_generations(f"{bucket}/big") == set()


def test_the_head_node_lost_a_new_cluster_resumes_the_run_from_the_store_with_the_values_of_the_control(
        cluster, s3, control, tmp_path):
    """The head machine lost (its node and the driver on it SIGKILLed; the worker nodes then lose their head):
    what survives is the run directory on the object store, every complete generation of it. Another cluster
    (the module's) resumes it with the same command plus --resume, and the run ends with every value of the
    run that met no fault."""
    bucket = s3.make_bucket("headloss")
    with ray_cluster([2], env=dict(os.environ, **s3.env)) as doomed:
        driver = subprocess.Popen(train_command(bucket, run_id="lost"), cwd=tmp_path,
                                  env=dict(doomed.env, RAY_ADDRESS=doomed.address), stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True, start_new_session=True)
        lines = []
        try:
            for line in driver.stdout:
                lines.append(line)
                if line.startswith("gen    1 |"):
                    break
            assert lines and lines[-1].startswith("gen    1 |"), "".join(lines)[-4000:]
            doomed.kill_node(0)  # the head: its GCS, raylet and the coordinator actor
            driver.send_signal(signal.SIGKILL)  # the driver ran on the head machine
            driver.wait(timeout=30)
        finally:
            end_group(driver, grace_s=2)
    run_uri = f"{bucket}/lost"
    assert results.completed_generations(run_uri) >= {0}
    resumed = subprocess.run(train_command(bucket, "--resume", "lost", run_id="lost"), cwd=tmp_path,
                             env=dict(cluster.env, RAY_ADDRESS=cluster.address), capture_output=True, text=True,
                             timeout=400)
    assert resumed.returncode == 0, resumed.stdout[-3000:] + resumed.stderr[-3000:]
    assert_rows_once(run_uri, (0, 1, 2))
    report = compare_runs(control, run_uri)
    assert report.same, report.describe()
    assert results.read(run_uri, "run").status.tolist() == ["completed"]


def test_a_worker_node_killed_mid_run_the_run_completes_with_every_row_once(cluster, s3, tmp_path):
    # Last in this module: it changes the cluster. A spare node of 2 CPUs takes the lost node's members.
    cluster.add_workers([2])
    bucket = s3.make_bucket("nodeloss")
    env = dict(cluster.env, RAY_ADDRESS=cluster.address)
    indices = cluster.node_indices()  # before the run: the kill must come while generations are left
    command = [sys.executable, "-m", "mapper_pbt.cli", "train", str(SMOKE), "--output", bucket, "--run-id", "loss",
               *sets([*TINY, "run.max_generations=6"])]
    driver = subprocess.Popen(command, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True, start_new_session=True)
    lines, killed = [], None
    try:
        for line in driver.stdout:
            lines.append(line)
            if line.startswith("placement:"):
                placed = dict(re.findall(r"node (\w+) \[([\d, ]+)\]", line))
            if line.startswith("gen    0 |") and killed is None:
                # The first worker node that hosts members (not the head: it has no CPU for them).
                node, members = next((n, m) for n, m in placed.items()
                                     if indices[next(i for i in indices if i.startswith(n))] > 0)
                killed = (indices[next(i for i in indices if i.startswith(node))], [int(m) for m in members.split(",")])
                cluster.kill_node(killed[0])
        assert driver.wait(timeout=600) == 0, "".join(lines)[-4000:]
    finally:
        end_group(driver, grace_s=2)
    text = "".join(lines)
    assert killed is not None, text[-3000:]
    # The log says where each of the lost node's members went (moved) or that it was left out.
    for member in killed[1]:
        assert (f"member {member} moved from node" in text
                or f"member {member} left out" in text), text[-4000:]
    run_uri = f"{bucket}/loss"
    selection = results.read(run_uri, "selection")
    episodes = results.read(run_uri, "episodes")
    assert not episodes.duplicated(["member_id", "episode"]).any()
    assert not results.read(run_uri, "updates").duplicated(["member_id", "update"]).any()
    for member in MEMBERS:  # a member's counters continue with no gap: nothing it wrote was lost
        own = episodes[episodes.member_id == member].sort_values("episode")
        assert own.episode.tolist() == list(range(len(own)))
    assert set(selection.generation) == set(range(6))
    assert results.read(run_uri, "run").status.tolist() == ["completed"]
