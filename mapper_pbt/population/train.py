"""What a training run needs beyond its coordinator, for ``mapper-pbt train`` (:mod:`mapper_pbt.commands.train`,
whose doc gives the run's whole sequence) and the tests: the run id (:func:`choose_run_id`), the run directory
checked new (:func:`check_new_run_dir`) or resumable (:func:`check_resumable`, which reads without writing) and
prepared for a resume (:func:`prepare_run_dir`: the rows and checkpoints after the latest complete generation
removed), the ``--init-from`` weights checked against the run's network (:func:`initial_weights`), the world's
kernels compiled once in the driver (:func:`warm_kernels`), and the run's budget (:func:`run_budget`, with the
session's :func:`machine`).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import subprocess
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .. import run_ids
from ..config import Config
from ..errors import MapperError
from ..results import tables as results
from ..results.run_dir import RunDir, RunDirLike
from ..results.storage import location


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


def run_budget(run_dir: RunDirLike, previous: Mapping[str, Any] | None, session: Mapping[str, Any]) -> dict[str, Any]:
    """What the run has cost so far: agent-steps (every member's own counter, summed), completed generations,
    the run's wall time over every session (the coordinator's clock), episodes, and each session's machine."""
    from ..learning import checkpoint

    updates = results.read(run_dir, "updates")
    agent_steps = int(updates.groupby("member_id")["env_steps"].max().sum()) if len(updates) else 0
    episodes = int(len(results.read(run_dir, "episodes")))
    latest = checkpoint.latest_complete(run_dir)
    wall_time_s = None
    if latest is not None and RunDir.of(run_dir).coordinator(latest).is_file():
        wall_time_s = float(checkpoint.load_coordinator(run_dir, latest).get("elapsed_s", 0.0))
    sessions = [*((previous or {}).get("sessions") or []), dict(session)]
    return {"agent_steps": agent_steps, "generations": 0 if latest is None else latest + 1, "episodes": episodes,
            "wall_time_s": wall_time_s,
            "session_wall_s": round(sum(float(s.get("wall_s") or 0.0) for s in sessions), 3),
            "machine": dict(session.get("machine") or {}), "sessions": sessions}


def previous_manifest(run_dir: RunDirLike) -> dict[str, Any]:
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


def check_new_run_dir(run_dir: RunDirLike, run_id: str, resume: bool, command: str) -> None:
    run_dir = RunDir.of(run_dir)
    if not resume:
        try:
            taken = run_dir.is_dir() and any(run_dir.root.iterdir())
        except OSError:
            taken = False  # unreadable: check_writable names the path and the cause
        if taken:
            raise TrainError(f"run directory {str(run_dir)!r} exists; expected a new run id (--run-id), or "
                             f"continue it with: {command}")
    elif not run_dir.is_dir():
        raise TrainError(f"--resume {run_id!r}: no run directory {str(run_dir)!r}")


def check_resumable(run_dir: RunDirLike, config: Config | None = None) -> tuple[int | None, dict[int, int], Any]:
    """What a resume reads, validated without writing anything (before Ray starts, so a bad run directory
    is a named error at once): latest.json and the checkpoint files load, every kept Parquet file is readable.
    Returns (latest complete generation, fallbacks, the run manifest)."""
    from ..learning import checkpoint

    members = range(config.population.size) if config is not None else ()
    latest, fallbacks = checkpoint.check_resumable(run_dir, members)
    results.check_files(run_dir, up_to=latest)
    return latest, fallbacks, results.read(run_dir, "run")


def prepare_run_dir(run_dir: RunDirLike, run_id: str, resume: bool, config: Config | None = None,
                     say: Any = print, checked: tuple[int | None, dict[int, int], Any] | None = None
                     ) -> dt.datetime | None:
    """On resume: validate what the run will read (or take ``checked``, what :func:`check_resumable` found
    under this run's lease), then truncate it; return the original start time."""
    if not resume:
        return None
    from ..learning import checkpoint

    latest, fallbacks, manifest = checked if checked is not None else check_resumable(run_dir, config)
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
