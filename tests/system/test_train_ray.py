"""The train command on real Ray: the CLI with an embedded local Ray (the session's smoke run), resume, a
killed member, and the smoke job submitted to a real head with `ray job submit`. The CLI runs that only
need a Ray to exist (resume, the shared population) use the session's local head (conftest.ray_head)
instead of starting one each.

Every run is tiny (20_20, 2 agents, 2 dynamic obstacles, 16-step episodes, K = 2, population 2) so that the
file stays within a few minutes on a 2-core machine.
"""

import os
import shutil
import socket
import subprocess
import tempfile
import time
import urllib.error
import urllib.request

import pytest
from runs import BIN, ROOT, SMOKE, TINY, assert_rows_once, assert_same_rows, ray_env, run_job, sets, train
from servers import end_group

from mapper_pbt import results
from mapper_pbt.learning import checkpoint

pytestmark = pytest.mark.ray

MEMBERS = (0, 1)  # TINY's (runs.assert_rows_once checks these by default, with K = 2)


def test_cli_train_on_embedded_ray_writes_every_generation_once(smoke_run):
    run_dir, done = smoke_run.run_dir, smoke_run.done
    print(f"CLI smoke run: {smoke_run.elapsed:.1f} s")
    assert_rows_once(run_dir, (0, 1))
    manifest = results.read(run_dir, "run")
    assert manifest.status.tolist() == ["completed"] and manifest.end_time.notna().all()
    assert '"interval_episodes":2' in manifest.config_json[0]
    assert checkpoint.latest_complete(run_dir) == 1
    lines = [line for line in done.stdout.splitlines() if line.startswith("gen ")]
    assert len(lines) == 2 and all("agent-steps/s" in line and "| left " in line for line in lines)


def test_resume_continues_from_the_last_complete_generation_without_duplicates(smoke_run, ray_head, tmp_path):
    source = smoke_run.run_dir
    run_dir = tmp_path / "smoke"
    shutil.copytree(source, run_dir)
    # Make generation 1 look interrupted: its rows are on disk but the last complete checkpoint is 0.
    checkpoint.mark_complete(run_dir, 0, list(MEMBERS))
    stale = results.read(run_dir, "episodes")
    done = train("--output", str(tmp_path), "--resume", "smoke", *sets(TINY), "--set", "run.max_generations=3",
                 "--address", ray_head.address, env=ray_head.env)
    assert done.returncode == 0, done.stdout + done.stderr
    assert_rows_once(run_dir, (0, 1, 2))
    episodes = results.read(run_dir, "episodes")
    kept = stale[stale.generation == 0]
    assert episodes[episodes.generation == 0].reset_index(drop=True).equals(kept.reset_index(drop=True))
    assert checkpoint.latest_complete(run_dir) == 2
    assert results.read(run_dir, "run").status.tolist() == ["completed"]
    refused = train("--output", str(tmp_path), "--run-id", "smoke", *sets(TINY))
    assert refused.returncode == 2 and "--resume" in refused.stderr


def kill_member_mid_generation(ray, config, run_dir):
    """Run generation 0, kill member 1 (Ray restarts it) with its generation-1 call in flight (the
    coordinator's after_dispatch hook), run generation 2."""
    import sys

    from faults import KillAtDispatch

    from mapper_pbt.population import remote

    ray.cloudpickle.register_pickle_by_value(sys.modules[KillAtDispatch.__module__])
    job = remote.launch(config, run_dir, run_dir.name, hooks={"after_dispatch": KillAtDispatch(1, 1)})
    try:
        first = job.step()
        assert not first.failures, first.failures
        pid = ray.get(job.members[1].pid.remote())
        second = job.step()
        third = job.step()
        new_pid = ray.get(job.members[1].pid.remote())
    finally:
        job.close()
    return pid, new_pid, second, third


def test_a_killed_member_restarts_from_its_checkpoint_and_loses_no_row(tmp_path, local_ray):
    from mapper_pbt.config import load_config

    config = load_config(SMOKE, [*TINY, "evolution.interval_episodes=8", "run.max_generations=3"])
    run_dir = tmp_path / "kill"
    pid, new_pid, second, third = kill_member_mid_generation(local_ray, config, run_dir)
    # Ray restarted member 1 (a new process), whose constructor reloaded generation 0, and retried the call.
    assert new_pid != pid
    assert second.reports[1].restored_generation == 0, second
    assert not second.failures and not third.failures
    assert third.done
    assert_rows_once(run_dir, (0, 1, 2), k=8)
    run_job(tmp_path / "plain", config)  # the same run without the kill: the same values
    assert_same_rows(tmp_path / "plain", run_dir)


def test_a_member_killed_for_good_mid_generation_is_started_again_with_the_rows_of_the_control(tmp_path, local_ray):
    """An actor Ray will not restart (killed for good here; in a chaos storm, one whose placement-group bundle Ray
    lost when three nodes died at once: ActorUnschedulableError): the coordinator starts a fresh actor for the
    member, which reloads its checkpoint and runs the generation again, so selection sees every member and the
    run ends with every value of the run without the kill (before, the member was left out for good)."""
    import sys

    from faults import KillAtDispatch

    from mapper_pbt.config import load_config
    from mapper_pbt.population import remote

    # Killed by the coordinator's after_dispatch hook, with its generation-1 call in flight (a 1 s sleep after
    # the dispatch once landed after that generation on an idle machine, and the revival came a generation late).
    config = load_config(SMOKE, [*TINY, "evolution.interval_episodes=8", "run.max_generations=3"])
    run_dir = tmp_path / "gone"
    local_ray.cloudpickle.register_pickle_by_value(sys.modules[KillAtDispatch.__module__])
    job = remote.launch(config, run_dir, run_dir.name, hooks={"after_dispatch": KillAtDispatch(1, 1, for_good=True)})
    try:
        first = job.step()
        second = job.step()
        third = job.step()
    finally:
        job.close()
    assert not first.failures and not second.failures and not third.failures, (second.failures, third.failures)
    assert second.reports[1].restored_generation == 0, second.reports[1]
    assert third.done
    assert_rows_once(run_dir, (0, 1, 2), k=8)
    run_job(tmp_path / "plain", config)
    assert_same_rows(tmp_path / "plain", run_dir)


def test_a3c_with_remote_rollout_workers(tmp_path, local_ray):
    from mapper_pbt.config import load_config
    from mapper_pbt.population import remote

    config = load_config(ROOT / "jobs" / "primal_star.yaml",
                         [*TINY, "population.size=1", "population.num_rollout_workers=2",
                          "population.worker_cpus=0.5", "evolution.interval_episodes=4", "run.max_generations=2"])
    run_dir = tmp_path / "a3c"
    job = remote.launch(config, run_dir, "a3c")
    try:
        summaries = [job.step(), job.step()]
    finally:
        job.close()
    assert all(not s.failures for s in summaries) and summaries[-1].done
    assert_rows_once(run_dir, (0, 1), members=(0,), k=4)
    assert not results.read(run_dir, "selection").replaced.any()


def free_port():
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def wait_for_dashboard(port, head, deadline_s=90):
    deadline = time.monotonic() + deadline_s
    while time.monotonic() < deadline:
        assert head.poll() is None, "ray start --head exited"
        try:
            urllib.request.urlopen(f"http://127.0.0.1:{port}/api/version", timeout=2)
            return
        except urllib.error.HTTPError:  # up, but wants the token
            return
        except (urllib.error.URLError, OSError):
            time.sleep(1)
    raise AssertionError(f"dashboard on port {port} not up within {deadline_s} s")


def test_smoke_job_submitted_to_a_real_head(tmp_path):
    env = ray_env(RAY_AUTH_MODE="token")
    port, dashboard = free_port(), free_port()
    ports = {"--port": port, "--dashboard-port": dashboard, "--dashboard-agent-listen-port": free_port(),
             "--dashboard-agent-grpc-port": free_port(), "--runtime-env-agent-port": free_port(),
             "--metrics-export-port": free_port(), "--ray-client-server-port": free_port(),
             "--node-manager-port": free_port(), "--object-manager-port": free_port()}
    # A private temp dir (short: it holds Unix sockets) keeps this head's address file out of /tmp/ray, so
    # a bare ray.init() of anybody else on the machine does not join it.
    temp_dir = tempfile.mkdtemp(prefix="mrt", dir="/tmp")
    head = subprocess.Popen(
        [str(BIN / "ray"), "start", "--head", "--block", "--node-ip-address=127.0.0.1",
         "--dashboard-host=127.0.0.1", "--num-cpus=2", "--disable-usage-stats", f"--temp-dir={temp_dir}",
         *[f"{flag}={value}" for flag, value in ports.items()]],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    submission_id = f"smoke-{os.getpid()}-{int(time.time())}"
    try:
        wait_for_dashboard(dashboard, head)
        address = f"http://127.0.0.1:{dashboard}"
        submit = subprocess.run(
            [str(BIN / "ray"), "job", "submit", "--address", address, "--working-dir", ".",
             "--submission-id", submission_id, "--",
             "python", "-m", "mapper_pbt.cli", "train", "jobs/smoke.yaml", "--output", str(tmp_path),
             *sets(TINY)],
            cwd=ROOT, env=env, capture_output=True, text=True, timeout=240)
        status = subprocess.run([str(BIN / "ray"), "job", "status", "--address", address, submission_id],
                                cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
        assert "succeeded" in (status.stdout + status.stderr).lower(), submit.stdout[-4000:] + submit.stderr[-4000:]
    finally:
        # The job has finished (its status was read): the head's group gets SIGTERM and, after a short grace
        # (`ray start --block` takes about 30 s to stop its processes on a busy machine), SIGKILL.
        end_group(head, grace_s=5)
        shutil.rmtree(temp_dir, ignore_errors=True)
    run_dir = tmp_path / submission_id  # the submission id is the run id
    assert_rows_once(run_dir, (0, 1))
    assert results.read(run_dir, "run").run_id.tolist() == [submission_id]


SHARED = ["population.interaction=shared", 'curriculum.0.world={map: "20_20", num_agents: 4, num_dynamic: 2, '
          'goal_range: 5}']


def test_shared_population_on_real_ray_selects_checkpoints_and_resumes_without_duplicates(tmp_path, ray_head):
    """The paper's population on the CLI: two members whose agents share every world; then a resume from
    generation 0 (as after a crash during generation 1) gives every row once. Both on the session's head."""
    on_head = ("--address", ray_head.address)
    done = train("--output", str(tmp_path), "--run-id", "shared", *sets(TINY), *sets(SHARED), *on_head,
                 env=ray_head.env)
    assert done.returncode == 0, done.stdout + done.stderr
    run_dir = tmp_path / "shared"
    assert_rows_once(run_dir, (0, 1))
    assert checkpoint.latest_complete(run_dir) == 1
    assert (results.read(run_dir, "updates").policy_lag == 0).all()
    checkpoint.mark_complete(run_dir, 0, list(MEMBERS))
    resumed = train("--output", str(tmp_path), "--resume", "shared", *sets(TINY), *sets(SHARED),
                    "--set", "run.max_generations=3", *on_head, env=ray_head.env)
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    assert_rows_once(run_dir, (0, 1, 2))
    selection = results.read(run_dir, "selection")
    assert set(selection.generation) == {0, 1, 2}


def test_a_killed_shared_member_rolls_the_generation_back_and_loses_no_row(tmp_path, local_ray):
    """Member 1 SIGKILLed in generation 1 once its first shared round is done (the coordinator's after_dispatch
    hook: in the rounds, every time; a kill 1.5 s in once landed in shared_begin, which Ray's retry absorbed)."""
    import sys

    from faults import KillWhenTrained

    from mapper_pbt.config import load_config
    from mapper_pbt.population import remote

    config = load_config(SMOKE, [*TINY, *SHARED, "evolution.interval_episodes=40", "run.max_generations=3"])
    run_dir = tmp_path / "kill-shared"
    local_ray.cloudpickle.register_pickle_by_value(sys.modules[KillWhenTrained.__module__])
    job = remote.launch(config, run_dir, run_dir.name, hooks={"after_dispatch": KillWhenTrained(1, 1)})
    try:
        job.step()
        pid = local_ray.get(job.members[1].pid.remote())
        second, third = job.step(), job.step()
        new_pid = local_ray.get(job.members[1].pid.remote())
    finally:
        job.close()
    assert new_pid != pid
    assert second.shared_attempts == 2  # the kill ended attempt 1; everyone rolled back, then ran it again
    assert not second.failures and not third.failures, (second.failures, third.failures)
    assert third.done
    assert_rows_once(run_dir, (0, 1, 2), k=40)
    run_job(tmp_path / "plain", config)  # the rollback replays the generation exactly
    assert_same_rows(tmp_path / "plain", run_dir)


def listing(run_dir):
    return sorted(str(p.relative_to(run_dir)) for p in run_dir.rglob("*") if p.is_file() and p.name != "lock.json")


@pytest.mark.parametrize("damage, named", [
    ("truncate checkpoints/generation=1/member_1.pt", "member_1.pt' : cannot load"),
    ("delete checkpoints/generation=1/member_1.pt", "member_1.pt': no such file"),
    ("garbage checkpoints/generation=1/coordinator.pt", "coordinator.pt': cannot load"),
    ("binary checkpoints/latest.json", "latest.json': unreadable (UnicodeDecodeError"),
    ("garbage episodes/generation=0/part-member-0-000000.parquet", "part-member-0-000000.parquet': not readable"),
])
def test_resume_validates_what_it_reads_before_it_deletes_anything(smoke_run, tmp_path, damage, named):
    source = smoke_run.run_dir
    run_dir = tmp_path / "smoke"
    shutil.copytree(source, run_dir)
    action, relative = damage.split(" ", 1)
    path = run_dir / relative
    if action == "truncate":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    elif action == "delete":
        path.unlink()
    elif action == "garbage":
        path.write_bytes(b"\x00garbage" * 64)
    else:
        path.write_bytes(bytes(range(128, 256)))
    before = listing(run_dir)
    done = train("--output", str(tmp_path), "--resume", "smoke", *sets(TINY), "--set", "run.max_generations=3")
    assert done.returncode == 2, done.stdout + done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in done.stderr, done.stderr
    assert named.replace("' :", "':") in lines[0], lines[0]
    assert listing(run_dir) == before  # nothing deleted, nothing written


def test_eval_and_report_read_path_names_a_corrupt_part(smoke_run, tmp_path):
    source = smoke_run.run_dir
    run_dir = tmp_path / "smoke"
    shutil.copytree(source, run_dir)
    (run_dir / "selection" / "generation=1" / "part-stray-000000.parquet").write_bytes(b"not parquet")
    with pytest.raises(results.ResultsError, match=r"part-stray-000000\.parquet': not readable Parquet"):
        results.read(run_dir, "selection")
