"""The chaos harness (issue 28): one training run on a real loopback cluster under a seeded storm of faults,
compared row by row with the same run without faults.

    python tests/chaos.py --seed 1 --faults 20 --generations 24

It starts a Ray head (no CPUs, as infra/cluster.yaml) and two worker nodes (``ray start``, each its own
process group and temporary directory), moto's S3 server on loopback behind a TCP relay (tests/servers.py),
trains the control run (the smoke job cut down, 3 members, K = 2, on ``s3://``) without faults, then the same
config and seed again while it injects, from a schedule drawn from ``--seed`` (the kinds, the generation each
fault waits for, the moment after that generation starts as a fraction of the control run's generation time,
the target and the duration):

- ``member_busy``: a member actor SIGKILLed while it runs ``run_generation`` (a random moment of it: with
  ``a2c.n_steps = 8`` rollouts and updates alternate every 8 steps, so it lands mid-rollout or mid-update);
- ``member_idle``: a member actor SIGKILLed between calls;
- ``node_kill``: a worker node's raylet SIGKILLed (the rest of that node's process group after it), the node
  started again 5 to ``--max-down`` (default 15) s later;
- ``coordinator_kill``: the coordinator actor SIGKILLed (the driver stops with the ``--resume`` command);
- ``driver_kill``: the driver SIGKILLed;
- ``store_outage``: the relay in front of the object store stopped for 5 to ``--max-outage`` s, then back;
- ``node_freeze``: a worker node's process group SIGSTOPped for 5 to ``--max-down`` s (longer than a round), then
  SIGCONT;
- ``disk_full`` (with ``--output local`` only, where it takes ``store_outage``'s place): the run's local disk (a
  tmpfs the harness mounts) filled by ballast files and kept full until the driver stops with its one-line
  error (at most 120 s), then the ballast deleted; the harness resumes the run as after any ending fault. A
  fill after the run's last write (the driver exits 0) is reported as not injected. Moto still starts (unused).

``--output local`` writes both runs to that tmpfs instead of the object store (the nodes of a loopback cluster
share the machine's disk, as a one-machine user's would); ``--kinds a,b`` draws the schedule from those kinds
only.

Whenever the driver ends without completing the run, the harness resumes it (``train ... --resume``). At the
end it compares the ``episodes``, ``updates``, ``selection`` and ``alerts`` tables with the control's
(``results.compare``, timing columns aside), prints one line per fault and a summary line, and checks that
every process it started (the nodes' whole trees, moto, the drivers) is gone. Exit 0 only if the rows are the
control's and nothing is left behind.

The run is configured so that every fault is absorbed (see docs/ARCHITECTURE.md, "Faults and guarantees"):
``population.member_timeout_s`` and ``run.storage_retry_s`` exceed the longest freeze and outage, worker
nodes hold 2 CPUs each so one node holds the whole population (1.5 CPUs) when the other is down, and
``population.max_restarts`` exceeds the number of faults. A member left out of a generation would change
selection by design.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import queue
import random
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from faults import children, title, tmpfs  # noqa: E402
from servers import TcpProxy, end_group, exported, moto_s3, ray_cluster  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "jobs" / "smoke.yaml"
KINDS = ("member_busy", "member_idle", "node_kill", "coordinator_kill", "driver_kill", "store_outage",
         "node_freeze")
LOCAL_KINDS = tuple("disk_full" if kind == "store_outage" else kind for kind in KINDS)  # --output local
ENDING = ("driver_kill", "coordinator_kill", "disk_full")  # faults after which the driver stops (resumed)
WORKER_CPUS = 2.0
GEN_LINE = re.compile(r"^gen +(\d+) \|")


def overrides(generations: int, max_outage_s: float, faults: int) -> list[str]:
    """The smoke job cut down (tests/runs.py's TINY with 3 members and 12-step episodes, so episodes cross
    generation boundaries), with limits that absorb every fault of the storm."""
    return ["env.world.time_limit=12", "population.size=3", "population.member_cpus=0.5",
            "population.worlds_per_worker=1", "evolution.interval_episodes=2", "a2c.n_steps=8",
            f"run.max_generations={generations}", "run.max_wall_time_s=null",
            "population.member_timeout_s=600", "population.placement_timeout_s=600",
            f"population.max_restarts={max(3, 2 * faults + 3)}", f"run.storage_retry_s={max_outage_s + 120:g}"]


@dataclass
class Fault:
    index: int
    kind: str
    generation: int  # fires once the driver prints this generation's line (or a later one)
    moment: float  # after that line, as a fraction of the control run's generation (0 <= moment < 1)
    duration_s: float  # outage, freeze, node down
    pick: int  # which member / node, modulo what is there
    injected: bool = False
    detail: str = ""

    def line(self) -> str:
        state = "injected" if self.injected else "NOT injected"
        return f"fault {self.index:2d} gen {self.generation:3d} {self.kind:16s} {state}: {self.detail}"


def schedule(seed: int, count: int, generations: int, max_outage_s: float,
             kinds_of: tuple[str, ...] = KINDS, max_down_s: float = 15.0) -> list[Fault]:
    """``count`` faults of ``kinds_of``, every kind at least once when ``count`` >= their number, at generations
    1 .. generations - 3 (the last generations left for a fault whose target was not seen to wait for)."""
    rng = random.Random(seed)
    kinds = list(kinds_of[:count]) if count < len(kinds_of) else list(kinds_of)
    kinds += [rng.choice(kinds_of) for _ in range(count - len(kinds))]
    rng.shuffle(kinds)
    drawn = []
    for kind in kinds:
        duration = (rng.uniform(5.0, max_outage_s) if kind == "store_outage"
                    else rng.uniform(5.0, max_down_s) if kind in ("node_freeze", "node_kill") else 0.0)
        drawn.append((rng.randint(1, max(1, generations - 3)), kind, rng.uniform(0.0, 3.0) / 3.0, duration,
                      rng.randrange(1 << 30)))
    drawn.sort(key=lambda item: item[0])
    return [Fault(i, kind, g, moment, duration, pick) for i, (g, kind, moment, duration, pick) in enumerate(drawn)]


@dataclass
class Seen:
    """Every process the harness started or saw in its nodes' trees: (pid, start time) to check at the end."""

    processes: dict[int, str] = field(default_factory=dict)

    def add(self, pid: int) -> None:
        start = _start_time(pid)
        if start is not None:
            self.processes.setdefault(pid, start)

    def add_tree(self, pid: int) -> None:
        for p in (pid, *children(pid)):
            self.add(p)

    def alive(self) -> list[tuple[int, str]]:
        return [(pid, title(pid)) for pid, start in self.processes.items()
                if _start_time(pid) == start and not _zombie(pid)]


def _start_time(pid: int) -> str | None:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        return None


def _zombie(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except (OSError, IndexError):
        return True


class Driver:
    """``mapper-pbt train`` in its own process group, its stdout read in a thread (lines into a queue)."""

    def __init__(self, command: list[str], env: dict[str, str], log: Path) -> None:
        self.lines: queue.Queue[str | None] = queue.Queue()
        self.err = open(log, "ab")  # noqa: SIM115 (closed in wait)
        self.process = subprocess.Popen(command, cwd=log.parent, env=env, stdout=subprocess.PIPE,
                                        stderr=self.err, text=True, start_new_session=True)
        self.output: list[str] = []
        self.out_log = log.with_name(log.name.replace(".stderr.", ".stdout."))  # every driver's lines, appended
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        with open(self.out_log, "a") as out:
            for line in self.process.stdout:
                out.write(f"{time.strftime('%H:%M:%S')} {line}")
                out.flush()
                self.output.append(line)
                self.lines.put(line)
        self.lines.put(None)

    def wait(self) -> int:
        code = self.process.wait()
        end_group(self.process, grace_s=2)
        self.err.close()
        return code


class Storm:
    def __init__(self, args, cluster, proxy: TcpProxy, seen: Seen, work: Path, disk: Path | None = None) -> None:
        self.args, self.cluster, self.proxy, self.seen, self.work = args, cluster, proxy, seen, work
        self.disk = disk  # the tmpfs of --output local
        self.driver: Driver | None = None
        self.frozen: list[int] = []  # the processes of a node SIGSTOPped now
        self.restarting: threading.Thread | None = None  # a killed node being started again
        self.restart_error: BaseException | None = None
        # seconds between the control run's generation lines (median): a fault's moment is a fraction of it, so a
        # schedule lands inside generations on a fast machine and a slow one alike (fixed seconds did not: on
        # local disk a generation takes a quarter of a second and a 1.7 s delay outlasted the run)
        self.generation_s = 1.0

    def settle(self) -> None:
        """Wait for a killed node to be back (its start failing is the harness's failure)."""
        if self.restarting is not None:
            self.restarting.join()
            self.restarting = None
        if self.restart_error is not None:
            raise self.restart_error

    # -- what is there ------------------------------------------------------------------------------
    def workers(self) -> list[int]:
        return [i for i, node in enumerate(self.cluster.nodes) if i > 0 and node.poll() is None]

    def actors(self, prefix: str) -> list[tuple[int, str]]:
        """``[(pid, title)]`` of the processes in the live nodes' trees whose title starts with ``prefix``
        (faults.children: the /proc scan the fault tests use)."""
        found = []
        for node in self.cluster.nodes:
            if node.poll() is not None:
                continue
            for child in children(node.pid):
                name = title(child)
                if name.startswith(prefix):
                    self.seen.add(child)
                    found.append((child, name))
        return found

    def wait_for_actor(self, prefix: str, accept, timeout_s: float = 60.0) -> tuple[int, str] | None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and self.driver.process.poll() is None:
            candidates = [(p, t) for p, t in self.actors(prefix) if accept(t)]
            if candidates:
                return candidates[0] if len(candidates) == 1 else candidates[random.randrange(len(candidates))]
            time.sleep(0.02)
        return None

    # -- the faults ---------------------------------------------------------------------------------
    def inject(self, fault: Fault) -> None:
        random.seed(fault.pick)
        kind = fault.kind
        if kind in ("member_busy", "member_idle"):
            busy = kind == "member_busy"
            found = self.wait_for_actor("ray::MemberActor", lambda t: ("run_generation" in t) == busy
                                        and (busy or t == "ray::MemberActor"), 30.0 if busy else 20.0)
            if found is None:
                fault.detail = "no member seen in that state before the run ended"
                return
            if busy:  # a random moment of its run_generation, if it still runs it then
                # (a member trains for part of a generation only: up to a quarter of one; each miss halves it)
                time.sleep(fault.moment * self.generation_s / 4)
                if "run_generation" not in title(found[0]):
                    fault.detail = "its run_generation ended before the moment drawn"
                    fault.moment /= 2
                    return
            os.kill(found[0], signal.SIGKILL)
            fault.injected, fault.detail = True, f"SIGKILL pid {found[0]} ({found[1][:60]})"
        elif kind == "coordinator_kill":
            found = self.wait_for_actor("ray::CoordinatorActor", lambda t: True)
            if found is None:
                fault.detail = "no coordinator actor found"
                return
            os.kill(found[0], signal.SIGKILL)
            fault.injected, fault.detail = True, f"SIGKILL pid {found[0]} ({found[1][:60]})"
        elif kind == "driver_kill":
            pid = self.driver.process.pid
            with contextlib.suppress(ProcessLookupError):
                os.killpg(pid, signal.SIGKILL)
            self.driver.process.wait(timeout=60)
            fault.injected, fault.detail = True, f"SIGKILL driver pid {pid}"
        elif kind == "store_outage":
            self.proxy.stop()
            time.sleep(fault.duration_s)
            self.proxy.start()
            fault.injected, fault.detail = True, f"object store unreachable for {fault.duration_s:.1f} s"
        elif kind == "disk_full":
            self.fill_disk(fault)
        elif kind in ("node_kill", "node_freeze"):
            self.settle()
            workers = self.workers()
            index = workers[fault.pick % len(workers)]
            node = self.cluster.nodes[index]
            self.seen.add_tree(node.pid)
            tree = [node.pid, *children(node.pid)]  # Ray's workers run in process groups of their own
            if kind == "node_freeze":
                self.frozen = tree
                for pid in tree:
                    with contextlib.suppress(ProcessLookupError):
                        os.kill(pid, signal.SIGSTOP)
                time.sleep(fault.duration_s)
                for pid in tree:
                    with contextlib.suppress(ProcessLookupError):
                        os.kill(pid, signal.SIGCONT)
                self.frozen = []
                fault.injected = True
                fault.detail = f"node {index} ({len(tree)} processes) SIGSTOP for {fault.duration_s:.1f} s, SIGCONT"
                return
            raylets = [p for p in tree if "/raylet" in title(p).split(" ")[0]]
            for pid in raylets:
                os.kill(pid, signal.SIGKILL)
            time.sleep(1.0)
            for pid in tree:  # what is left of that machine
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
            self.cluster.kill_node(index)

            def restart(seconds: float = fault.duration_s) -> None:
                try:
                    time.sleep(seconds)
                    self.cluster.add_workers([WORKER_CPUS])
                    self.seen.add_tree(self.cluster.nodes[-1].pid)
                except BaseException as error:  # raised again by settle
                    self.restart_error = error

            # The node comes back in the background: the storm goes on meanwhile (node faults wait for it).
            self.restarting = threading.Thread(target=restart, daemon=True)
            self.restarting.start()
            fault.injected = True
            fault.detail = (f"node {index} raylet (pid {raylets}) SIGKILL, a node started again "
                            f"{fault.duration_s:.1f} s later")

    def fill_disk(self, fault: Fault) -> None:
        """Fill the run's tmpfs and keep it full (another process's writes: space the run frees by pruning its
        old files is taken again at once) until the driver stops on the full disk, at most 120 s; then free it
        all: the harness resumes the run."""
        ballast: list[Path] = []
        started = time.monotonic()
        while self.driver.process.poll() is None and time.monotonic() - started < 120:
            free = os.statvfs(self.disk)
            if free.f_bavail:
                path = self.disk / f"ballast-{len(ballast)}"
                ballast.append(path)
                with open(path, "wb") as out:
                    with contextlib.suppress(OSError):  # at once: a write loop took seconds
                        os.posix_fallocate(out.fileno(), 0, max(4096, (free.f_bavail - 1) * free.f_frsize))
                    os.lseek(out.fileno(), 0, os.SEEK_END)
                    with contextlib.suppress(OSError):  # ENOSPC: the last pages one by one
                        while True:
                            os.write(out.fileno(), b"\0" * 4096)
            time.sleep(0.02)
        code = self.driver.process.poll()
        how = (f"the driver exited {code} after {time.monotonic() - started:.1f} s" if code is not None
               else "the driver still ran 120 s later")
        written = sum(path.stat().st_size for path in ballast)
        for path in ballast:
            path.unlink()
        # exit 0: the run had written its last rows before the disk was full, so nothing failed (too late)
        fault.injected = code != 0
        fault.detail = f"local disk kept full ({written >> 20} MiB ballast), {how}, space freed"

    # -- the run ------------------------------------------------------------------------------------
    def train(self, output: str, run_id: str, faults: list[Fault], env: dict[str, str]) -> tuple[int, list[str]]:
        """The run, resumed whenever its driver ends without completing it; returns (drivers started,
        notes)."""
        sets = [item for value in overrides(self.args.generations, self.args.max_outage, len(faults))
                for item in ("--set", value)]
        base = [sys.executable, "-m", "mapper_pbt.cli", "train", str(SMOKE), "--output", output]
        pending = list(faults)
        drivers, notes, progress = 0, [], -1
        seen_at: list[float] = []  # when each generation line came (the control: generation_s)
        log = self.work / f"{run_id}.stderr.log"
        while True:
            command = base + (["--resume", run_id] if drivers else ["--run-id", run_id]) + sets
            drivers += 1
            assert drivers <= 3 * len(faults) + 3, f"{run_id}: more than {drivers - 1} drivers; see {log}"
            self.driver = Driver(command, env, log)
            self.seen.add(self.driver.process.pid)
            ending = False  # a fault that ends this driver was injected: no further fault hits it
            while True:
                line = self.driver.lines.get()
                if line is None:
                    break
                match = GEN_LINE.match(line)
                if match and not ending:
                    progress = max(progress, int(match.group(1)))
                    seen_at.append(time.monotonic())
                    while pending and pending[0].generation <= progress and self.driver.process.poll() is None:
                        fault = pending.pop(0)
                        time.sleep(0.0 if fault.kind.startswith("member_") else fault.moment * self.generation_s)
                        self.inject(fault)
                        if not fault.injected:  # its target not seen: at the next generation, after those due
                            fault.generation = progress + 1
                            pending = sorted([*pending, fault], key=lambda f: f.generation)
                            continue
                        print(fault.line(), flush=True)
                        if fault.kind in ENDING and fault.injected:
                            ending = True
                            break
            code = self.driver.wait()
            text = "".join(self.driver.output)
            if code == 0 and f"run {run_id} completed" in text:
                self.settle()
                if not faults and len(seen_at) > 2:
                    self.generation_s = float(sorted(np.diff(seen_at))[(len(seen_at) - 1) // 2])
                return drivers, notes
            notes.append(f"driver {drivers} exited {code}")
            if code != 0 and not any(f.injected and f.kind in ENDING for f in faults):
                tail = log.read_text(errors="replace")[-1500:]
                notes.append(f"unexpected exit: {tail.strip().splitlines()[-1] if tail.strip() else ''}")


def summary_line(seed, faults: list[Fault], report, left: list, completed: bool) -> str:
    """Survived: injected, and the run completed after it (resumed as needed)."""
    injected = [f for f in faults if f.injected]
    survived = len(injected) if completed else 0
    return (f"chaos seed {seed}: faults injected {len(injected)} of {len(faults)}, survived {survived}, "
            f"rows lost {report.lost}, rows doubled {report.doubled}, rows extra {report.extra}, "
            f"rows differing {report.differing}, processes left {len(left)}")


def run(args) -> int:
    from mapper_pbt.results.compare import COMPARED_TABLES, compare_runs

    work = Path(args.work or "/tmp") / f"chaos-{args.seed}-{os.getpid()}"
    work.mkdir(parents=True, exist_ok=True)
    kinds = tuple(args.kinds.split(",")) if args.kinds else LOCAL_KINDS if args.output == "local" else KINDS
    faults = schedule(args.seed, args.faults, args.generations, args.max_outage, kinds, args.max_down)
    seen = Seen()
    started = time.monotonic()
    report, completed, drivers = None, False, 0
    with contextlib.ExitStack() as stack:
        disk = stack.enter_context(tmpfs(args.disk)) if args.output == "local" else None
        server = stack.enter_context(moto_s3())
        for pid in children(os.getpid()):  # moto (and nothing else yet) under this process
            seen.add_tree(pid)
        proxy = TcpProxy(int(server.endpoint.rsplit(":", 1)[1])).start()
        store = dict(server.env, AWS_ENDPOINT_URL=proxy.endpoint)
        bucket = server.make_bucket("chaos")
        runs = f"{bucket}/runs" if disk is None else str(disk / "runs")
        try:
            env = dict(os.environ, **store, RAY_health_check_failure_threshold="10")
            with ray_cluster([WORKER_CPUS, WORKER_CPUS], env=env) as cluster:
                for node in cluster.nodes:
                    seen.add_tree(node.pid)
                storm = Storm(args, cluster, proxy, seen, work, disk)
                driver_env = dict(cluster.env, RAY_ADDRESS=cluster.address)
                try:
                    control_s = time.monotonic()
                    storm.train(runs, "control", [], driver_env)
                    control_s = time.monotonic() - control_s
                    print(f"control run: {args.generations} generations in {control_s:.0f} s, "
                          f"{storm.generation_s:.2f} s a generation", flush=True)
                    try:
                        drivers, notes = storm.train(runs, "chaos", faults, driver_env)
                        completed = True
                    except AssertionError as error:  # the run could not be completed
                        notes, completed = [str(error)], False
                    for note in notes:
                        print(f"note: {note}", flush=True)
                    with exported(store):
                        report = compare_runs(f"{runs}/control", f"{runs}/chaos", COMPARED_TABLES)
                finally:
                    if storm.restarting is not None:
                        storm.restarting.join()
                    if storm.driver is not None and storm.driver.process.poll() is None:  # interrupted
                        end_group(storm.driver.process, grace_s=5)
                    for pid in storm.frozen:
                        with contextlib.suppress(ProcessLookupError):
                            os.kill(pid, signal.SIGCONT)
                    for node in cluster.nodes:
                        if node.poll() is None:
                            seen.add_tree(node.pid)
        finally:
            proxy.stop()
    deadline = time.monotonic() + 60
    while seen.alive() and time.monotonic() < deadline:  # the groups were ended; their members exit
        time.sleep(0.5)
    left = seen.alive()
    for fault in faults:
        if not fault.injected:  # the run ended before it could be
            fault.detail = fault.detail or "never tried: the run completed before its generation's line"
            print(fault.line(), flush=True)
    if report is not None and not report.same:
        print(report.describe(), flush=True)
    if report is None or not report.same or not completed:  # why, from the drivers' own lines (the run's logs)
        log = work / "chaos.stderr.log"
        said = [line for line in (log.read_text(errors="replace").splitlines() if log.is_file() else [])
                if line.startswith(("warning:", "error:"))]
        for line in said[-20:]:
            print(f"driver said: {line[:400]}", flush=True)
    for pid, name in left:
        print(f"left behind: pid {pid} {name[:100]}", flush=True)
    print(f"chaos run: {drivers} driver(s), {time.monotonic() - started:.0f} s in all", flush=True)
    print(summary_line(args.seed, faults, report, left, completed), flush=True)
    return 0 if completed and report.same and not left and all(f.injected for f in faults) else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=0, help="the fault schedule's seed")
    parser.add_argument("--faults", type=int, default=20, help="how many faults to inject")
    parser.add_argument("--generations", type=int, default=24, help="run.max_generations of both runs")
    parser.add_argument("--max-outage", type=float, default=60.0, help="the longest object-store outage (s)")
    parser.add_argument("--max-down", type=float, default=15.0,
                        help="the longest node freeze, and the longest a killed node stays down (s)")
    parser.add_argument("--work", default=None, help="where the drivers' logs go (default /tmp)")
    parser.add_argument("--output", choices=("s3", "local"), default="s3",
                        help="where both runs write: the object store (default) or a local tmpfs (disk_full)")
    parser.add_argument("--disk", default="384m", help="the size of --output local's tmpfs (default 384m)")
    parser.add_argument("--kinds", default=None, help="draw the faults from these kinds only (comma-separated; "
                        "default every kind of the output's)")
    args = parser.parse_args(argv)
    for name in ("faults", "generations"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} = {getattr(args, name)}: expected an integer >= 1")
    if args.generations < 4:
        parser.error(f"--generations = {args.generations}: expected >= 4 (faults fire in generations 1 .. n-3)")
    known = LOCAL_KINDS if args.output == "local" else KINDS
    unknown = [k for k in (args.kinds or "").split(",") if k and k not in known]
    if unknown or (args.kinds is not None and not args.kinds.strip(",")):
        parser.error(f"--kinds = {args.kinds!r}: expected a comma-separated subset of {', '.join(known)} "
                     f"(with --output {args.output})")
    if not 5.0 <= args.max_outage <= 600.0:
        parser.error(f"--max-outage = {args.max_outage:g}: expected 5 to 600 seconds")
    if not 5.0 <= args.max_down <= 600.0:
        parser.error(f"--max-down = {args.max_down:g}: expected 5 to 600 seconds")
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
