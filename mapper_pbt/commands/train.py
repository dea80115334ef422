"""``mapper-pbt train CONFIG``: one training run on Ray, from the command line or under ``ray job submit``. The
run's parts below the coordinator (run id, run directory, resume, initial weights, budget) are
:mod:`mapper_pbt.population.train`; this module drives them, the generations and the progress lines.

    config  = load_config(CONFIG, --set ...)
    run_id  = --resume | --run-id | $RAY_JOB_SUBMISSION_ID (under `ray job submit`) | a timestamp
    run_dir = (--output | run.output) / run_id; checked writable (a probe file) before Ray starts
    the run directory's lease (mapper_pbt.results.lock): a second train or --resume of a live run is refused, a dead
        run's lease is taken over
    --resume: validate first, before Ray starts (latest.json, the coordinator's and every member's checkpoint
        file load, every kept Parquet file is readable: a named error, nothing deleted); then, connected to
        Ray, results.truncate_after(latest complete generation) and checkpoint.remove_after(it), so no row is
        written twice; a member that the latest checkpoint does not hold restarts from its older one, its rows
        after it removed (a note says so)
    --init-from POLICY_OR_RUN: its weights (checked against this run's network) -> <run>/init/weights.pt,
        which every member without a checkpoint loads (checkpoint.initial_weights_path)
    write the `run` manifest (status running; init_from_json: where the weights came from); connect to Ray
        (--address | RAY_ADDRESS | embedded local)
    launch the members and the coordinator (mapper_pbt.population.remote); one coordinator step per generation,
        a progress line after each
    the manifest again, with the end time, the status (completed, stopped or failed) and the budget
        (budget_json: agent-steps, generations, wall time, and each session's machine)

A run directory copied from another machine (a checkpoint committed to the repository, say) continues
with ``--resume RUN_ID --output <the directory holding it>``: nothing in it names the old machine's paths.

Failures are one line ``error: ...`` (exit 2): a write that fails (disk full, read-only: the path and the
cause) or a dead coordinator stop the run, and the line ends with the exact ``--resume`` command. A member
left out of a generation or of a checkpoint prints a ``warning:`` line saying why.

Ctrl-C or SIGTERM (``ray job stop`` sends it): the running generation's members stop after their current
update and flush their rows, the coordinator flushes, the manifest says 'stopped', and the command exits
(status 130 for SIGINT, 143 for SIGTERM). The checkpoint of the last complete generation, written when
that generation ended, is the point ``--resume`` continues from; the interrupted generation's rows stay
on disk for inspection and are removed by the resume. A second signal exits at once.

``run.algorithm: a3c`` (the PRIMAL* baseline): the same run with one member whose rollout workers feed
it batches asynchronously and no selection (population.size must be 1).
"""

from __future__ import annotations

import argparse
import datetime as dt
import shlex
import signal
import sys
import time
from collections.abc import Mapping
from typing import Any

from ..config import Config, load_config
from ..errors import MapperError
from ..population.seam import GenerationSummary
from ..population.train import (
    TrainError,
    check_new_run_dir,
    check_resumable,
    choose_run_id,
    git_revision,
    initial_weights,
    machine,
    prepare_run_dir,
    previous_manifest,
    run_budget,
    warm_kernels,
)
from ..results import tables as results
from ..results.files import WriteError, check_writable
from ..results.lock import RunLock
from ..results.run_dir import RunDir
from ..results.storage import set_retry_limit


def resume_command(args: argparse.Namespace, run_id: str) -> str:
    """The exact command line that continues this run."""
    parts = ["mapper-pbt", "train", str(args.config), "--resume", run_id]
    for flag in ("output", "address"):
        if getattr(args, flag, None):
            parts += [f"--{flag}", str(getattr(args, flag))]
    for override in args.overrides:
        parts += ["--set", override]
    return shlex.join(parts)


class _Signals:
    """SIGINT / SIGTERM set a flag the driver polls; a second one raises KeyboardInterrupt."""

    def __init__(self) -> None:
        self.received: int | None = None
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> _Signals:
        for number in (signal.SIGINT, signal.SIGTERM):
            try:
                self._previous[number] = signal.signal(number, self._handle)
            except ValueError:  # not the main thread: leave signals alone
                pass
        return self

    def _handle(self, number: int, frame: Any) -> None:
        if self.received is not None:
            raise KeyboardInterrupt
        self.received = number
        print(f"\n{signal.Signals(number).name}: stopping after the members' current update "
              "(again to exit at once)", file=sys.stderr, flush=True)

    def __exit__(self, *exc_info: object) -> None:
        for number, handler in self._previous.items():
            signal.signal(number, handler)


def main(args: argparse.Namespace) -> int:
    """``mapper-pbt train CONFIG ...`` (the module doc); the exit status."""
    from ..world.preflight import check_config as preflight

    config = load_config(args.config, args.overrides)
    set_retry_limit(config.run.storage_retry_s)
    preflight(config)  # maps, task placement, the run's rules: before the run directory, the lease or Ray
    run_id = choose_run_id(args)
    run_dir = RunDir.under(args.output or config.run.output, run_id)  # every path of the run, built once
    resume = args.resume is not None
    init_from = getattr(args, "init_from", None)
    if init_from and resume:
        raise TrainError(f"--init-from {init_from!r} and --resume {args.resume!r}: a resumed run continues from its "
                         "own checkpoint (and its recorded initial weights); expected one of them")
    init = initial_weights(init_from, config) if init_from else None
    command = resume_command(args, run_id)
    check_new_run_dir(run_dir, run_id, resume, command)
    check_writable(run_dir.root)
    lock = RunLock(run_dir)
    note = lock.acquire()
    try:
        if note is not None:
            print(f"note: {note}", file=sys.stderr, flush=True)
        # A resume's files are validated before Ray starts (nothing is written or removed yet): a damaged run
        # directory is one named error without paying for a Ray start.
        checked = check_resumable(run_dir, config) if resume else None
        from ..population import remote

        # Ray before anything is written: a cluster that cannot be reached (or an embedded Ray that does not
        # start) leaves the run directory as it was, so the same --run-id or --resume works afterwards.
        embedded = remote.connect(args.address, num_cpus=remote.required_cpus(config))
        try:
            remote.check_cluster(config)
        except BaseException:
            if embedded:
                remote.disconnect()
            raise
        return _run(args, config, run_id, run_dir, resume, command, init, embedded, checked)
    finally:
        lock.release()


def _warn(message: str) -> None:
    print(f"warning: {message}", file=sys.stderr, flush=True)


def _warn_left_out(summary: GenerationSummary) -> None:
    generation = summary.generation
    for member_id, reason in sorted(summary.failures.items()):
        _warn(f"generation {generation}: member {member_id} left out ({reason})")
    for member_id, reason in sorted(summary.checkpoint_failures.items()):
        _warn(f"generation {generation}: member {member_id} left out of the checkpoint ({reason})")


def _note_moves(job: Any, placed: Mapping[int, str], generation: Any, timeout_s: float = 30.0) -> dict[int, str]:
    """After a generation: a ``note:`` line for each member that now runs on another node (restarted there
    after its node was lost) or does not answer; returns the new placement."""
    if not placed:
        return dict(placed)
    try:
        nodes = job.placement(timeout_s)
    except Exception:  # some member is not back (yet): say which, keep the old placement for the others
        print(f"note: generation {generation}: not every member answered where it runs (a node lost?)",
              file=sys.stderr, flush=True)
        return dict(placed)
    now = {member: node for node, members in nodes.items() for member in members}
    for member, node in sorted(now.items()):
        if placed.get(member) not in (None, node):
            print(f"note: generation {generation}: member {member} moved from node {placed[member][:8]} to node "
                  f"{node[:8]} (restarted there from its files)", file=sys.stderr, flush=True)
    return now


def _run(args: argparse.Namespace, config: Config, run_id: str, run_dir: RunDir, resume: bool, command: str,
         init: Any = None, embedded: bool = False, checked: Any = None) -> int:
    from ..population import remote

    try:
        return _run_connected(args, config, run_id, run_dir, resume, command, init, embedded, checked)
    finally:
        if embedded:
            remote.disconnect()


def _run_connected(args: argparse.Namespace, config: Config, run_id: str, run_dir: RunDir, resume: bool,
                   command: str, init: Any, embedded: bool, checked: Any = None) -> int:
    note = lambda text: print(text, file=sys.stderr, flush=True)  # noqa: E731
    start_time = prepare_run_dir(run_dir, run_id, resume, config, note, checked) or dt.datetime.now(dt.UTC)
    previous = previous_manifest(run_dir) if resume else {}
    if init is not None:
        import torch

        from ..learning import checkpoint

        tensors = {name: torch.from_numpy(value.copy()) for name, value in init[0].items()}
        checkpoint.save_state(run_dir.initial_weights, tensors)
    writer = results.ResultWriter(run_dir, run_id, "driver")
    manifest = dict(config_json=config.model_dump_json(), start_time=start_time, git_revision=git_revision(),
                    init_from_json=init[1] if init is not None else previous.get("init_from_json"))
    writer.write_manifest(status="running", budget_json=previous.get("budget_json"), **manifest)
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, flush=True))

    from ..population import remote

    status, code, job = "failed", 1, None
    started = time.perf_counter()
    session_start = dt.datetime.now(dt.UTC)
    cluster_cpus = remote.cluster_cpus()
    try:
        warm_kernels(config)
        job = remote.launch(config, run_dir, run_id)
        placed: dict[int, str] = {}
        try:
            nodes = job.placement(config.population.member_timeout_s)
            placed = {member: node for node, members in nodes.items() for member in members}
            say(f"placement: {len(job.members)} members on {len(nodes)} node(s): "
                + "; ".join(f"node {node[:8]} {members}" for node, members in nodes.items()))
        except Exception as error:  # a member that cannot start is reported by its generation, not here
            say(f"placement: not known ({type(error).__name__})")
        pop = config.population
        hosting = f" ({pop.members_per_actor} per actor)" if pop.members_per_actor > 1 else ""
        say(f"run {run_id}: {config.run.algorithm}, population {pop.size}{hosting}, {pop.worlds_per_worker} worlds "
            f"per worker, {pop.num_rollout_workers or 'in-process'} rollout workers, K = "
            f"{config.evolution.interval_episodes}, stages {[s.name for s in config.curriculum]}; results in "
            f"{run_dir}" + (" (resumed)" if resume else ""))
        with _Signals() as signals:
            while True:
                summary = job.step(lambda: signals.received is not None)
                say(summary.progress)
                _warn_left_out(summary)
                placed = _note_moves(job, placed, summary.generation)
                if summary.stopped or signals.received is not None:
                    status = "stopped"
                    code = 130 if signals.received == signal.SIGINT else 143
                    break
                if summary.done:
                    status, code = "completed", 0
                    say(f"run {run_id} completed in {time.perf_counter() - started:.1f} s: {summary.done_reason}")
                    break
    except KeyboardInterrupt:
        status, code = "stopped", 130
    except MapperError as error:  # a failed write, a dead coordinator: one line with the way back
        raise TrainError(f"{error}; the run stopped (status failed); continue with: {command}") from None
    finally:
        if job is not None:
            job.close()
        end_time = dt.datetime.now(dt.UTC)
        session = {"machine": machine(), "cluster_cpus": cluster_cpus, "start": session_start.isoformat(),
                   "end": end_time.isoformat(), "wall_s": round(time.perf_counter() - started, 3), "status": status,
                   "resumed": resume}
        try:
            budget = run_budget(run_dir, previous.get("budget_json"), session)
        except MapperError as error:  # the budget must not hide the run's own outcome
            budget = {"error": str(error), "sessions": [session]}
        try:
            writer.write_manifest(status=status, end_time=end_time, budget_json=budget, **manifest)
        except WriteError:
            if status != "failed":
                raise
    if status == "stopped":
        say(f"run {run_id} stopped; continue with: {command}")
    return code
