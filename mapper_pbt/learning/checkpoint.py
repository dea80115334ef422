"""Checkpoints of a run: one file per member and one for the coordinator per generation.

Layout under ``<run_dir>/checkpoints/``::

    generation=<g>/member_<id>.pt     {learner: A2CLearner.state_dict(), rng: bit_generator.state,
                                       counters: {episodes, updates, env_steps}, ...}
    generation=<g>/coordinator.pt     whatever the coordinator needs (selection RNG, stage, ...)
    generation=<g>/member_<id>.trained.pt   the member's state right after it trained generation g, before
                                       selection: a member restarted between training and its checkpoint
                                       reloads it, so it rejoins exactly where it was
    latest.json                       {"generation": g, "member_ids": [...]}: the newest complete one

These paths are :class:`~mapper_pbt.results.run_dir.RunDir`'s (``run_dir.member(g, i)``, ``run_dir.latest``, ...;
every function here takes a ``RunDir`` or a path or URI); this module owns what the files hold and the rules
over them.

Files are written with ``torch.save`` to a temporary name, synced and renamed (``os.replace``; a failed write
raises :class:`~mapper_pbt.results.files.WriteError` and leaves the target as it was), and loaded with
``torch.load(weights_only=True)`` only, so a checkpoint can never run code. Values that the
weights-only unpickler refuses are encoded on save and decoded on load: numpy arrays (an MT19937 key,
for instance) and numpy scalars. Big Python ints (PCG64's 128-bit state) pass as they are.

Call sequence of the coordinator at the end of generation g::

    for member in members: save_member(run_dir, g, member_id, state)    # in the member processes
    save_coordinator(run_dir, g, coordinator_state)
    mark_complete(run_dir, g, member_ids)      # raises unless every file is there; then latest.json
    prune(run_dir, keep=2)                     # never a member's newest checkpoint

and on resume: ``g, fallbacks = check_resumable(run_dir, member_ids)`` (every file of g loads; raises a
named :class:`CheckpointError` before anything is deleted), ``remove_after(run_dir, g)``, then
``load_member(run_dir, g, i)`` in each member.
"""

from __future__ import annotations

import copy
import io
import json
import os
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
import torch

from ..errors import MapperError
from ..results.files import atomic_write
from ..results.run_dir import RunDir, RunDirLike
from ..results.storage import Location, StorageUnavailable, location, reader, remove_tree


class CheckpointError(MapperError, ValueError):
    """A checkpoint is missing, incomplete or cannot be read."""


_NDARRAY = "__ndarray__"
# numpy dtypes that travel as tensors (fast for big arrays); any other dtype travels as a nested list.
_TENSOR_DTYPES = {np.dtype(d) for d in ("float16", "float32", "float64", "int8", "int16", "int32", "int64",
                                        "uint8", "bool")}


def _encode(value: Any) -> Any:
    if isinstance(value, torch.Tensor):
        return value.detach().cpu()
    if isinstance(value, np.ndarray):
        if value.dtype in _TENSOR_DTYPES:
            return {_NDARRAY: torch.from_numpy(np.array(value, order="C", copy=True))}
        return {_NDARRAY: value.tolist(), "dtype": value.dtype.str, "shape": list(value.shape)}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return {key: _encode(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(_encode(item) for item in value)
    return value


def _decode(value: Any) -> Any:
    if isinstance(value, dict):
        if _NDARRAY in value:
            payload = value[_NDARRAY]
            if isinstance(payload, torch.Tensor):
                return payload.numpy()
            return np.array(payload, dtype=np.dtype(value["dtype"])).reshape(value["shape"])
        return {key: _decode(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(_decode(item) for item in value)
    return value


def _checked(run_dir: RunDirLike, generation: int, member_id: int | None = None) -> RunDir:
    if member_id is not None and member_id < 0:
        raise CheckpointError(f"member_id = {member_id}: expected >= 0")
    if generation < 0:
        raise CheckpointError(f"generation = {generation}: expected >= 0")
    return RunDir.of(run_dir)


def checkpoint_dir(run_dir: RunDirLike) -> Location:
    return RunDir.of(run_dir).checkpoints


def generation_dir(run_dir: RunDirLike, generation: int) -> Location:
    return _checked(run_dir, generation).generation(generation)


def member_path(run_dir: RunDirLike, generation: int, member_id: int) -> Location:
    return _checked(run_dir, generation, member_id).member(generation, member_id)


def trained_path(run_dir: RunDirLike, generation: int, member_id: int) -> Location:
    """The member's state after training ``generation``, before selection (module doc)."""
    return _checked(run_dir, generation, member_id).trained(generation, member_id)


def replaced_path(run_dir: RunDirLike, generation: int, member_id: int) -> Location:
    """The record that the member took another member's state in the selection of ``generation``."""
    return _checked(run_dir, generation, member_id).replaced(generation, member_id)


def fence_path(run_dir: RunDirLike, generation: int, member_id: int) -> Location:
    """The coordinator's record that ``generation`` went on without the member (it did not answer within
    population.member_timeout_s): the member's rows of it are not the run's, whenever it wakes."""
    return _checked(run_dir, generation, member_id).fence(generation, member_id)


def coordinator_path(run_dir: RunDirLike, generation: int) -> Location:
    return _checked(run_dir, generation).coordinator(generation)


def save_state(path: str | os.PathLike[str], state: Mapping[str, Any]) -> Location:
    """``torch.save`` ``state`` (encoded, see module doc) atomically to ``path``."""
    # Serialised in memory first: torch's zip writer turns a failed write (a full disk) into a RuntimeError
    # without its cause, while a plain write of the bytes raises the OSError that names it.
    buffer = io.BytesIO()
    torch.save(_encode(dict(state)), buffer)
    return atomic_write(path, lambda handle: handle.write(buffer.getbuffer()))


def load_state(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Load a file of :func:`save_state` with ``torch.load(weights_only=True)`` onto the CPU."""
    path = location(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {str(path)!r}: no such file")
    try:
        state = torch.load(reader(path), map_location="cpu", weights_only=True)
    except StorageUnavailable:  # the store away past run.storage_retry_s: the run stops, the file is not damaged
        raise
    except Exception as error:  # the unpickler raises several types; all mean the same to a caller
        raise CheckpointError(f"checkpoint {str(path)!r}: cannot load ({type(error).__name__}: "
                              f"{str(error).splitlines()[0] if str(error) else ''})") from None
    return _decode(state)


def save_member(run_dir: RunDirLike, generation: int, member_id: int,
                state: Mapping[str, Any]) -> Location:
    """Save one member's state (learner state_dict, ``rng.bit_generator.state``, counters, ...)."""
    return save_state(member_path(run_dir, generation, member_id), state)


def load_member(run_dir: RunDirLike, generation: int, member_id: int) -> dict[str, Any]:
    return load_state(member_path(run_dir, generation, member_id))


def save_coordinator(run_dir: RunDirLike, generation: int, state: Mapping[str, Any]) -> Location:
    return save_state(coordinator_path(run_dir, generation), state)


def load_coordinator(run_dir: RunDirLike, generation: int) -> dict[str, Any]:
    return load_state(coordinator_path(run_dir, generation))


def rng_from_state(state: Mapping[str, Any]) -> np.random.Generator:
    """A numpy Generator restored from a saved ``rng.bit_generator.state``."""
    try:
        bit_generator = getattr(np.random, state["bit_generator"])()
        bit_generator.state = dict(state)
    except (AttributeError, KeyError, TypeError, ValueError) as error:
        raise CheckpointError(f"rng state: cannot restore ({error})") from None
    return np.random.Generator(bit_generator)


def mark_complete(run_dir: RunDirLike, generation: int, member_ids: Iterable[int],
                  coordinator: bool = True) -> Location:
    """Point ``latest.json`` at ``generation``, after checking that the file of every member in
    ``member_ids`` (and the coordinator's, unless ``coordinator`` is False) exists. Raises
    :class:`CheckpointError` listing the missing files otherwise, leaving ``latest.json`` as it was."""
    member_ids = sorted(int(m) for m in member_ids)
    expected = [member_path(run_dir, generation, m) for m in member_ids]
    if coordinator:
        expected.append(coordinator_path(run_dir, generation))
    missing = [p.name for p in expected if not p.is_file()]
    if missing:
        raise CheckpointError(f"generation {generation}: cannot mark complete, missing {missing} in "
                              f"{str(generation_dir(run_dir, generation))!r}")
    text = json.dumps({"generation": generation, "member_ids": member_ids, "coordinator": coordinator})
    return atomic_write(RunDir.of(run_dir).latest, lambda handle: handle.write(text.encode()))


def latest_complete(run_dir: RunDirLike) -> int | None:
    """The newest generation marked complete, or None when there is none."""
    path = RunDir.of(run_dir).latest
    if not path.is_file():
        return None
    return int(_read_latest(path)["generation"])


def _read_latest(path: Location) -> dict[str, Any]:
    try:
        content = json.loads(path.read_bytes().decode("utf-8"))
        generation = content["generation"]
    except StorageUnavailable:  # the store away past run.storage_retry_s: the run stops, the file is not damaged
        raise
    except OSError as error:
        raise CheckpointError(f"{str(path)!r}: cannot read ({error.strerror or error})") from None
    except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as error:
        reason = f"{type(error).__name__}: {' '.join(str(error).split())}"[:200]
        raise CheckpointError(f"{str(path)!r}: unreadable ({reason}); expected the JSON of mark_complete") from None
    if not isinstance(generation, int) or generation < 0:
        raise CheckpointError(f"{str(path)!r}: generation = {generation!r}: expected an integer >= 0")
    member_ids = content.get("member_ids", [])
    if not isinstance(member_ids, list) or not all(isinstance(m, int) and m >= 0 for m in member_ids):
        raise CheckpointError(f"{str(path)!r}: member_ids = {member_ids!r}: expected a list of integers >= 0")
    return content


def complete_members(run_dir: RunDirLike) -> list[int]:
    """The members whose files the latest complete checkpoint holds ([] when there is none)."""
    path = RunDir.of(run_dir).latest
    return sorted(_read_latest(path)["member_ids"]) if path.is_file() else []


def newest_member_generations(run_dir: RunDirLike, at_most: int | None = None) -> dict[int, int]:
    """``{member_id: newest generation <= at_most holding its member_<id>.pt}`` over every generation dir."""
    newest: dict[int, int] = {}
    run_dir = RunDir.of(run_dir)
    for generation in run_dir.checkpoint_generations():
        if at_most is not None and generation > at_most:
            continue
        for member_id in run_dir.member_files(generation):
            newest[member_id] = max(generation, newest.get(member_id, -1))
    return newest


def check_resumable(run_dir: RunDirLike, member_ids: Iterable[int]) -> tuple[int | None, dict[int, int]]:
    """Validate what a resume will read, before anything is deleted: ``latest.json``, the coordinator's
    file and every member file of the latest complete generation g must load; raises a
    :class:`CheckpointError` naming the first bad file otherwise. Returns ``(g, fallbacks)``: g is None
    for a run without a complete checkpoint; ``fallbacks`` maps each member of ``member_ids`` that g does
    not hold to the older generation it will restart from (-1: none, it starts fresh)."""
    latest = latest_complete(run_dir)
    if latest is None:
        return None, {}
    load_coordinator(run_dir, latest)
    held = set(complete_members(run_dir))
    for member_id in sorted(held):
        load_member(run_dir, latest, member_id)
    fallbacks: dict[int, int] = {}
    newest = newest_member_generations(run_dir, latest - 1)
    for member_id in sorted(set(member_ids) - held):
        generation = newest.get(member_id, -1)
        if generation >= 0:
            load_member(run_dir, generation, member_id)
        fallbacks[member_id] = generation
    return latest, fallbacks


def remove_after(run_dir: RunDirLike, generation: int | None) -> list[int]:
    """Delete the checkpoint directories of generations after ``generation`` (None: all): what a run that
    died left of the generation it was checkpointing. A resume calls it, so that a restarted member never
    takes such a file for its own progress. Returns the removed generations."""
    doomed = [g for g in checkpoint_generations(run_dir) if generation is None or g > generation]
    for g in doomed:
        _remove_generation_dir(run_dir, g)
    return doomed


def _remove_generation_dir(run_dir: RunDirLike, generation: int) -> None:
    remove_tree(generation_dir(run_dir, generation))


def checkpoint_generations(run_dir: RunDirLike) -> list[int]:
    """Generations with a checkpoint directory (complete or not), ascending."""
    return RunDir.of(run_dir).checkpoint_generations()


def prune(run_dir: RunDirLike, keep: int = 2) -> list[int]:
    """Delete old generation directories, keeping the ``keep`` newest at or below the latest complete
    one, every newer one (possibly in progress), and every directory holding a member's newest checkpoint
    (a member left out of the last generations restarts from it). Nothing is deleted before a generation
    is complete. Returns the deleted generations."""
    if keep < 1:
        raise CheckpointError(f"keep = {keep}: expected >= 1 (the latest complete checkpoint is always kept)")
    latest = latest_complete(run_dir)
    if latest is None:
        return []
    settled = [g for g in checkpoint_generations(run_dir) if g <= latest]
    needed = set(newest_member_generations(run_dir, latest).values())
    doomed = [g for g in settled[:-keep] if g not in needed]
    for generation in doomed:
        _remove_generation_dir(run_dir, generation)
    return doomed


def tensors_to_numpy(tree: Any) -> Any:
    """A state tree with every tensor as a numpy copy (what travels through the object store)."""
    if isinstance(tree, torch.Tensor):
        return tree.detach().cpu().numpy().copy()
    if isinstance(tree, Mapping):
        return {key: tensors_to_numpy(value) for key, value in tree.items()}
    if isinstance(tree, list | tuple):
        return type(tree)(tensors_to_numpy(value) for value in tree)
    return copy.deepcopy(tree)


def numpy_to_tensors(tree: Any) -> Any:
    """The inverse of :func:`tensors_to_numpy`: writable tensors from (possibly read-only) arrays."""
    if isinstance(tree, np.ndarray):
        return torch.from_numpy(np.array(tree))  # a writable copy: object-store buffers are read-only
    if isinstance(tree, Mapping):
        return {key: numpy_to_tensors(value) for key, value in tree.items()}
    if isinstance(tree, list | tuple):
        return type(tree)(numpy_to_tensors(value) for value in tree)
    return tree


def initial_weights_path(run_dir: RunDirLike) -> Location:
    """``<run>/init/weights.pt``: the weights ``train --init-from`` gives every member that has no checkpoint
    yet (a state dict of tensors, as ``policies/<name>/weights.pt``). It lives in the run directory, so a
    member restarted before the first checkpoint, and a copied run, start from it too."""
    return RunDir.of(run_dir).initial_weights


def find_state(run_dir: RunDirLike, member_id: int) -> tuple[int, str, Location] | None:
    """``(generation, phase, path)`` of the newest state file of this member, or None.

    A checkpoint (phase 'saved') or trained state ('trained') of a generation after the latest complete one is
    this member's progress in the live run (a resume deletes those directories first, see
    ``remove_after``); a checkpoint beats the trained state of the same generation. Else the
    newest checkpoint at or before the latest complete one (:func:`find_checkpoint`)."""
    latest = latest_complete(run_dir)
    for generation in sorted(checkpoint_generations(run_dir), reverse=True):
        if latest is not None and generation <= latest:
            break
        for phase, path in (("saved", member_path(run_dir, generation, member_id)),
                            ("trained", trained_path(run_dir, generation, member_id))):
            if path.is_file():
                return generation, phase, path
    generation = find_checkpoint(run_dir, member_id)
    if generation is None:
        return None
    return generation, "saved", member_path(run_dir, generation, member_id)


def find_checkpoint(run_dir: RunDirLike, member_id: int) -> int | None:
    """The newest generation, at or before the latest complete one, holding this member's file.

    A member that missed the last checkpoint (dead or late then) falls back to its previous one."""
    latest = latest_complete(run_dir)
    if latest is None:
        return None
    for generation in sorted(checkpoint_generations(run_dir), reverse=True):
        if generation <= latest and member_path(run_dir, generation, member_id).is_file():
            return generation
    return None
