"""``mapper-pbt train CONFIG``: one training run on Ray, from the command line or under ``ray job submit``.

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
import json
import os
import shlex
import signal
import subprocess
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .. import run_ids
from ..config import Config, load_config
from ..errors import MapperError
from ..results import tables as results
from ..results.files import WriteError, check_writable
from ..results.lock import RunLock
from ..results.storage import Location, location, set_retry_limit
from .seam import GenerationSummary


class TrainError(MapperError, RuntimeError):
    """The run cannot start or continue (run directory taken, nothing to resume, run id unusable)."""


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
    if not run_ids.is_valid(run_id):
        raise TrainError(f"run id {run_id!r}: expected {run_ids.EXPECTED}")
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


def machine() -> dict[str, Any]:
    """This machine, for the budget: host name, CPU model, logical cores, platform, whether bf16 is native."""
    import platform
    import socket

    model = platform.processor() or None
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    from ..learning.learner import bf16_supported

    return {"hostname": socket.gethostname(), "cpu_model": model, "cpu_count": os.cpu_count(),
            "platform": platform.platform(), "bf16_native": bf16_supported()}


def describe_network(weights: Mapping[str, Any], image_shape: Any) -> str:
    image = "x".join(map(str, image_shape))
    total = sum(int(np.prod(np.shape(v))) for v in weights.values())
    return f"image {image}, {len(weights)} tensors, {total:,} parameters"


def initial_weights(spec: str, config: Config) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The weights ``--init-from spec`` names and the record of where they came from; TrainError (one line
    naming both networks) when they do not fit this run's network."""
    from ..learning import policies
    from ..learning.learner import Policy
    from ..learning.policy_io import load_checkpoint, weights_digest

    ckpt = load_checkpoint(spec)
    target = Policy(config.model, config.env.observation.image_shape, channels_last=False).get_weights()
    source = ckpt.weights
    differs = sorted(set(target) ^ set(source)) or [name for name in target
                                                    if tuple(np.shape(source[name])) != tuple(target[name].shape)]
    if differs or tuple(ckpt.image_shape) != tuple(config.env.observation.image_shape):
        first = differs[0] if differs else None

        def shape(w: Mapping[str, Any]) -> str:
            return "absent" if first not in w else "x".join(map(str, np.shape(w[first])))

        detail = f"; first difference {first}: {shape(source)} vs {shape(target)}" if first else ""
        ours = describe_network(target, config.env.observation.image_shape)
        raise TrainError(f"--init-from {spec!r}: network shapes differ: the source's "
                         f"{describe_network(source, ckpt.image_shape)} vs this run's {ours}{detail}; "
                         "expected the same model and observation config")
    shipped = policies.find(spec)
    manifest = policies.read_manifest(shipped) if shipped is not None else {}
    kind = "policy" if shipped is not None else ("run" if location(spec).is_dir() else "checkpoint")
    origin, budget = policies.init_source(ckpt, manifest if shipped is not None else None)
    record = {"spec": str(spec), "kind": kind,
              "name": shipped.name if shipped is not None else None, "path": str(ckpt.path.resolve()),
              "run_dir": None if ckpt.run_dir is None else str(ckpt.run_dir.resolve()),
              "generation": ckpt.generation, "member_id": ckpt.member_id,
              "source": origin, "method": manifest.get("method"), "budget": budget,
              "weights_digest": weights_digest(ckpt.weights),  # which weights, wherever they are stored
              "trained_acting": dict(ckpt.trained_acting) if ckpt.trained_acting is not None else None}
    for key in ("observation.trajectory", "guidance.enabled"):
        section, field = key.split(".")
        trained = getattr(getattr(ckpt.config.env, section), field)
        wanted = getattr(getattr(config.env, section), field)
        if trained != wanted:
            print(f"warning: --init-from {spec!r} was trained with env.{key} = {trained}, this run has {wanted}",
                  file=sys.stderr, flush=True)
    return {name: np.asarray(value) for name, value in source.items()}, record


def run_budget(run_dir: Location, previous: Mapping[str, Any] | None, session: Mapping[str, Any]) -> dict[str, Any]:
    """What the run has cost so far: agent-steps (every member's own counter, summed), completed generations,
    the run's wall time over every session (the coordinator's clock), episodes, and each session's machine."""
    from ..learning import checkpoint

    updates = results.read(run_dir, "updates")
    agent_steps = int(updates.groupby("member_id")["env_steps"].max().sum()) if len(updates) else 0
    episodes = int(len(results.read(run_dir, "episodes")))
    latest = checkpoint.latest_complete(run_dir)
    wall_time_s = None
    if latest is not None and checkpoint.coordinator_path(run_dir, latest).is_file():
        wall_time_s = float(checkpoint.load_coordinator(run_dir, latest).get("elapsed_s", 0.0))
    sessions = [*((previous or {}).get("sessions") or []), dict(session)]
    return {"agent_steps": agent_steps, "generations": 0 if latest is None else latest + 1, "episodes": episodes,
            "wall_time_s": wall_time_s,
            "session_wall_s": round(sum(float(s.get("wall_s") or 0.0) for s in sessions), 3),
            "machine": dict(session.get("machine") or {}), "sessions": sessions}


def _previous_manifest(run_dir: Location) -> dict[str, Any]:
    manifest = results.read(run_dir, "run")
    if not len(manifest):
        return {}
    row = manifest.iloc[0]
    return {key: json.loads(row[key]) for key in ("init_from_json", "budget_json")
            if isinstance(row.get(key), str) and row[key]}


def warm_kernels(config: Config) -> None:
    """Compile (or load) the world's numba kernels once in the driver, so the members of this node find
    them in the on-disk cache instead of all compiling at once."""
    from ..world.batched import BatchedWorld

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


def _check_new_run_dir(run_dir: Location, run_id: str, resume: bool, command: str) -> None:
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


def _check_resumable(run_dir: Location, config: Config | None = None) -> tuple[int | None, dict[int, int], Any]:
    """What a resume reads, validated without writing anything (before Ray starts, so a bad run directory
    is a named error at once): latest.json and the checkpoint files load, every kept Parquet file is readable.
    Returns (latest complete generation, fallbacks, the run manifest)."""
    from ..learning import checkpoint

    members = range(config.population.size) if config is not None else ()
    latest, fallbacks = checkpoint.check_resumable(run_dir, members)
    results.check_files(run_dir, up_to=latest)
    return latest, fallbacks, results.read(run_dir, "run")


def _prepare_run_dir(run_dir: Location, run_id: str, resume: bool, config: Config | None = None,
                     say: Any = print, checked: tuple[int | None, dict[int, int], Any] | None = None
                     ) -> dt.datetime | None:
    """On resume: validate what the run will read (or take ``checked``, what :func:`_check_resumable` found
    under this run's lease), then truncate it; return the original start time."""
    if not resume:
        return None
    from ..learning import checkpoint

    latest, fallbacks, manifest = checked if checked is not None else _check_resumable(run_dir, config)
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
    if latest is not None and config is not None and config.run.compact_results:
        results.compact(run_dir, latest)  # a run that died between marking it complete and compacting it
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
    from ..world.preflight import check_config as preflight

    config = load_config(args.config, args.overrides)
    set_retry_limit(config.run.storage_retry_s)
    preflight(config)  # maps, task placement, the run's rules: before the run directory, the lease or Ray
    run_id = choose_run_id(args)
    output = location(args.output or config.run.output)
    run_dir = output / run_id
    resume = args.resume is not None
    init_from = getattr(args, "init_from", None)
    if init_from and resume:
        raise TrainError(f"--init-from {init_from!r} and --resume {args.resume!r}: a resumed run continues from its "
                         "own checkpoint (and its recorded initial weights); expected one of them")
    init = initial_weights(init_from, config) if init_from else None
    command = resume_command(args, run_id)
    _check_new_run_dir(run_dir, run_id, resume, command)
    check_writable(run_dir)
    lock = RunLock(run_dir)
    note = lock.acquire()
    try:
        if note is not None:
            print(f"note: {note}", file=sys.stderr, flush=True)
        # A resume's files are validated before Ray starts (nothing is written or removed yet): a damaged run
        # directory is one named error without paying for a Ray start.
        checked = _check_resumable(run_dir, config) if resume else None
        from . import remote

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


def _run(args: argparse.Namespace, config: Config, run_id: str, run_dir: Location, resume: bool, command: str,
         init: Any = None, embedded: bool = False, checked: Any = None) -> int:
    from . import remote

    try:
        return _run_connected(args, config, run_id, run_dir, resume, command, init, embedded, checked)
    finally:
        if embedded:
            remote.disconnect()


def _run_connected(args: argparse.Namespace, config: Config, run_id: str, run_dir: Location, resume: bool,
                   command: str, init: Any, embedded: bool, checked: Any = None) -> int:
    note = lambda text: print(text, file=sys.stderr, flush=True)  # noqa: E731
    start_time = _prepare_run_dir(run_dir, run_id, resume, config, note, checked) or dt.datetime.now(dt.UTC)
    previous = _previous_manifest(run_dir) if resume else {}
    if init is not None:
        import torch

        from ..learning import checkpoint

        tensors = {name: torch.from_numpy(value.copy()) for name, value in init[0].items()}
        checkpoint.save_state(checkpoint.initial_weights_path(run_dir), tensors)
    writer = results.ResultWriter(run_dir, run_id, "driver")
    manifest = dict(config_json=config.model_dump_json(), start_time=start_time, git_revision=git_revision(),
                    init_from_json=init[1] if init is not None else previous.get("init_from_json"))
    writer.write_manifest(status="running", budget_json=previous.get("budget_json"), **manifest)
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, flush=True))

    from . import remote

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
        say(f"run {run_id}: {config.run.algorithm}, population {pop.size}, {pop.worlds_per_worker} worlds "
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
