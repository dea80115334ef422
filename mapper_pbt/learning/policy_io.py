"""Trained policies as controllers: find a member checkpoint, read how it was trained, act with it.

A *policy spec* is a member checkpoint file (``<run>/checkpoints/generation=<g>/member_<i>.pt``), a run
directory, or a shipped policy (:mod:`mapper_pbt.learning.policies`: a name such as ``mapper``, or a
``policies/<name>/`` directory, whose ``manifest.json`` carries the training config).
For a run directory the checkpoint is the one of the latest complete generation
(``checkpoints/latest.json``) and, in it, the best member: the ``best_member_id`` of that generation's
``selection`` rows (after selection the replaced members hold its weights anyway); without selection rows,
the member with the highest mean success over its episodes of that generation; failing both, the lowest
member id. Call sequence::

    check_compatible(spec, env_config)          # before a suite starts: a clear MapperError if it cannot run
    controller = policy_controller(spec, env_config, seed=0, greedy=True)
    actions = controller(world)                 # [B*N], one batched forward over the agents under way

How the policy was trained (the :class:`~mapper_pbt.config.Config` of its run) comes from the checkpoint's
own ``config`` entry when it has one (a Config as JSON or a mapping), else from the run's manifest
(``<run>/run/manifest.parquet``, column ``config_json``). :func:`training_env` gives that run's
environment: the observation layout (view radius, trajectory channel, trail length) and the guidance
switch an evaluation must reproduce for the policy (the ablations differ exactly there).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..config import Config, EnvConfig, load_stored, validate
from ..results import tables as results
from ..results.run_dir import RunDir, RunDirLike, checkpoint_place
from ..results.storage import Location, location
from ..seeds import action_rng
from . import acting, checkpoint, policy_dirs
from .policy_dirs import MANIFEST_FILE, WEIGHTS_FILE, PolicyError, read_manifest


def weights_digest(weights: Mapping[str, Any]) -> str:
    """The sha256 over a network's parameters (name, dtype, shape and bytes, in name order): the same for the same
    weights wherever they are stored (a member checkpoint, the policy exported from it, a copy on another machine),
    and different when any parameter differs. ``eval`` rows carry it, so ``eval --resume`` knows a policy."""
    digest = hashlib.sha256()
    for name in sorted(weights):
        value = np.ascontiguousarray(np.asarray(weights[name]))
        digest.update(f"{name}|{value.dtype.str}|{value.shape}|".encode())
        digest.update(value.tobytes())
    return digest.hexdigest()


@dataclass(frozen=True)
class PolicyCheckpoint:
    """A resolved member checkpoint: where it is, how it was trained and its network weights."""

    path: Path  # the member file
    run_dir: Path | None  # the run it belongs to (None for a file outside a run's layout)
    generation: int | None
    member_id: int | None
    config: Config  # the training run's configuration (with any acting override applied: how it acts here)
    weights: dict[str, np.ndarray]  # the network's state (numpy), as Policy.set_weights takes it
    #: The acting its actor was trained with (``acting.acting_of``); None: that of ``config``.
    trained_acting: Mapping[str, Any] | None = None

    @property
    def acting_override(self) -> acting.Override:
        """Where this policy acts otherwise than it was trained (empty: it acts as trained)."""
        if self.trained_acting is None:
            return ()
        now = acting.acting_of(self.config)
        return tuple((field, value) for field, value in sorted(now.items())
                     if acting.trained_value(self.trained_acting, field) != value)

    @property
    def image_shape(self) -> tuple[int, int, int]:
        return tuple(self.config.env.observation.image_shape)

    @property
    def vector_dim(self) -> int:
        # The first layer of the vector branch reads the waypoint vector: its input width is the vector size.
        first = self.weights.get("vector_fc.0.weight")
        return int(np.shape(first)[1]) if first is not None and np.ndim(first) == 2 else 3

    def describe(self) -> str:
        where = f"generation {self.generation}, member {self.member_id}" if self.member_id is not None else ""
        off = acting.label(self.acting_override)
        return f"{self.path}" + (f" ({where})" if where else "") + (f" [acting off-training: {off}]" if off else "")


def with_acting(ckpt: PolicyCheckpoint, override: acting.Override | None) -> PolicyCheckpoint:
    """``ckpt`` acting with ``override`` (acting fields, :mod:`~mapper_pbt.learning.acting`): its config changed
    there, its trained acting kept, so :attr:`PolicyCheckpoint.acting_override` names the difference."""
    override = acting.normalise(override)
    if not override:
        return ckpt
    trained = dict(ckpt.trained_acting) if ckpt.trained_acting is not None else acting.acting_of(ckpt.config)
    config = acting.apply(ckpt.config, override, f"policy {ckpt.path}: acting override")
    return dataclasses.replace(ckpt, config=config, trained_acting=trained)


# ---------------------------------------------------------------------- finding the checkpoint
def _run_dir_of(path: Location) -> tuple[Location | None, int | None, int | None]:
    """(run dir, generation, member id) of a file at <run>/checkpoints/generation=<g>/member_<i>.pt
    (:func:`~mapper_pbt.results.run_dir.checkpoint_place`)."""
    place = checkpoint_place(path)
    return None if place.run is None else place.run.root, place.generation, place.member_id


def best_member(run_dir: RunDirLike, generation: int, member_ids: list[int]) -> int:
    """The member whose checkpoint of ``generation`` to evaluate (module doc)."""
    run_dir = RunDir.of(run_dir)
    selection = results.read(run_dir, "selection")
    rows = selection[selection["generation"] == generation]
    if len(rows):
        best = int(rows["best_member_id"].iloc[-1])
        if best in member_ids:
            return best
    episodes = results.read(run_dir, "episodes")
    rows = episodes[(episodes["generation"] == generation) & episodes["member_id"].isin(member_ids)]
    if len(rows):
        success = rows.groupby("member_id")["success_rate"].mean()
        return int(success.sort_index().idxmax())
    return min(member_ids)


def resolve(spec: str | Path) -> tuple[Location, Location | None, int | None, int | None]:
    """The member file a policy spec names (a path or an object-store URI), with its run dir, generation and
    member id (module doc)."""
    path = location(spec)
    if path.is_file():
        return (path, *_run_dir_of(path))
    if not path.is_dir():
        raise PolicyError(f"policy {str(spec)!r}: no such file or directory; expected a member checkpoint "
                          "(.pt) or a run directory")
    run = RunDir(path)
    generation = checkpoint.latest_complete(run)
    if generation is None:
        raise PolicyError(f"policy {str(spec)!r}: no complete checkpoint ({run.latest} is missing); expected a "
                          "run directory with at least one finished generation")
    latest = json.loads(run.latest.read_bytes().decode("utf-8"))
    members = [int(m) for m in latest.get("member_ids", [])
               if checkpoint.member_path(run, generation, int(m)).is_file()]
    if not members:
        raise PolicyError(f"policy {str(spec)!r}: generation {generation} is marked complete but holds no "
                          f"member file in {checkpoint.generation_dir(run, generation)}")
    member = best_member(run, generation, members)
    return checkpoint.member_path(run, generation, member), path, generation, member


def _training_config(state: Mapping[str, Any], path: Path, run_dir: Path | None) -> Config:
    raw = state.get("config")
    source = f"checkpoint {str(path)!r} (its 'config' entry)"
    if raw is None and run_dir is not None:
        manifest = results.read(run_dir, "run")
        if len(manifest):
            raw = manifest["config_json"].iloc[0]
            source = f"run manifest {str(results.manifest_path(run_dir))!r}"
    if raw is None:
        raise PolicyError(f"policy {str(path)!r}: cannot tell how it was trained: the checkpoint has no "
                          "'config' entry and no run manifest (<run>/run/manifest.parquet) lies above it; "
                          "expected the file inside its run directory "
                          "(<run>/checkpoints/generation=<g>/member_<i>.pt)")
    if isinstance(raw, str):
        try:
            raw = json.loads(raw)
        except json.JSONDecodeError as error:
            raise PolicyError(f"{source}: the config is not valid JSON ({error})") from None
    if not isinstance(raw, Mapping):
        raise PolicyError(f"{source}: expected the training Config as JSON or a mapping, got "
                          f"{type(raw).__name__}")
    return load_stored(raw, source)


def _model_weights(state: Mapping[str, Any], path: Path) -> dict[str, np.ndarray]:
    learner = state.get("learner")
    model = learner.get("model") if isinstance(learner, Mapping) else None
    if model is None:
        model = state.get("model") or state.get("weights")
    if not isinstance(model, Mapping) or not model:
        raise PolicyError(f"checkpoint {str(path)!r}: no network weights; expected a member checkpoint with "
                          f"'learner' -> 'model' (top-level keys: {sorted(state)})")
    return {str(name): np.asarray(value.numpy() if hasattr(value, "numpy") else value)
            for name, value in model.items()}


def load_checkpoint(spec: str | Path, act: acting.Override | None = None) -> PolicyCheckpoint:
    """Resolve ``spec`` and read its member file and training config (a shipped policy: its weights and
    manifest, whose ``trained_acting`` may differ from its config: a labelled variant). ``act``: an acting
    override on top (:func:`with_acting`)."""
    shipped = policy_dirs.find(spec)
    if shipped is not None:
        return with_acting(load_policy_checkpoint(shipped), act)
    path, run_dir, generation, member_id = resolve(spec)
    state = checkpoint.load_state(path)
    ckpt = PolicyCheckpoint(path, run_dir, generation, member_id, _training_config(state, path, run_dir),
                            _model_weights(state, path))
    return with_acting(ckpt, act)


def load_policy_checkpoint(directory: str | os.PathLike[str]) -> PolicyCheckpoint:
    """A policy directory as the :class:`~mapper_pbt.learning.policy_io.PolicyCheckpoint` that evaluation runs."""
    directory = Path(directory)
    manifest = read_manifest(directory)
    config = load_stored(manifest["config"], f"policy manifest {str(directory / MANIFEST_FILE)!r}")
    state = checkpoint.load_state(directory / WEIGHTS_FILE)
    if not state or not all(hasattr(v, "shape") for v in state.values()):
        raise PolicyError(f"policy {str(directory)!r}: {WEIGHTS_FILE} is not a state dict of tensors")
    weights = {str(k): np.asarray(v.numpy() if hasattr(v, "numpy") else v) for k, v in state.items()}
    source = manifest.get("source") or {}
    trained = manifest.get("trained_acting")
    return PolicyCheckpoint(directory / WEIGHTS_FILE, None, source.get("generation"), source.get("member_id"),
                            config, weights, trained_acting=dict(trained) if trained is not None else None)


def training_env(spec: str | Path | PolicyCheckpoint, *, world: Mapping[str, Any] | None = None,
                 guidance: Mapping[str, Any] | None = None, where: str = "world options") -> EnvConfig:
    """The environment configuration the policy was trained with (its run's ``env``), with ``world`` and
    ``guidance`` fields replaced where given: the policy's observation layout and reward, in another world.

    A ``map`` in ``world`` is played alone: it replaces any pool the training drew from (``map_pool`` none,
    ``map_draw: per_world``). The result is validated; a bad field is a :class:`ConfigError` that names it,
    prefixed with ``where``."""
    ckpt = spec if isinstance(spec, PolicyCheckpoint) else load_checkpoint(spec)
    env = ckpt.config.env
    if not world and not guidance:
        return env
    tree = env.model_dump()
    if world:
        single = {"map_pool": None, "map_draw": "per_world"} if "map" in world else {}
        tree["world"] = {**tree["world"], **single, **world}
    if guidance:
        tree["guidance"] = {**tree["guidance"], **guidance}
    return validate(EnvConfig, tree, where)


# ---------------------------------------------------------------------- compatibility
def _layout(env: EnvConfig) -> dict[str, Any]:
    """What the network's inputs mean: change any of these and the policy sees something it never saw."""
    o = env.observation
    return {"observation.view_radius": o.view_radius, "observation.trajectory": o.trajectory,
            "observation history (len agent_trail)": len(o.agent_trail),
            "guidance.enabled": env.guidance.enabled}


def check_compatible(spec: str | Path | PolicyCheckpoint, env_config: EnvConfig) -> PolicyCheckpoint:
    """Raise :class:`PolicyError` unless the checkpoint's network can act in ``env_config``: the same image
    shape and vector size, the same observation layout (view radius, trajectory channel, history length)
    and the same guidance switch as in training. Returns the loaded checkpoint."""
    ckpt = spec if isinstance(spec, PolicyCheckpoint) else load_checkpoint(spec)
    trained, wanted = _layout(ckpt.config.env), _layout(env_config)
    differences = [f"{key} {trained[key]!r} (needed: {wanted[key]!r})" for key in trained
                   if trained[key] != wanted[key]]
    image = tuple(env_config.observation.image_shape)
    if ckpt.image_shape != image:
        trained_image, needed_image = "x".join(map(str, ckpt.image_shape)), "x".join(map(str, image))
        differences.insert(0, f"image {trained_image} (needed: {needed_image})")
    if ckpt.vector_dim != 3:
        differences.append(f"vector size {ckpt.vector_dim} (needed: 3)")
    if ckpt.config.model.mask_blocked_moves and env_config.world.corner_cutting:
        differences.append("model.mask_blocked_moves, which masks diagonals past static obstacles (needed: "
                           "world.corner_cutting false)")
    if differences:
        raise PolicyError(f"policy {ckpt.describe()} cannot run this setting: it was trained with "
                          + "; ".join(differences))
    _build_policy(ckpt)  # the weights must also fit the network its model config builds
    return ckpt


def _build_policy(ckpt: PolicyCheckpoint, channels_last: bool = True):
    """The inference network of ``ckpt``. ``channels_last``: the convolutions' memory format training uses too;
    the evaluation controller runs 1.33-1.42x faster with it than in NCHW on this project's 2-core machine
    (``mapper-pbt bench eval --before nchw``; docs/experiments/speed/README.md), and the logits agree to about 4e-8."""
    from .learner import LearnerError, Policy

    policy = Policy(ckpt.config.model, ckpt.image_shape, vector_dim=ckpt.vector_dim, channels_last=channels_last)
    try:
        policy.set_weights(ckpt.weights)
    except LearnerError as error:
        raise PolicyError(f"policy {ckpt.describe()}: its weights do not fit the network of its own model "
                          f"config ({error})") from None
    return policy


# ---------------------------------------------------------------------- acting
class PolicyController:
    """``controller(world) -> actions [B*N]``: one forward over the observations of the agents still under way
    (greedy: argmax, else sampled from the controller's own generator). Stateless across steps and episodes.

    Agents resting on their goal get no forward: the world ignores their action, and the draws taken are the
    same B*N as for a forward over every agent, so the acting agents get the same actions (up to the
    rounding of a smaller batch). ``infer_resting=True`` runs the forward over every agent (the code before;
    ``mapper-pbt bench eval`` times the two side by side)."""

    def __init__(self, policy: Any, seed: int = 0, greedy: bool = True,
                 checkpoint: PolicyCheckpoint | None = None, infer_resting: bool = False) -> None:
        self.policy = policy
        self.greedy = bool(greedy)
        self.rng = action_rng(seed)
        self.checkpoint = checkpoint
        self.infer_resting = bool(infer_resting)

    def reseed(self, seed: int) -> None:
        self.rng = action_rng(seed)

    def __call__(self, world) -> np.ndarray:
        rows = None if self.infer_resting else ~world.agent_done.reshape(-1)
        actions, _ = self.policy.act(world.images, world.vectors, self.rng, greedy=self.greedy, rows=rows)
        return actions

    act = __call__


def policy_controller(path: str | Path | PolicyCheckpoint, env_config: EnvConfig, seed: int = 0,
                      greedy: bool = True, infer_resting: bool = False,
                      channels_last: bool = True, act: acting.Override | None = None) -> PolicyController:
    """A controller acting with the policy of ``path`` (a member file or a run directory) in worlds of
    ``env_config``; :class:`PolicyError` first when it cannot run them (:func:`check_compatible`).
    ``infer_resting`` and ``channels_last=False`` are the slower paths, kept for ``bench eval``. ``act``: an
    acting override (the network's mask; ``env_config`` must carry its guidance)."""
    if act:
        path = with_acting(path if isinstance(path, PolicyCheckpoint) else load_checkpoint(path), act)
    ckpt = check_compatible(path, env_config)
    return PolicyController(_build_policy(ckpt, channels_last), seed=seed, greedy=greedy, checkpoint=ckpt,
                            infer_resting=infer_resting)
