"""A run's directory: every path of a run, named once (:class:`RunDir`).

Layout under ``<output>/<run_id>/`` (a local directory or an object-store prefix, see
:mod:`mapper_pbt.results.storage`)::

    lock.json                                       the run's lease (mapper_pbt.results.lock)
    run/manifest.parquet                            the one-row run manifest
    <table>/<column>=<value>/part-*.parquet         a table's partitions (mapper_pbt.results.tables)
    checkpoints/latest.json                         the newest complete checkpoint (mapper_pbt.learning.checkpoint)
    checkpoints/generation=<g>/member_<i>.pt        a member's checkpoint of generation g
    checkpoints/generation=<g>/member_<i>.trained.pt, .replaced.json, .fenced.json
    checkpoints/generation=<g>/coordinator.pt       the coordinator's
    init/weights.pt                                 the weights of ``train --init-from``

The command that owns a run (``train``, ``eval``) builds its ``RunDir`` once (:meth:`RunDir.under`) and passes
it down: to the lease, the writers, the members and the coordinator (it pickles to Ray as its URI or path).
Library functions that take a run directory also take a path or a URI, made a ``RunDir`` by :meth:`RunDir.of`
(which returns a ``RunDir`` as it is), for the tests, notebooks and scripts that name one.

The checkpoint layout is parsed here only: :func:`generation_of` (a ``generation=<g>`` directory's name),
:func:`member_of` (a ``member_<i>.pt`` file's name) and :func:`checkpoint_place` (a member file's run,
generation and member). What a file holds, and the rules over them (complete, prune, resume), stay with
their owners (``learning/checkpoint.py``, the tables' modules); this module imports only the storage seam.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from typing import Any
from urllib.parse import quote, unquote

from .storage import Location, RemotePath, location

LEASE_NAME = "lock.json"
CHECKPOINTS_NAME = "checkpoints"
LATEST_NAME = "latest.json"
COORDINATOR_NAME = "coordinator.pt"
MANIFEST_TABLE, MANIFEST_NAME = "run", "manifest.parquet"
INIT_DIR, INIT_WEIGHTS_NAME = "init", "weights.pt"

_GENERATION_DIR = re.compile(r"generation=(\d+)")
_MEMBER_FILE = re.compile(r"member_(\d+)\.pt")


def generation_of(name: str) -> int | None:
    """g of a checkpoint directory named ``generation=<g>``; None for any other name."""
    match = _GENERATION_DIR.fullmatch(name)
    return int(match.group(1)) if match else None


def member_of(name: str) -> int | None:
    """i of a member checkpoint file named ``member_<i>.pt``; None for any other name (``.trained.pt`` too)."""
    match = _MEMBER_FILE.fullmatch(name)
    return int(match.group(1)) if match else None


def partition_name(column: str, value: Any) -> str:
    """``<column>=<value>``, the value URL-quoted (pyarrow's default ``segment_encoding="uri"`` for hive
    partitions)."""
    return f"{column}={quote(str(value), safe='')}"


def partition_value(column: str, name: str) -> str | None:
    """The (unquoted) value of a partition directory named ``<column>=<value>``; None for any other name."""
    prefix = f"{column}="
    return unquote(name[len(prefix):]) if name.startswith(prefix) else None


class RunDir:
    """The directory of one run (module doc): its root (a local ``Path`` or a ``RemotePath``) and every path
    under it. Immutable; equal when the roots are; pickled as its root."""

    __slots__ = ("root",)
    root: Location

    def __init__(self, root: str | os.PathLike[str] | RemotePath) -> None:
        object.__setattr__(self, "root", location(root))

    @classmethod
    def of(cls, spec: RunDirLike) -> RunDir:
        """``spec`` as a RunDir: itself when it is one, else a path or URI (``s3://bucket/runs/<run_id>``)."""
        return spec if isinstance(spec, RunDir) else cls(spec)

    @classmethod
    def under(cls, output: str | os.PathLike[str] | RemotePath, run_id: str) -> RunDir:
        """``<output>/<run_id>``: where the ``train`` and ``eval`` commands put a run."""
        return cls(location(output) / run_id)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"RunDir is immutable ({name})")

    def __reduce__(self) -> tuple[Any, ...]:
        return (RunDir, (self.root,))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, RunDir) and self.root == other.root

    def __hash__(self) -> int:
        return hash(("RunDir", self.root))

    def __str__(self) -> str:
        return str(self.root)

    def __repr__(self) -> str:
        return f"RunDir({str(self.root)!r})"

    # ------------------------------------------------------------------ the directory itself
    @property
    def name(self) -> str:
        return self.root.name

    @property
    def is_remote(self) -> bool:
        return isinstance(self.root, RemotePath)

    def exists(self) -> bool:
        return self.root.exists()

    def is_dir(self) -> bool:
        return self.root.is_dir()

    # ------------------------------------------------------------------ the lease and the manifest
    @property
    def lease(self) -> Location:
        return self.root / LEASE_NAME

    @property
    def manifest(self) -> Location:
        """``run/manifest.parquet``: the one file of the ``run`` table."""
        return self.root / MANIFEST_TABLE / MANIFEST_NAME

    # ------------------------------------------------------------------ tables
    def table(self, name: str) -> Location:
        """``<table>/``: every file of a table lies under it."""
        return self.root / name

    def partition(self, table: str, column: str, value: Any) -> Location:
        """``<table>/<column>=<value>/`` (:func:`partition_name`)."""
        return self.table(table) / partition_name(column, value)

    # ------------------------------------------------------------------ checkpoints
    @property
    def checkpoints(self) -> Location:
        return self.root / CHECKPOINTS_NAME

    @property
    def latest(self) -> Location:
        """``checkpoints/latest.json``: which generation is the newest complete checkpoint."""
        return self.checkpoints / LATEST_NAME

    def generation(self, generation: int) -> Location:
        """``checkpoints/generation=<g>/``."""
        return self.checkpoints / f"generation={generation}"

    def member(self, generation: int, member_id: int) -> Location:
        """``checkpoints/generation=<g>/member_<i>.pt``: the member's checkpoint of generation g."""
        return self.generation(generation) / f"member_{member_id}.pt"

    def trained(self, generation: int, member_id: int) -> Location:
        """``member_<i>.trained.pt``: the member's state after training g, before selection."""
        return self.member(generation, member_id).with_suffix(".trained.pt")

    def replaced(self, generation: int, member_id: int) -> Location:
        """``member_<i>.replaced.json``: the member took another's state in the selection of g."""
        return self.member(generation, member_id).with_suffix(".replaced.json")

    def fence(self, generation: int, member_id: int) -> Location:
        """``member_<i>.fenced.json``: generation g went on without the member."""
        return self.member(generation, member_id).with_suffix(".fenced.json")

    def coordinator(self, generation: int) -> Location:
        return self.generation(generation) / COORDINATOR_NAME

    @property
    def initial_weights(self) -> Location:
        """``init/weights.pt``: the weights ``train --init-from`` gives a member without a checkpoint."""
        return self.root / INIT_DIR / INIT_WEIGHTS_NAME

    def checkpoint_generations(self) -> list[int]:
        """Generations with a checkpoint directory (complete or not), ascending."""
        if not self.checkpoints.is_dir():
            return []
        return sorted(g for p in self.checkpoints.iterdir() if p.is_dir() and (g := generation_of(p.name)) is not None)

    def member_files(self, generation: int) -> dict[int, Location]:
        """``{member_id: member_<i>.pt}`` of generation g's directory."""
        return {m: p for p in self.generation(generation).iterdir() if (m := member_of(p.name)) is not None}


RunDirLike = RunDir | str | os.PathLike | RemotePath  # what a function that takes a run directory accepts


@dataclass(frozen=True)
class CheckpointPlace:
    """Where a member checkpoint file lies: its run (None outside a run's layout), generation and member id."""

    run: RunDir | None
    generation: int | None
    member_id: int | None


def checkpoint_place(path: Location) -> CheckpointPlace:
    """The run, generation and member of a file at ``<run>/checkpoints/generation=<g>/member_<i>.pt``; for a
    file elsewhere, no run nor generation (and the member id when its name is ``member_<i>.pt``)."""
    member = member_of(path.name)
    generation = generation_of(path.parent.name)
    if member is not None and generation is not None and path.parent.parent.name == CHECKPOINTS_NAME:
        return CheckpointPlace(RunDir(path.parent.parent.parent), generation, member)
    return CheckpointPlace(None, None, member)
