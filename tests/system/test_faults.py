"""The run under real faults: a member SIGKILLed while idle, the driver SIGKILLed and resumed, a full disk (a
real tmpfs), a live run's directory taken twice, a SIGKILLed coordinator and driver. Smoke-sized runs (20_20,
2 agents, K = 2). Where the run goes on, its rows are compared with the same run without the fault
(runs.assert_same_rows): every value, timing aside."""

from __future__ import annotations

import os
import re
import shlex
import signal
import subprocess
import sys
import time

import pytest
from faults import KillWhenTrained, children, find_process, tmpfs
from runs import SMOKE, TINY, assert_rows_once, assert_same_rows, ray_env, sets, train
from servers import TcpProxy, exported, moto_s3, ray_cluster

from mapper_pbt import results
from mapper_pbt.learning import checkpoint

pytestmark = pytest.mark.ray

# 12-step episodes and 8-step rollouts: generation 0 ends 4 steps into the second episodes, so its checkpoint,
# from which a resume continues, holds episodes in progress.
FOUR = [*TINY, "run.max_generations=4", "env.world.time_limit=12"]


@pytest.fixture(scope="module")
def control(tmp_path_factory):
    """The run of FOUR without faults (embedded Ray), for the faulted runs to equal."""
    output = tmp_path_factory.mktemp("control")
    done = train("--output", str(output), "--run-id", "control", *sets(FOUR))
    assert done.returncode == 0, done.stdout + done.stderr
    return output / "control"


def test_a_member_killed_while_idle_rejoins_with_the_rows_and_selection_of_the_uninterrupted_run(tmp_path, control):
    """Member 1 is SIGKILLed in generation 1 after its run_generation returned, before selection and its
    checkpoint: the restarted actor (a new process) reloads its trained state, and every row and selection
    decision is the uninterrupted run's, the module's control (no row twice, no generation repeated)."""
    import ray

    from mapper_pbt.config import load_config
    from mapper_pbt.population import remote

    os.environ.pop("RAY_ADDRESS", None)
    # FOUR, the control's config: 12-step episodes, 8-step rollouts, so the trained state it reloads holds
    # episodes in progress.
    config = load_config(SMOKE, FOUR)
    run_dir = tmp_path / "killed"
    remote.connect(None, num_cpus=2)
    try:
        ray.cloudpickle.register_pickle_by_value(sys.modules[KillWhenTrained.__module__])
        job = remote.launch(config, run_dir, run_dir.name, hooks={"after_dispatch": KillWhenTrained(1, 1)})
        try:
            killed = [job.step()]
            first_pid = ray.get(job.members[1].pid.remote())  # before generation 1, where it is killed
            while not killed[-1].done:
                killed.append(job.step())
            last_pid = ray.get(job.members[1].pid.remote())
        finally:
            job.close()
    finally:
        remote.disconnect()
    assert all(not s.failures and not s.checkpoint_failures for s in killed), killed
    assert killed[2].reports[1].restored_generation == 1 and last_pid != first_pid  # from its trained state
    assert killed[2].reports[0].restored_generation is None
    assert_same_rows(control, run_dir)
    assert_rows_once(run_dir, range(4))
    assert checkpoint.latest_complete(run_dir) == 3


FORWARDED = re.compile(r"^(\x1b\[\d+m)?\(\w+ pid=\d+(, ip=[\d.]+)?\)")  # a line Ray relays from a worker


def assert_one_error_line(done, *words, forwarded_after=False):
    """Exit 2 and one ``error:`` line, the last of stderr, naming ``words``. ``forwarded_after``: a driver on a
    Ray cluster (--address), where Ray relays its workers' lines (``(MemberActor pid=...) ...``) from the head
    with a lag, so that one printed before the error may arrive after it: the error is then the driver's own
    last line and only such relayed lines follow it."""
    assert done.returncode == 2, done.stdout + done.stderr
    errors = [line for line in done.stderr.splitlines() if line.startswith("error: ")]
    lines = done.stderr.strip().splitlines()
    if forwarded_after:
        lines = [line for line in lines if not FORWARDED.match(line)]
    assert len(errors) == 1 and errors[0] == lines[-1], done.stderr
    assert "Traceback" not in done.stderr, done.stderr
    for word in words:
        assert word in errors[0], (word, errors[0])
    return errors[0]


def test_a_full_disk_stops_the_run_with_the_path_and_the_cause():
    """A real 8 MiB tmpfs: generation 0's checkpoint fits (2 members x weights and Adam state, about 1.4 MB
    each, written twice: trained state and checkpoint), a later one does not: exit 2, one line naming the
    file and ENOSPC, and the latest checkpoint is whole (every file of it loads)."""
    with tmpfs("8m") as output:
        done = train("--output", str(output), "--run-id", "full", *sets(TINY), "--set", "run.max_generations=6")
        line = assert_one_error_line(done, f"cannot write '{output}/full/", "No space left on device",
                                     "--resume full")
        run_dir = output / "full"
        latest, fallbacks = checkpoint.check_resumable(run_dir, (0, 1))  # every file of latest loads
        assert latest is not None and fallbacks == {}, line
        assert results.read(run_dir, "run").status.tolist() in (["failed"], ["running"])


def wait_for_line(process, prefix, lines):
    for line in process.stdout:
        lines.append(line)
        if line.startswith(prefix):
            return line
    raise AssertionError(f"{prefix!r} never printed: {''.join(lines)}")


def start(*args, stderr):
    """``mapper-pbt ARGS`` in the background."""
    command = [sys.executable, "-m", "mapper_pbt.cli", *args]
    return subprocess.Popen(command, env=ray_env(), stdout=subprocess.PIPE, stderr=stderr, text=True)


def kill_tree(pid):
    """SIGKILL ``pid`` and every descendant (its embedded Ray) at once, as when the machine running a local job
    dies, and wait until they are gone. Nothing of that Ray may write into the resume that follows. (Waiting for
    the tree to end by itself after the driver's death took a minute: Ray's dashboard and runtime-env agents
    outlive their driver.)"""
    tree = [pid, *children(pid)]
    for p in tree:
        try:
            os.kill(p, signal.SIGKILL)
        except ProcessLookupError:
            pass
    deadline = time.monotonic() + 60
    while any(alive(p) for p in tree[1:]) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not any(alive(p) for p in tree[1:]), f"still running a minute after SIGKILL: {tree}"


def alive(pid):
    """``pid`` runs (neither gone nor a zombie)."""
    try:
        with open(f"/proc/{pid}/status") as status:
            return "zombie" not in status.read().lower()
    except FileNotFoundError:
        return False


def test_the_driver_killed_and_resumed_ends_with_the_values_of_the_uninterrupted_run(tmp_path, control):
    """SIGKILL of the driver (and its embedded Ray) during generation 1, then the same command with --resume:
    every value of every row is the uninterrupted run's (the resume continues generation 0's episodes in
    progress, Adam state, RNGs and counters exactly)."""
    args = ["--output", str(tmp_path), "--run-id", "killed", *sets(FOUR)]
    with open(tmp_path / "first.err", "w") as err:
        first = start("train", str(SMOKE), *args, stderr=err)
        try:
            wait_for_line(first, "gen    0", [])
        finally:
            kill_tree(first.pid)
            first.wait()
    resumed = train("--output", str(tmp_path), "--resume", "killed", *sets(FOUR))
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    assert "took over the lease" in resumed.stderr
    assert_same_rows(control, tmp_path / "killed")


def test_one_run_per_directory_and_dead_coordinators_and_drivers_say_how_to_resume(tmp_path, control):
    args = ["--output", str(tmp_path), "--run-id", "live", *sets(FOUR)]
    with open(tmp_path / "first.err", "w+") as err:
        first = start("train", str(SMOKE), *args, stderr=err)
        lines: list[str] = []
        try:
            wait_for_line(first, "gen    0", lines)
            # The driver is paused (SIGSTOP: alive, but asking for no further generation), so the run is live
            # for as long as the checks take. A second train or resume of it is refused, and touches nothing.
            os.kill(first.pid, signal.SIGSTOP)
            before = sorted(p.relative_to(tmp_path) for p in (tmp_path / "live").rglob("*.parquet"))
            again = train("--output", str(tmp_path), "--resume", "live", *sets(TINY))
            assert_one_error_line(again, f"in use by pid {first.pid}")
            taken = train(*args)
            assert_one_error_line(taken, "exists", "--resume live")
            assert set(before) <= {p.relative_to(tmp_path) for p in (tmp_path / "live").rglob("*.parquet")}
            # kill -9 of the coordinator actor's process: the driver says what died and how to go on.
            os.kill(find_process(first.pid, "ray::CoordinatorActor"), signal.SIGKILL)
            os.kill(first.pid, signal.SIGCONT)
            first.wait(timeout=120)
        finally:
            if first.poll() is None:
                kill_tree(first.pid)
        err.seek(0)
        stderr = err.read()
    done = subprocess.CompletedProcess(first.args, first.returncode, "".join(lines), stderr)
    line = assert_one_error_line(done, "the coordinator actor died", "continue with: mapper-pbt train")
    command = shlex.split(line.split("continue with: ", 1)[1])
    assert command[:5] == ["mapper-pbt", "train", str(SMOKE), "--resume", "live"]
    # The driver of the resumed run is SIGKILLed: its lease stays behind, and the next resume takes it over.
    with open(tmp_path / "second.err", "w+") as err:
        second = start(*command[1:], stderr=err)
        wait_for_line(second, "gen ", [])
        kill_tree(second.pid)
        second.wait()
    assert (tmp_path / "live" / "lock.json").exists()
    third = subprocess.run([sys.executable, "-m", "mapper_pbt.cli", *command[1:]], env=ray_env(),
                           capture_output=True, text=True, timeout=300)
    assert third.returncode == 0, third.stdout + third.stderr
    assert f"took over the lease of a run that is gone (pid {second.pid}" in third.stderr
    run_dir = tmp_path / "live"
    assert_rows_once(run_dir, range(4))
    assert len(results.read(run_dir, "selection")) == 4 * 2
    assert results.read(run_dir, "run").status.tolist() == ["completed"]
    assert not (run_dir / "lock.json").exists()
    assert_same_rows(control, run_dir)  # a dead coordinator, a dead driver, two resumes: the same values


def wait_for_text(path, text, process, timeout_s=300):
    """Poll the file ``path`` (a driver's stderr) until it holds ``text``; fails if ``process`` ends first."""
    deadline = time.monotonic() + timeout_s
    while text not in path.read_text(errors="replace"):
        assert process.poll() is None, f"{text!r} never printed: {path.read_text(errors='replace')[-3000:]}"
        assert time.monotonic() < deadline, f"{text!r} not printed within {timeout_s} s"
        time.sleep(0.2)


def test_an_object_store_outage_is_waited_out_and_a_longer_one_stops_the_run_with_the_resume_command(tmp_path,
                                                                                                   control):
    """Results on S3 (moto) behind a relay: the relay stopped during generation 1 until the run has met the
    outage (its warning printed) and retried for 3 s more (run.storage_retry_s = 60): the run waits, says so,
    and ends with the control's values. Then a run whose store stays away longer than run.storage_retry_s = 3
    (until its driver has ended): exit 2, one line with the exact --resume command, which (the store back) ends
    with the control's values too. The three drivers share one Ray head started for the test (its members and
    coordinator read the store's variables from the head's environment, as on a cluster), instead of starting
    and stopping an embedded Ray each."""
    with moto_s3() as server:
        bucket = server.make_bucket("outage")
        proxy = TcpProxy(int(server.endpoint.rsplit(":", 1)[1])).start()
        store = dict(server.env, AWS_ENDPOINT_URL=proxy.endpoint)
        try:
            with ray_cluster([], env=ray_env(**store), head_cpus=max(os.cpu_count() or 1, 2)) as head:
                env = head.env
                on_head = ["--address", head.address]

                def run(run_id, retry_s, hold_s, *extra):
                    """The run with the store away from its first "gen    0" line: for ``hold_s`` seconds
                    after the run said it met the outage, or (None) until the driver has ended."""
                    command = [sys.executable, "-m", "mapper_pbt.cli", "train", str(SMOKE), "--output",
                               f"{bucket}/out", "--run-id", run_id, *sets(FOUR), "--set",
                               f"run.storage_retry_s={retry_s}", *on_head, *extra]
                    err_path = tmp_path / f"{run_id}.err"
                    with open(err_path, "w+") as err:
                        driver = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=err, text=True)
                        lines = []
                        try:
                            wait_for_line(driver, "gen    0", lines)
                            proxy.stop()
                            if hold_s is not None:  # None: away until the driver has ended (it gives up after
                                # retry_s), instead of a fixed wait longer than that
                                wait_for_text(err_path, "warning: the object store does not answer", driver)
                                time.sleep(hold_s)  # a few retries (0.25 s doubling) within the outage
                                proxy.start()
                            lines += driver.stdout.readlines()
                            driver.wait(timeout=400)
                        finally:
                            if driver.poll() is None:
                                kill_tree(driver.pid)
                            if proxy._server is None:
                                proxy.start()
                        err.seek(0)
                        return subprocess.CompletedProcess(command, driver.returncode, "".join(lines), err.read())

                waited = run("waits", 60, 3)
                assert waited.returncode == 0, waited.stdout[-3000:] + waited.stderr[-3000:]
                assert "warning: the object store does not answer" in waited.stderr, waited.stderr[-3000:]
                assert "note: the object store answers again after" in waited.stderr, waited.stderr[-3000:]
                stopped = run("stops", 3, None)
                line = assert_one_error_line(stopped, "the object store did not answer for",
                                             "run.storage_retry_s = 3",
                                             "the run stopped (status failed); continue with: mapper-pbt train",
                                             forwarded_after=True)
                command = shlex.split(line.split("continue with: ", 1)[1])
                assert command[3:5] == ["--resume", "stops"] and command[5:7] == ["--output", f"{bucket}/out"]
                assert command[7:9] == on_head, command
                resumed = subprocess.run([sys.executable, "-m", "mapper_pbt.cli", *command[1:]], env=env,
                                         capture_output=True, text=True, timeout=400)
                assert resumed.returncode == 0, resumed.stdout[-3000:] + resumed.stderr[-3000:]
            with exported(store):
                assert_same_rows(control, f"{bucket}/out/waits")
                assert_same_rows(control, f"{bucket}/out/stops")
        finally:
            proxy.stop()
