"""``mapper-pbt train CONFIG``: one training run on Ray, from the command line or under ``ray job submit``.

    config  = load_config(CONFIG, --set ...)
    run_id  = --resume | --run-id | $RAY_JOB_SUBMISSION_ID (under `ray job submit`) | a timestamp
    run_dir = (--output | run.output) / run_id; checked writable (a probe file) before Ray starts
    the run directory's lease (mapper_pbt.lock): a second train or --resume of a live run is refused, a dead
        run's lease is taken over
    --resume: validate first (latest.json, the coordinator's and every member's checkpoint file load, every
        kept Parquet file is readable: a named error, nothing deleted); then results.truncate_after(latest
        complete generation) and checkpoint.remove_after(it), so no row is written twice; a member that the
        latest checkpoint does not hold restarts from its older one, its rows after it removed (a note says so)
    write the `run` manifest (status running); connect to Ray (--address | RAY_ADDRESS | embedded local)
    launch the members and the coordinator (mapper_pbt.remote); one coordinator step per generation,
        a progress line after each
    the manifest again, with the end time and the status: completed, stopped or failed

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
import json
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from . import checkpoint, results
from .config import Config, load_config
from .errors import ConfigError, MapperError
from .files import WriteError, check_writable
from .lock import RunLock

_RUN_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.:+-]*")


class TrainError(MapperError, RuntimeError):
    """The run cannot start or continue (run directory taken, nothing to resume, run id unusable)."""


def check_config(config: Config) -> None:
    """Cross-field rules of a training run that the config tree alone does not state."""
    if config.run.algorithm == "a3c" and config.population.size != 1:
        raise ConfigError(f"population.size = {config.population.size}: run.algorithm 'a3c' trains one "
                          "shared network; expected 1")


def submission_id(environ: Mapping[str, str]) -> str | None:
    """The ``ray job submit`` submission id of this driver, if it runs under one.

    ``RAY_JOB_SUBMISSION_ID`` when set; else the job supervisor's ``RAY_JOB_CONFIG_JSON_ENV_VAR``, whose
    metadata carries ``job_submission_id`` (Ray 2.x sets no dedicated variable)."""
    if environ.get("RAY_JOB_SUBMISSION_ID"):
        return environ["RAY_JOB_SUBMISSION_ID"]
    try:
        metadata = json.loads(environ.get("RAY_JOB_CONFIG_JSON_ENV_VAR", "{}")).get("metadata") or {}
    except (json.JSONDecodeError, AttributeError):
        return None
    value = metadata.get("job_submission_id") if isinstance(metadata, dict) else None
    return str(value) if value else None


def choose_run_id(args: argparse.Namespace, environ: Mapping[str, str] | None = None) -> str:
    """--resume, else --run-id, else the ray job submission id, else a timestamp."""
    environ = os.environ if environ is None else environ
    if args.resume and args.run_id and args.resume != args.run_id:
        raise TrainError(f"--run-id {args.run_id!r} and --resume {args.resume!r}: expected one run id")
    run_id = args.resume or args.run_id or submission_id(environ) or time.strftime("%Y%m%d-%H%M%S")
    if not _RUN_ID.fullmatch(run_id) or ".." in run_id:
        raise TrainError(f"run id {run_id!r}: expected letters, digits and '_', '.', ':', '+', '-' (a "
                         "directory name), starting with a letter or digit")
    return run_id


def git_revision() -> str | None:
    """HEAD of the checkout this package runs from; None outside git (e.g. a `ray job` working dir)."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent,
                             capture_output=True, text=True, timeout=5, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    revision = out.stdout.strip()
    return revision if out.returncode == 0 and revision else None


def warm_kernels(config: Config) -> None:
    """Compile (or load) the world's numba kernels once in the driver, so the members of this node find
    them in the on-disk cache instead of all compiling at once."""
    from .world import BatchedWorld

    world = BatchedWorld(config.stage_env(0), num_worlds=1, seed=0)
    world.reset()
    world.step(np.zeros(world.num_agents, dtype=np.int64))


def resume_command(args: argparse.Namespace, run_id: str) -> str:
    """The exact command line that continues this run."""
    parts = ["mapper-pbt", "train", str(args.config), "--resume", run_id]
    for flag in ("output", "address"):
        if getattr(args, flag, None):
            parts += [f"--{flag}", str(getattr(args, flag))]
    for override in args.overrides:
        parts += ["--set", override]
    return shlex.join(parts)


def _check_new_run_dir(run_dir: Path, run_id: str, resume: bool, command: str) -> None:
    if not resume:
        try:
            taken = run_dir.is_dir() and any(run_dir.iterdir())
        except OSError:
            taken = False  # unreadable: check_writable names the path and the cause
        if taken:
            raise TrainError(f"run directory {str(run_dir)!r} exists; expected a new run id (--run-id), or "
                             f"continue it with: {command}")
    elif not run_dir.is_dir():
        raise TrainError(f"--resume {run_id!r}: no run directory {str(run_dir)!r}")


def _prepare_run_dir(run_dir: Path, run_id: str, resume: bool, config: Config | None = None,
                     say: Any = print) -> dt.datetime | None:
    """On resume: validate what the run will read, then truncate it; return the original start time."""
    if not resume:
        return None
    members = range(config.population.size) if config is not None else ()
    latest, fallbacks = checkpoint.check_resumable(run_dir, members)
    results.check_files(run_dir, up_to=latest)
    manifest = results.read(run_dir, "run")
    # Everything read is valid: now remove what the resumed run writes again.
    for member_id, generation in sorted(fallbacks.items()):
        later = range(generation + 1, (latest or 0) + 1)
        removed = results.remove_writer_rows(run_dir, f"member-{member_id}", later)
        if generation < 0 and not removed:
            continue
        start = f"its checkpoint of generation {generation}" if generation >= 0 else "scratch"
        say(f"note: member {member_id} is not in the checkpoint of generation {latest}; it restarts from {start}"
            + (f", and its {len(removed)} result files of generations {list(later)} were removed to match"
               if removed else ""))
    results.truncate_after(run_dir, -1 if latest is None else latest)
    checkpoint.remove_after(run_dir, latest)
    if len(manifest):
        return manifest["start_time"].iloc[0].to_pydatetime()
    return None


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


def main_train(args: argparse.Namespace) -> int:
    """The ``train`` command (see the module doc); returns the exit status."""
    config = load_config(args.config, args.overrides)
    check_config(config)
    run_id = choose_run_id(args)
    output = Path(args.output or config.run.output)
    run_dir = output / run_id
    resume = args.resume is not None
    command = resume_command(args, run_id)
    _check_new_run_dir(run_dir, run_id, resume, command)
    check_writable(run_dir)
    lock = RunLock(run_dir)
    note = lock.acquire()
    try:
        if note is not None:
            print(f"note: {note}", file=sys.stderr, flush=True)
        return _run(args, config, run_id, run_dir, resume, command)
    finally:
        lock.release()


def _warn(message: str) -> None:
    print(f"warning: {message}", file=sys.stderr, flush=True)


def _warn_left_out(summary: Mapping[str, Any]) -> None:
    generation = summary.get("generation")
    for member_id, reason in sorted(summary.get("failures", {}).items()):
        _warn(f"generation {generation}: member {member_id} left out ({reason})")
    for member_id, reason in sorted(summary.get("checkpoint_failures", {}).items()):
        _warn(f"generation {generation}: member {member_id} left out of the checkpoint ({reason})")


def _run(args: argparse.Namespace, config: Config, run_id: str, run_dir: Path, resume: bool, command: str) -> int:
    note = lambda text: print(text, file=sys.stderr, flush=True)  # noqa: E731
    start_time = _prepare_run_dir(run_dir, run_id, resume, config, note) or dt.datetime.now(dt.UTC)
    writer = results.ResultWriter(run_dir, run_id, "driver")
    manifest = dict(config_json=config.model_dump_json(), start_time=start_time, git_revision=git_revision())
    writer.write_manifest(status="running", **manifest)
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, flush=True))

    from . import remote

    embedded = remote.connect(args.address, num_cpus=remote.required_cpus(config))
    status, code, job = "failed", 1, None
    started = time.perf_counter()
    try:
        warm_kernels(config)
        job = remote.launch(config, run_dir, run_id)
        pop = config.population
        say(f"run {run_id}: {config.run.algorithm}, population {pop.size}, {pop.worlds_per_worker} worlds "
            f"per worker, {pop.num_rollout_workers or 'in-process'} rollout workers, K = "
            f"{config.evolution.interval_episodes}, stages {[s.name for s in config.curriculum]}; results in "
            f"{run_dir}" + (" (resumed)" if resume else ""))
        with _Signals() as signals:
            while True:
                summary = job.step(lambda: signals.received is not None)
                say(summary["progress"])
                _warn_left_out(summary)
                if summary.get("stopped") or signals.received is not None:
                    status = "stopped"
                    code = 130 if signals.received == signal.SIGINT else 143
                    break
                if summary.get("done"):
                    status, code = "completed", 0
                    say(f"run {run_id} completed in {time.perf_counter() - started:.1f} s: "
                        f"{summary.get('done_reason', '')}")
                    break
    except KeyboardInterrupt:
        status, code = "stopped", 130
    except MapperError as error:  # a failed write, a dead coordinator: one line with the way back
        raise TrainError(f"{error}; the run stopped (status failed); continue with: {command}") from None
    finally:
        if job is not None:
            job.close()
        try:
            writer.write_manifest(status=status, end_time=dt.datetime.now(dt.UTC), **manifest)
        except WriteError:
            if status != "failed":
                raise
        if embedded:
            remote.disconnect()
    if status == "stopped":
        say(f"run {run_id} stopped; continue with: {command}")
    return code
