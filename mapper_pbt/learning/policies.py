"""Shipped policies: trained networks under ``policies/<name>/``, found by name, exported from runs, and
acting on the observation dicts of :func:`mapper_pbt.env.parallel_env`.

Layout (one directory per policy, a few MB in all)::

    policies/<name>/weights.pt       the network's state dict {parameter name: tensor}, nothing else
                                     (``torch.load(path, weights_only=True)`` loads it)
    policies/<name>/manifest.json    how it was trained: config, git revision, seeds, generation, member,
                                     agent-steps, wall time, machine, where the run's weights came from

The names of the paper's methods and of this project's generalising policy are reserved (:data:`SHIPPED`:
``mapper``, ``mapper-no-traj``, ``mapper-no-guid``, ``primal-star``, ``mapper-general``); any other
``policies/<name>/`` holding both files is found too.

Where ``policies/`` is (:func:`policies_root`): ``$MAPPER_PBT_POLICIES`` when set, else the ``policies/``
directory beside the package, i.e. the source checkout that ``pip install -e .`` (``make setup``) installs.
A wheel does not carry the weights (the same choice as the ``analysis/`` notebooks): point
``MAPPER_PBT_POLICIES`` at a copy of ``policies/``.

Call sequence::

    path = export(RUN_DIR, "mapper")               # mapper-pbt policy export RUN_DIR --name mapper
    policy = load_policy("mapper", seed=0)         # a shipped name, a policy dir, a run dir or a checkpoint
    actions = policy.act(observations)             # {agent: action}: one forward over every agent given

A policy samples its actions by default, as the paper's stochastic policy does (acting greedily costs a
lot of success here, see ``mapper-pbt eval --greedy``); ``greedy=True`` takes the argmax instead.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import os
import shutil
import uuid
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..config import EnvConfig, validate
from ..errors import MapperError
from ..results import tables as results
from ..seeds import action_rng
from . import acting, checkpoint
from .policy_dirs import (  # noqa: F401 (the names users and commands import from here, as before)
    MANIFEST_FILE,
    MANIFEST_VERSION,
    METHODS,
    NAME,
    SHIPPED,
    WEIGHTS_FILE,
    PolicyError,
    available,
    find,
    is_name,
    is_policy_dir,
    known_names,
    policies_root,
    read_manifest,
)
from .policy_io import PolicyCheckpoint, check_compatible, load_checkpoint, load_policy_checkpoint  # noqa: F401


# ---------------------------------------------------------------------- export
def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def run_manifest(run_dir: Path | None) -> dict[str, Any]:
    """A run directory's manifest as a dict: ``run_id``, ``git_revision``, ``status``, start and end times, and the
    decoded ``package_versions``, ``budget`` and ``init_from`` records where the run wrote them; ``{}`` for None or
    a run without a manifest row."""
    if run_dir is None:
        return {}
    frame = results.read(run_dir, "run")
    if not len(frame):
        return {}
    row = frame.iloc[0].to_dict()
    out: dict[str, Any] = {"run_id": row.get("run_id"), "git_revision": row.get("git_revision"),
                           "status": row.get("status"),
                           "start_time": None if row.get("start_time") is None else str(row["start_time"]),
                           "end_time": None if row.get("end_time") is None or str(row["end_time"]) == "NaT"
                           else str(row["end_time"])}
    for key in ("package_versions_json", "budget_json", "init_from_json"):
        value = row.get(key)
        if isinstance(value, str) and value:
            out[key.removesuffix("_json")] = json.loads(value)
    return out


#: the budget fields of a policy manifest (and of a run's ``budget_json``) that an ``init_from`` record carries over
BUDGET_KEYS = ("agent_steps", "generations", "wall_time_s", "machine")


def _budget(fields: Mapping[str, Any]) -> dict[str, Any]:
    return {key: fields.get(key) for key in BUDGET_KEYS}


def init_source(ckpt: PolicyCheckpoint, manifest: Mapping[str, Any] | None = None
                ) -> tuple[dict[str, Any] | None, dict[str, Any] | None]:
    """Where the weights of ``ckpt`` came from and what they had cost when ``train --init-from`` read them, as
    (source, budget) for the new run's ``init_from`` record: a shipped policy's from its ``manifest``; a run's (or
    its checkpoint's) from the run manifest (its id and own ``init_from``, its budget); None where neither says.
    So a policy trained over several sittings still records every sitting's budget (:func:`lineage`)."""
    if manifest:
        return manifest.get("source"), _budget(manifest)
    run = run_manifest(ckpt.run_dir)
    if not run:
        return None, None
    budget = run.get("budget")
    return {"run_id": run.get("run_id"), "init_from": run.get("init_from")}, (_budget(budget) if budget else None)


def lineage(manifest: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The training runs behind a policy manifest, its own first, then each ``--init-from`` source in turn: one
    dict per run with ``run_id`` (or the policy or path it started from) and the budget fields (None where an
    older record lacks them). The sum of ``wall_time_s`` over the entries is the policy's whole training time."""
    chain = [{"run_id": (manifest.get("source") or {}).get("run_id"), "kind": "run", **_budget(manifest)}]
    init = (manifest.get("source") or {}).get("init_from")
    while init:
        source = init.get("source") or {}
        chain.append({"run_id": source.get("run_id") or init.get("name") or init.get("spec"),
                      "kind": init.get("kind"), **_budget(init.get("budget") or {})})
        init = source.get("init_from")
    return chain


def policy_manifest(ckpt: PolicyCheckpoint, name: str) -> dict[str, Any]:
    """What :func:`export` writes to ``manifest.json`` for ``ckpt`` (module doc)."""
    from ..seeds import member_seed

    state = checkpoint.load_state(ckpt.path)
    counters = state.get("counters") or {}
    run = run_manifest(ckpt.run_dir)
    budget = run.get("budget") or {}
    wall_time_s = budget.get("wall_time_s")
    generation = ckpt.generation
    if ckpt.run_dir is not None and generation is not None:
        coordinator = checkpoint.coordinator_path(ckpt.run_dir, generation)
        if coordinator.is_file():  # the run's wall time when this checkpoint was written
            wall_time_s = float(checkpoint.load_state(coordinator).get("elapsed_s", wall_time_s or 0.0))
    config = json.loads(ckpt.config.model_dump_json())
    member_id = ckpt.member_id
    trained = trained_acting(ckpt, state, run.get("init_from"))
    return {
        "manifest_version": MANIFEST_VERSION,
        "name": name,
        "method": METHODS.get(name),
        "image_shape": list(ckpt.image_shape),
        "config": config,
        "git_revision": run.get("git_revision"),
        "seed": ckpt.config.run.seed,
        "member_seed": None if member_id is None else member_seed(ckpt.config.run.seed, member_id),
        "generation": generation,
        "member_id": member_id,
        "member_agent_steps": int(counters.get("env_steps", 0)),
        "member_episodes": int(counters.get("episodes", 0)),
        "agent_steps": budget.get("agent_steps"),
        "generations": budget.get("generations"),
        "wall_time_s": wall_time_s,
        "machine": budget.get("machine"),
        "sessions": budget.get("sessions"),
        "package_versions": run.get("package_versions"),
        "source": {"run_id": run.get("run_id"), "run_dir": None if ckpt.run_dir is None else str(ckpt.run_dir),
                   "checkpoint": str(ckpt.path), "generation": generation, "member_id": member_id,
                   "run_status": run.get("status"), "start_time": run.get("start_time"),
                   "end_time": run.get("end_time"), "init_from": run.get("init_from")},
        "exported_at": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        # how its actor was trained; where the config acts otherwise, a labelled variant (acting_override)
        "trained_acting": trained,
        "acting_override": acting.label(tuple((f, v) for f, v in sorted(acting.acting_of(ckpt.config).items())
                                              if trained[f] != v)) or None,
    }


def trained_acting(ckpt: PolicyCheckpoint, state: Mapping[str, Any], init_from: Mapping[str, Any] | None) -> dict:
    """The acting the actor of ``ckpt`` was trained with: its run's, unless that run trained the value head alone
    (``a2c.critic_warmup_updates`` covering every update of the learner): then that of the weights it started
    from (``--init-from``), whose actor it kept."""
    updates = int((state.get("learner") or {}).get("updates", 0))
    if ckpt.trained_acting is not None:
        return dict(ckpt.trained_acting)
    if init_from and updates <= ckpt.config.a2c.critic_warmup_updates:
        if init_from.get("trained_acting"):  # recorded by train --init-from
            return dict(init_from["trained_acting"])
        spec = init_from.get("spec") or init_from.get("path")
        try:
            source = load_checkpoint(spec)
        except MapperError:
            source = None
        if source is not None:
            return dict(source.trained_acting) if source.trained_acting is not None \
                else acting.acting_of(source.config)
    return acting.acting_of(ckpt.config)


def export(spec: str | os.PathLike[str], name: str, root: str | os.PathLike[str] | None = None,
           overwrite: bool = False) -> Path:
    """Write the policy of ``spec`` (a run directory: its best member of the latest complete generation, see
    :mod:`mapper_pbt.learning.policy_io`; or a member checkpoint file) to ``root/name/``; returns that directory.
    The directory appears whole or not at all (written beside it, then renamed)."""
    import torch

    if not NAME.fullmatch(name):
        raise PolicyError(f"--name {name!r}: expected lower-case letters, digits and '_', '.', '-', starting "
                          "with a letter or digit")
    if Path(spec).exists() and find(spec) is not None:
        raise PolicyError(f"policy export {str(spec)!r}: that is a shipped policy already; expected a run "
                          "directory or a member checkpoint")
    ckpt = load_checkpoint(spec)
    root = Path(root) if root is not None else policies_root()
    target = root / name
    if target.exists() and not overwrite:
        raise PolicyError(f"policy {name!r}: {str(target)!r} exists; expected a new --name, or --force to replace it")
    manifest = policy_manifest(ckpt, name)
    root.mkdir(parents=True, exist_ok=True)
    staging = root / f".{name}-{uuid.uuid4().hex}"
    staging.mkdir()
    try:
        weights = {key: torch.from_numpy(np.array(value, order="C", copy=True)) for key, value in ckpt.weights.items()}
        checkpoint.save_state(staging / WEIGHTS_FILE, weights)
        manifest["weights_sha256"] = _sha256(staging / WEIGHTS_FILE)
        manifest["parameters"] = int(sum(np.size(v) for v in ckpt.weights.values()))
        (staging / MANIFEST_FILE).write_text(json.dumps(manifest, indent=2, sort_keys=False, default=str) + "\n")
        load_policy_checkpoint(staging)  # what was written loads back
        if target.exists():
            old = root / f".{name}-old-{uuid.uuid4().hex}"
            os.replace(target, old)
            os.replace(staging, target)
            shutil.rmtree(old)
        else:
            os.replace(staging, target)
    finally:
        if staging.exists():
            shutil.rmtree(staging)
    return target


# ---------------------------------------------------------------------- acting on parallel_env observations
@dataclass
class TrainedPolicy:
    """A trained policy acting on :func:`mapper_pbt.env.parallel_env` observation dicts (module doc).

    ``act(observations) -> {agent: action}`` runs one forward over every agent given (``observations[agent]
    = {"image": float32 [3, V, V], "vector": float32 [3]}``, as the env returns them); sampled from the
    policy's own generator (``seed``) unless ``greedy``. ``env_config``: the observation layout and
    guidance switch it was trained with; :meth:`parallel_env` builds a world that matches them."""

    checkpoint: PolicyCheckpoint
    policy: Any  # mapper_pbt.learning.learner.Policy
    greedy: bool = False
    seed: int = 0

    def __post_init__(self) -> None:
        self.rng = action_rng(self.seed)

    @property
    def env_config(self) -> EnvConfig:
        return self.checkpoint.config.env

    def reseed(self, seed: int) -> None:
        self.seed = int(seed)
        self.rng = action_rng(self.seed)

    def act(self, observations: Mapping[str, Mapping[str, np.ndarray]], greedy: bool | None = None) -> dict[str, int]:
        if not observations:
            return {}
        agents = list(observations)
        try:
            images = np.stack([np.asarray(observations[a]["image"], dtype=np.float32) for a in agents])
            vectors = np.stack([np.asarray(observations[a]["vector"], dtype=np.float32) for a in agents])
        except (KeyError, TypeError, ValueError) as error:
            raise PolicyError(f"observations: expected {{agent: {{'image': [3, V, V], 'vector': [3]}}}} as "
                              f"parallel_env returns them ({type(error).__name__}: {error})") from None
        if tuple(images.shape[1:]) != self.checkpoint.image_shape:
            raise PolicyError(f"observations: images {'x'.join(map(str, images.shape[1:]))}, the policy was trained "
                              f"on {'x'.join(map(str, self.checkpoint.image_shape))}; expected an env with "
                              "its observation layout (TrainedPolicy.parallel_env)")
        actions, _ = self.policy.act(images, vectors, self.rng, greedy=self.greedy if greedy is None else greedy)
        return {agent: int(action) for agent, action in zip(agents, actions, strict=True)}

    def parallel_env(self, seed: int = 0, render_mode: str | None = None, **world: Any):
        """A :func:`~mapper_pbt.env.parallel_env` with ``world`` fields (map, num_agents, ...; the defaults
        otherwise, not the training stage's) and this policy's training observation, guidance and reward
        settings, so an ablation's policy sees what it was trained to see."""
        from ..config import WorldConfig
        from ..world.env import parallel_env

        trained = self.env_config
        world_config = validate(WorldConfig, dict(world), "parallel_env world options")
        config = trained.model_copy(update={"world": world_config})
        return parallel_env(seed=seed, render_mode=render_mode, config=config)


def load_policy(spec: str | os.PathLike[str] = "mapper", seed: int = 0, greedy: bool = False,
                act: Mapping[str, Any] | None = None) -> TrainedPolicy:
    """A :class:`TrainedPolicy` from a shipped name (``mapper``, ...), a policy directory, a run directory
    (its best member of the latest complete generation) or a member checkpoint file. It acts as it was trained
    (its manifest's or run's config); ``act`` ({acting field: value}, :mod:`~mapper_pbt.learning.acting`) makes it
    act otherwise, and ``policy.checkpoint.acting_override`` says so."""
    from .learner import Policy

    ckpt = load_checkpoint(spec, acting.normalise(act, "load_policy(act=...)"))
    check_compatible(ckpt, ckpt.config.env)  # the weights fit the network of its own config
    policy = Policy(ckpt.config.model, ckpt.image_shape, vector_dim=ckpt.vector_dim, channels_last=True)
    policy.set_weights(ckpt.weights)
    return TrainedPolicy(ckpt, policy, greedy=bool(greedy), seed=int(seed))

