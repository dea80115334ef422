"""Every Parquet table a run writes: the schemas, the writer and the reader (pyarrow + pandas only).

Layout under ``<run_dir>/`` (hive partitioning, readable by ``pandas.read_parquet(<run_dir>/<table>)``)::

    episodes/generation=<g>/part-<writer>-<seq>.parquet     one row per (member, episode)
    updates/generation=<g>/part-<writer>-<seq>.parquet      one row per (member, A2C update)
    selection/generation=<g>/part-<writer>-<seq>.parquet    one row per (generation, member)
    eval/setting=<url-quoted setting>/part-<writer>-<seq>.parquet
    run/manifest.parquet                                     the one-row run manifest

Every file is written under a hidden temporary name in its final directory and renamed into place
(``os.replace``), and Parquet readers skip names starting with '.', so a reader never sees a partial
file. Each writer process has its own ``writer_id``, so writers never race for a name.

Resume: a run that restarts from the checkpoint of generation g calls :func:`truncate_after` (g) first,
so no row of a later generation is written twice. Contract for the coordinator: a generation's
``selection`` rows are written (and flushed) last, after every member's episodes and updates of that
generation are flushed; :func:`completed_generations` relies on it.

Bounded file count (``run.compact_results``, on by default): once generation g is complete (its checkpoint
marked), :func:`compact` merges each table's files of g into one ``part-compacted.parquet`` whose footer
lists the files it holds (and their row counts), then deletes them. Writing that one file is the commit
point: :func:`read` ignores a file the compacted file lists, so a crash between the write and the deletes
reads every row once, and the next compaction or :func:`remove_writer_rows` deletes the leftovers. A run
then keeps about one file per table and generation (``jobs/cluster.yaml``: ~1,800 instead of ~77,000).
Raw readers (``pandas.read_parquet``) are exact except in that moment between the write and the deletes.

Reading a live run: the driver compacts a generation (and a resume removes files) while a notebook reads.
:func:`read` lists the files and reads them; a listed file that vanished before it was read (compacted,
then deleted), or a compacted file read beside parts and rewritten since it was listed (it may hold them
now), makes it wait a moment, list and read again (at most :data:`READ_ATTEMPTS` times), so a read returns
every row exactly once. A file that vanishes after it was read is harmless: its rows were read once.

This module is the only one that names a column list or a file path of a table: callers use
:func:`row_values` (a mapping's entries that are columns), :func:`failed_eval_row`, :func:`manifest_path`,
:meth:`ResultWriter.remove_generation`, :func:`remove_writer_rows`, :func:`writer_has_rows`,
:func:`has_files` and :func:`generations`.

Every location may be a local path or an object-store URI (``s3://bucket/prefix/run``, see
:mod:`mapper_pbt.results.storage`): ``read("s3://bucket/runs/<run_id>", "episodes")``.

Analysis code reads through :func:`read`, which gives every column its schema dtype (partition
columns int64 or str, never categorical; nullable integers as ``Int64``) and an empty frame with the
schema's columns for a table with no rows yet. A file that is not readable Parquet (a disk error, a stray
file) is refused, not skipped: :func:`read` raises a :class:`ResultsError` naming its path, so ``eval``,
``report`` and ``train --resume`` (:func:`check_files`) stop with one line instead of computing over part of
the rows; moving the file away reads the rest.
"""

from __future__ import annotations

import datetime as dt
import json
import math
import os
import re
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from importlib import metadata
from typing import Any
from urllib.parse import quote, unquote

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.parquet as pq

from ..errors import MapperError
from .files import atomic_write, make_dirs
from .storage import Location, RemotePath, arrow_source, location, reader, remove_tree, retrying


class ResultsError(MapperError, ValueError):
    """A row does not match its table's schema, or a results directory cannot be used."""


_ARROW_TYPES = {
    "int64": pa.int64(),
    "float64": pa.float64(),
    "bool": pa.bool_(),
    "string": pa.string(),
    "timestamp": pa.timestamp("us", tz="UTC"),
}
_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1


@dataclass(frozen=True)
class Column:
    """One column: ``required`` columns (the contract) must be present in every appended row; optional
    ones may be left out (stored as null). ``nullable`` says whether ``None`` is a valid value."""

    name: str
    kind: str  # a key of _ARROW_TYPES
    required: bool = True
    nullable: bool = False
    doc: str = ""

    @property
    def arrow_type(self) -> pa.DataType:
        return _ARROW_TYPES[self.kind]


def _c(name: str, kind: str, doc: str = "", nullable: bool = False) -> Column:
    return Column(name, kind, required=True, nullable=nullable, doc=doc)


def _o(name: str, kind: str, doc: str = "") -> Column:
    return Column(name, kind, required=False, nullable=True, doc=doc)


@dataclass(frozen=True)
class TableSpec:
    """A table: its columns in order, the partition column (None: unpartitioned) and the sort order
    :func:`read` returns rows in."""

    name: str
    columns: tuple[Column, ...]
    partition: str | None
    sort_keys: tuple[str, ...]

    @property
    def column_names(self) -> list[str]:
        return [c.name for c in self.columns]

    def column(self, name: str) -> Column:
        for column in self.columns:
            if column.name == name:
                return column
        raise KeyError(name)

    @property
    def schema(self) -> pa.Schema:
        """The full schema, partition column included."""
        return pa.schema([pa.field(c.name, c.arrow_type, nullable=c.nullable) for c in self.columns])

    @property
    def file_schema(self) -> pa.Schema:
        """The schema inside each file: the partition column lives in the directory name."""
        return pa.schema([f for f in self.schema if f.name != self.partition])


EPISODES = TableSpec("episodes", (
    _c("run_id", "string"),
    _c("stage", "string", "curriculum stage name"),
    _c("generation", "int64", "0-based generation (selection round)"),
    _c("member_id", "int64"),
    _c("episode", "int64", "the member's episode counter, over the whole run"),
    _c("return", "float64", "undiscounted return, summed over the member's agents, mean per agent"),
    _c("success_rate", "float64", "share of agents on their goal at the episode's end"),
    _c("all_success", "bool", "every agent reached its goal"),
    _c("collision_rate", "float64", "share of agents with at least one collision"),
    _c("steps", "int64", "episode length in steps"),
    _c("env_steps", "int64", "the member's agent-steps so far, over the whole run"),
    _c("wall_time_s", "float64", "seconds since the run started"),
    _o("reached_goal", "int64", "agents on their goal at the end"),
    _o("collisions_static", "int64"),
    _o("collisions_agent", "int64"),
    _o("collisions_dynamic", "int64"),
    _o("makespan", "int64", "step at which the last agent arrived; null unless all_success"),
    _o("extra_time_ratio", "float64", "mean over arrived agents of (steps - A* length) / A* length"),
    _o("num_agents", "int64"),
    _o("num_dynamic", "int64"),
    _o("map", "string", "the map the episode was played on, by the identity that rebuilds it (map_source): a "
       "bundled name or .map path, a generate: spec with &seed=N (maps.load_map, `maps generate`), a random "
       "map's name random_HxW_DENSITY_SEED"),
    _o("own_success_rate", "float64", "share of the member's own agents on their goal (shared, mixed: the "
       "member's slots; self: every agent)"),
    _o("dynamic_stuck", "int64", "dynamic obstacles that had not moved for 50 steps at the episode's end"),
), partition="generation", sort_keys=("generation", "member_id", "episode"))

UPDATES = TableSpec("updates", (
    _c("run_id", "string"),
    _c("generation", "int64"),
    _c("member_id", "int64"),
    _c("update", "int64", "the member's update counter, over the whole run"),
    _c("policy_loss", "float64"),
    _c("value_loss", "float64", "mean (R - V)^2 over active samples, before value_coef"),
    _c("entropy", "float64", "mean policy entropy over active samples (nats)"),
    _c("grad_norm", "float64", "global gradient norm before clipping"),
    _c("samples_per_s", "float64"),
    _o("stage", "string"),
    _o("samples", "int64", "active agent-steps in the batch"),
    _o("return_mean", "float64"),
    _o("value_mean", "float64"),
    _o("update_s", "float64"),
    _o("skipped", "bool", "the update was skipped (no active sample or a non-finite gradient)"),
    _o("env_steps", "int64"),
    _o("wall_time_s", "float64"),
    _o("policy_lag", "int64", "shared: the most updates any member's acting weights were behind its learner "
       "when these samples were taken (0 = every agent acted with its member's latest weights)"),
    _o("weight_installs", "int64", "shared: other members' weights (a version new to this generation) that this "
       "member's own worlds installed for this round (its host set's: A - 1 when the worlds draw their members)"),
    _o("weight_bytes", "int64", "shared: the bytes of those weights"),
    _o("piece_bytes", "int64", "shared: the bytes of the rollout pieces this update took from other members' "
       "worlds (batches through the object store)"),
), partition="generation", sort_keys=("generation", "member_id", "update"))

SELECTION = TableSpec("selection", (
    _c("run_id", "string"),
    _c("generation", "int64"),
    _c("member_id", "int64"),
    _c("accumulated_return", "float64", "R_i over the generation's K episodes"),
    _c("normalized_return", "float64", "R_bar_i = R_i / (R_max - R_min); 0 when R_max == R_min"),
    _c("p_replace", "float64", "p_i = 1 - exp(eta (R_bar_i - R_bar_j))"),
    _c("draw", "float64", "m_i ~ U[0, 1)"),
    _c("replaced", "bool", "m_i < p_i: the member took the best member's weights"),
    _c("source_member_id", "int64", "whose weights the member holds after selection"),
    _c("best_member_id", "int64", "j"),
    _c("selection_s", "float64", "seconds spent deciding"),
    _c("copy_s", "float64", "seconds spent copying weights"),
    _o("stage", "string"),
    _o("eta", "float64"),
    _o("fitness", "float64", "what was ranked (evolution.fitness): R_i, the mean success, or success + tie-break"),
    _o("fitness_kind", "string", "evolution.fitness: return, success or success_return"),
    _o("hp_lr", "float64", "the learning rate the member trained with in this generation"),
    _o("hp_entropy_coef", "float64", "its entropy weight"),
    _o("hp_collision_static", "float64", "its static-collision penalty (the reward it learnt from)"),
    _o("hp_collision_agent", "float64", "its agent-collision penalty"),
    _o("hp_collision_dynamic", "float64", "its dynamic-obstacle-collision penalty"),
    _o("explore", "string", "evolution.explore: what the replaced member takes into the next generation "
       "(the winner's values, each resampled or multiplied); null when not explored"),
), partition="generation", sort_keys=("generation", "member_id"))

RUN = TableSpec("run", (
    _c("run_id", "string"),
    _c("config_json", "string", "the validated Config as JSON"),
    _c("git_revision", "string", "null outside a git checkout", nullable=True),
    _c("package_versions_json", "string"),
    _c("start_time", "timestamp"),
    _c("end_time", "timestamp", "null while running", nullable=True),
    _c("status", "string", "running, completed, failed, stopped"),
    _o("init_from_json", "string", "train --init-from: where the initial weights came from (JSON)"),
    _o("budget_json", "string", "agent-steps, generations, wall time and machines of the run (JSON), at its end"),
), partition=None, sort_keys=())

EVAL = TableSpec("eval", (
    _c("run_id", "string"),
    _c("method", "string", "mapper, lra_star, primal_star, ..."),
    _c("suite", "string"),
    _c("setting", "string", "the partition: a name for one (map, agents, dynamic) cell of a sweep"),
    _c("map", "string"),
    _c("num_agents", "int64"),
    _c("num_dynamic", "int64"),
    _c("seed", "int64"),
    _c("episode", "int64"),
    _c("success_rate", "float64", nullable=True),
    _c("all_success", "bool", nullable=True),
    _c("collision_rate", "float64", nullable=True),
    _c("collisions_static", "int64", nullable=True),
    _c("collisions_agent", "int64", nullable=True),
    _c("collisions_dynamic", "int64", nullable=True),
    _c("makespan", "int64", "null unless all agents arrived", nullable=True),
    _c("sum_of_costs", "float64", nullable=True),
    _c("extra_time_ratio", "float64", nullable=True),
    _c("step_time_ms", "float64", "mean decision time per step", nullable=True),
    _c("status", "string", "ok, or failed (the episode raised; see error)"),
    _c("error", "string", "the error message when status is failed", nullable=True),
    _o("checkpoint", "string"),
    _o("steps", "int64"),
    _o("acting", "string", "a learned policy's actions: sampled (the default) or greedy; null for planners"),
    _o("weights_digest", "string", "a learned policy's parameters, sha256 (policy_io.weights_digest); null for "
       "planners and for rows written before it existed"),
    _o("acting_override", "string", "where the policy acted otherwise than it was trained (eval --act, or a "
       "labelled variant such as mapper-general): 'field=value, ...'; null: it acted as trained"),
), partition="setting",
   sort_keys=("setting", "method", "map", "num_agents", "num_dynamic", "seed", "episode"))

#: Every table by name; the only place a column is declared.
ALERTS = TableSpec("alerts", (
    _c("run_id", "string"),
    _c("generation", "int64", "the generation at the end of the window"),
    _c("member_id", "int64", "-1: the population's mean"),
    _c("kind", "string", "'reward hacking' (over run.alert_window) or 'slow reward hacking' (over twice it): "
       "return rose while success fell (mapper_pbt.population.alerts)"),
    _c("window", "int64", "generations compared (first half against second half)"),
    _c("return_change", "float64", "mean return, second half minus first half"),
    _c("success_change", "float64", "mean success, second half minus first half"),
    _c("message", "string"),
), partition="generation", sort_keys=("generation", "member_id"))

TABLES: dict[str, TableSpec] = {spec.name: spec for spec in (EPISODES, UPDATES, SELECTION, RUN, EVAL, ALERTS)}
GENERATION_TABLES = tuple(name for name, spec in TABLES.items() if spec.partition == "generation")
_WRITER_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")


def _spec(table: str) -> TableSpec:
    try:
        return TABLES[table]
    except KeyError:
        raise ResultsError(f"results table {table!r}: unknown; expected one of {sorted(TABLES)}") from None


def _conform(spec: TableSpec, column: Column, value: Any, where: str) -> Any:
    """The value as the Python type arrow stores for ``column``, or a ResultsError naming it."""
    def fail(expected: str) -> ResultsError:
        return ResultsError(f"results table {spec.name!r}, {where}: column {column.name!r} = {value!r} "
                            f"({type(value).__name__}): expected {expected}")

    if value is None or (column.kind != "float64" and isinstance(value, float) and math.isnan(value)):
        if column.nullable:
            return None
        raise fail(f"a value of type {column.kind} (the column is not nullable)")
    kind = column.kind
    if kind == "int64":
        if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
            raise fail("an integer")
        value = int(value)
        if not _INT64_MIN <= value <= _INT64_MAX:
            raise fail("an integer within int64")
        return value
    if kind == "float64":
        is_number = isinstance(value, int | float | np.integer | np.floating)
        if isinstance(value, bool | np.bool_) or not is_number:
            raise fail("a number")
        return float(value)
    if kind == "bool":
        if not isinstance(value, bool | np.bool_):
            raise fail("a bool")
        return bool(value)
    if kind == "string":
        if not isinstance(value, str):
            raise fail("a str")
        return value
    if kind == "timestamp":
        if not isinstance(value, dt.datetime) or value.tzinfo is None or value.utcoffset() is None:
            raise fail("a timezone-aware datetime")
        return value.astimezone(dt.UTC)
    raise AssertionError(f"unknown column kind {kind!r}")  # a bug in a TableSpec above, not user input


def validate_rows(table: str, rows: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Check rows against ``table``'s schema and return them conformed (every column present, optional
    ones filled with None). A missing required column, an unknown column or a value of the wrong type
    raises :class:`ResultsError` naming the table, the row, the column and the value."""
    spec = _spec(table)
    known = set(spec.column_names)
    out = []
    for index, row in enumerate(rows):
        unknown = sorted(set(row) - known)
        if unknown:
            shown = ", ".join(f"{name!r} = {row[name]!r}" for name in unknown)
            raise ResultsError(f"results table {table!r}, row {index}: unknown column {shown}; expected "
                               f"columns of {spec.column_names}")
        conformed = {}
        for column in spec.columns:
            if column.name not in row:
                if column.required:
                    raise ResultsError(f"results table {table!r}, row {index}: column {column.name!r} "
                                       "missing")
                conformed[column.name] = None
            else:
                conformed[column.name] = _conform(spec, column, row[column.name], f"row {index}")
        if spec.partition is not None:
            value = conformed[spec.partition]
            if (isinstance(value, int) and value < 0) or (isinstance(value, str) and not value):
                raise ResultsError(f"results table {table!r}, row {index}: partition column "
                                   f"{spec.partition!r} = {value!r}: expected >= 0 or a non-empty name")
        out.append(conformed)
    return out


def _partition_dir(spec: TableSpec, value: Any) -> str:
    # quote() matches pyarrow's default segment_encoding="uri" for hive partitions.
    return f"{spec.partition}={quote(str(value), safe='')}"


def _write_atomically(table: pa.Table, path: Location) -> None:
    atomic_write(path, lambda handle: pq.write_table(table, handle))


def _read_metadata(path: Location) -> pq.FileMetaData:
    where, filesystem = arrow_source(path)
    if filesystem is None:
        return pq.read_metadata(where)
    return retrying(lambda: pq.read_metadata(where, filesystem=filesystem), f"read {path}")


COMPACTED_NAME = "part-compacted.parquet"
_SOURCES_KEY = b"mapper_pbt.compacted_sources"


def _compacted_sources(path: Location) -> list[tuple[str, int]]:
    """``[(file name, rows), ...]`` a compacted file holds, in its row order (module doc)."""
    metadata = _read_metadata(path).metadata or {}
    raw = metadata.get(_SOURCES_KEY)
    if raw is None:
        return []
    return [(str(name), int(rows)) for name, rows in json.loads(raw)]


def _children(directory: Location) -> list[Location]:
    return list(directory.iterdir()) if directory.is_dir() else []


def _taken_names(directory: Location) -> set[str]:
    """Names of the visible part files in a partition plus those its compacted file holds."""
    names = {p.name for p in _children(directory)}
    if COMPACTED_NAME in names:
        names |= {name for name, _ in _compacted_sources(directory / COMPACTED_NAME)}
    return names


def _arrow_table(schema: pa.Schema, rows: list[dict[str, Any]]) -> pa.Table:
    return pa.Table.from_pydict({field.name: pa.array([row[field.name] for row in rows], type=field.type)
                                 for field in schema}, schema=schema)


class ResultWriter:
    """Buffers validated rows per (table, partition) and writes each buffer as one Parquet file.

    ``append`` validates at once (the error names the table, column and value) and fills ``run_id``
    when a row leaves it out; ``flush`` writes every buffer (also when a buffer reaches ``flush_rows``,
    and on leaving a ``with`` block). One ``writer_id`` per process: it names the files, and the
    sequence number continues from the files this writer id already left in a partition (a resumed
    writer never overwrites its earlier files).
    """

    def __init__(self, run_dir: str | os.PathLike[str], run_id: str, writer_id: str = "driver",
                 flush_rows: int = 50_000) -> None:
        if not _WRITER_ID.fullmatch(writer_id):
            raise ResultsError(f"writer_id = {writer_id!r}: expected letters, digits, '_', '.', '-', not "
                               "starting with '.', '_' or '-'")
        if not run_id:
            raise ResultsError("run_id: expected a non-empty string")
        self.run_dir = location(run_dir)
        self.run_id = run_id
        self.writer_id = writer_id
        self.flush_rows = flush_rows
        self._buffers: dict[tuple[str, Any], list[dict[str, Any]]] = {}
        self._next_sequence: dict[Location, int] = {}

    def __enter__(self) -> ResultWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.flush()

    def append(self, table: str, rows: Iterable[Mapping[str, Any]]) -> None:
        """Validate ``rows`` for ``table`` and buffer them (nothing is written until a flush)."""
        spec = _spec(table)
        filled = []
        for index, row in enumerate(rows):
            run_id = row.get("run_id", self.run_id)
            if run_id != self.run_id:
                raise ResultsError(f"results table {table!r}, row {index}: column 'run_id' = {run_id!r}: "
                                   f"expected this writer's run {self.run_id!r}")
            filled.append({**row, "run_id": run_id})
        for row in validate_rows(table, filled):
            key = (table, row[spec.partition] if spec.partition else None)
            buffer = self._buffers.setdefault(key, [])
            buffer.append(row)
            if len(buffer) >= self.flush_rows:
                self._flush_one(key)

    def discard(self) -> None:
        """Drop every buffered row unwritten (a generation that is rolled back)."""
        self._buffers.clear()

    def flush(self) -> list[Location]:
        """Write every buffered partition; returns the files written."""
        return [path for key in list(self._buffers) if (path := self._flush_one(key)) is not None]

    def _flush_one(self, key: tuple[str, Any]) -> Location | None:
        rows = self._buffers.pop(key, [])
        if not rows:
            return None
        table, partition = key
        spec = TABLES[table]
        directory = self.run_dir / table
        if spec.partition is not None:
            directory = directory / _partition_dir(spec, partition)
        make_dirs(directory)
        sequence = self._sequence(directory)
        path = directory / f"part-{self.writer_id}-{sequence:06d}.parquet"
        _write_atomically(_arrow_table(spec.file_schema, rows), path)
        return path

    def _sequence(self, directory: Location) -> int:
        if directory not in self._next_sequence:
            pattern = re.compile(rf"part-{re.escape(self.writer_id)}-(\d+)\.parquet")
            taken = [int(m.group(1)) for name in _taken_names(directory) if (m := pattern.fullmatch(name))]
            self._next_sequence[directory] = max(taken, default=-1) + 1
        sequence = self._next_sequence[directory]
        self._next_sequence[directory] = sequence + 1
        return sequence

    def write_manifest(self, config_json: str | Mapping[str, Any], start_time: dt.datetime,
                       status: str = "running", end_time: dt.datetime | None = None,
                       git_revision: str | None = None,
                       package_versions_json: str | Mapping[str, str] | None = None,
                       init_from_json: str | Mapping[str, Any] | None = None,
                       budget_json: str | Mapping[str, Any] | None = None) -> Location:
        """(Re)write the one-row ``run`` manifest atomically; call at the start and again at the end.
        Mappings are dumped as sorted JSON; ``package_versions_json`` defaults to
        :func:`package_versions`."""
        if not isinstance(config_json, str):
            config_json = json.dumps(config_json, sort_keys=True, default=str)
        if package_versions_json is None:
            package_versions_json = package_versions()
        if not isinstance(package_versions_json, str):
            package_versions_json = json.dumps(dict(package_versions_json), sort_keys=True)
        optional = {name: value if value is None or isinstance(value, str)
                    else json.dumps(dict(value), sort_keys=True, default=str)
                    for name, value in (("init_from_json", init_from_json), ("budget_json", budget_json))}
        rows = validate_rows("run", [{
            "run_id": self.run_id, "config_json": config_json, "git_revision": git_revision,
            "package_versions_json": package_versions_json, "start_time": start_time, "end_time": end_time,
            "status": status, **optional}])
        path = manifest_path(self.run_dir)
        make_dirs(path.parent)
        _write_atomically(_arrow_table(RUN.file_schema, rows), path)
        return path

    def remove_generation(self, generation: int, tables: Iterable[str] = GENERATION_TABLES) -> list[Location]:
        """Drop this writer's buffered rows of ``generation`` and delete its written ones (its own files and
        its rows inside a compacted file) from ``tables``: a generation that is run again after an attempt
        that died or was rolled back writes no row twice. Returns the files removed or rewritten."""
        tables = tuple(tables)
        for name in tables:
            if name not in GENERATION_TABLES:
                raise ResultsError(f"results table {name!r}: not partitioned by generation; expected one of "
                                   f"{list(GENERATION_TABLES)}")
        for key in [k for k in self._buffers if k[0] in tables and k[1] == generation]:
            del self._buffers[key]
        for name in tables:
            self._next_sequence.pop(self.run_dir / name / _partition_dir(TABLES[name], generation), None)
        return remove_writer_rows(self.run_dir, self.writer_id, [generation], tables)

    def truncate_after(self, generation: int) -> list[Location]:
        """Drop buffered rows and written partitions of generations > ``generation`` (see module doc)."""
        for key in [k for k in self._buffers if k[0] in GENERATION_TABLES and k[1] > generation]:
            del self._buffers[key]
        self._next_sequence.clear()
        return truncate_after(self.run_dir, generation)


_RECORDED_PACKAGES = ("mapper-pbt", "numpy", "numba", "torch", "ray", "pyarrow", "pandas", "pydantic",
                      "gymnasium", "pettingzoo")


def manifest_path(run_dir: str | os.PathLike[str] | RemotePath) -> Location:
    """``<run_dir>/run/manifest.parquet``: the one file of the ``run`` table."""
    return location(run_dir) / RUN.name / "manifest.parquet"


def row_values(table: str, values: Mapping[str, Any]) -> dict[str, Any]:
    """The entries of ``values`` that are columns of ``table`` (a learner's statistics, say, of which the
    ``updates`` table keeps its own columns); other keys are left out."""
    spec = _spec(table)
    return {name: values[name] for name in spec.column_names if name in values}


def failed_eval_row(identity: Mapping[str, Any], error: str) -> dict[str, Any]:
    """An ``eval`` row for an episode that raised: ``identity`` (which episode: run, method, suite, setting,
    map, agents, seed, episode, ...) with status 'failed', the error message (at most 2,000 characters) and
    every measured column null."""
    known = set(EVAL.column_names)
    unknown = sorted(set(identity) - known)
    if unknown:
        raise ResultsError(f"results table 'eval': failed row: unknown column(s) {unknown}; expected columns of "
                           f"{EVAL.column_names}")
    measured = {c.name: None for c in EVAL.columns if c.nullable and c.name not in identity}
    return {**measured, **identity, "status": "failed", "error": str(error)[:2000]}


def package_versions(names: Iterable[str] = _RECORDED_PACKAGES) -> dict[str, str]:
    """Installed versions of ``names`` (read from package metadata; nothing is imported)."""
    versions = {}
    for name in names:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def _partition_values(run_dir: Location, table: str) -> dict[Any, Location]:
    spec = _spec(table)
    directory = location(run_dir) / table
    if spec.partition is None or not directory.is_dir():
        return {}
    prefix = f"{spec.partition}="
    found: dict[Any, Location] = {}
    for path in directory.iterdir():
        if path.is_dir() and path.name.startswith(prefix):
            raw = path.name[len(prefix):]
            if spec.partition == "generation":
                if raw.isdigit():
                    found[int(raw)] = path
            else:
                found[unquote(raw)] = path
    return found


def truncate_after(run_dir: str | os.PathLike[str] | RemotePath, generation: int) -> list[Location]:
    """Remove the partitions of generations > ``generation`` from every generation-partitioned table,
    so that a run resumed from the checkpoint of ``generation`` writes no row twice. Locally each partition
    is renamed to a hidden name first (readers skip it at once), then deleted. Returns the removed paths."""
    run_dir = location(run_dir)
    removed = []
    for table in GENERATION_TABLES:
        for value, path in sorted(_partition_values(run_dir, table).items()):
            if value > generation:
                remove_tree(path)
                removed.append(path)
    return removed


def _writer_pattern(writer_id: str) -> re.Pattern[str]:
    return re.compile(rf"part-{re.escape(writer_id)}-\d+\.parquet")


def remove_writer_rows(run_dir: str | os.PathLike[str] | RemotePath, writer_id: str,
                       generations: Iterable[int], tables: Iterable[str] = GENERATION_TABLES) -> list[Location]:
    """Delete one writer's rows of ``generations`` from ``tables`` (default: every generation table): its
    files (``part-<writer_id>-*``), and its rows inside a compacted file (rewritten without them). A resume
    does it for a member that restarts from an older checkpoint, so its counters match its rows; a member
    does it (:meth:`ResultWriter.remove_generation`) before it runs a generation again. Returns the files
    removed or rewritten."""
    removed: list[Location] = []
    pattern = _writer_pattern(writer_id)
    run_dir = location(run_dir)
    for table in tables:
        spec = _spec(table)
        for value in sorted(set(generations)):
            path = run_dir / table / _partition_dir(spec, value)
            children = _children(path)
            for part in children:
                if pattern.fullmatch(part.name):
                    part.unlink(missing_ok=True)
                    removed.append(part)
            if not any(p.name == COMPACTED_NAME for p in children):
                continue
            compacted = path / COMPACTED_NAME
            sources = _compacted_sources(compacted)
            if not any(pattern.fullmatch(name) and rows for name, rows in sources):
                continue
            arrow = pq.read_table(reader(compacted))
            keep, kept_sources, offset = [], [], 0
            for name, rows in sources:
                if not pattern.fullmatch(name):
                    keep.append(arrow.slice(offset, rows))
                    kept_sources.append((name, rows))
                offset += rows
            _write_compacted(compacted, pa.concat_tables(keep) if keep else arrow.slice(0, 0), kept_sources)
            removed.append(compacted)
    return removed


def writer_has_rows(run_dir: str | os.PathLike[str] | RemotePath, writer_id: str, table: str, generation: int) -> bool:
    """Whether ``writer_id`` has rows of ``generation`` in ``table`` (its own files or a compacted file)."""
    spec = _spec(table)
    directory = location(run_dir) / table / _partition_dir(spec, generation)
    pattern = _writer_pattern(writer_id)
    names = [p.name for p in _children(directory)]
    if any(pattern.fullmatch(name) for name in names):
        return True
    return COMPACTED_NAME in names and any(
        pattern.fullmatch(name) and rows for name, rows in _compacted_sources(directory / COMPACTED_NAME))


def _write_compacted(path: Location, table: pa.Table, sources: list[tuple[str, int]]) -> None:
    metadata = dict(table.schema.metadata or {})
    metadata[_SOURCES_KEY] = json.dumps(sources).encode()
    _write_atomically(table.replace_schema_metadata(metadata), path)


def compact(run_dir: str | os.PathLike[str] | RemotePath, generation: int) -> list[Location]:
    """Merge every generation table's files of ``generation`` into one compacted file per table (module
    doc); call only once the generation is complete (no writer adds rows to it any more). Returns the
    compacted files written."""
    run_dir = location(run_dir)
    written = []
    for table in GENERATION_TABLES:
        spec = TABLES[table]
        directory = run_dir / table / _partition_dir(spec, generation)
        files = {p.name: p for p in _children(directory)
                 if p.name.endswith(".parquet") and not p.name.startswith((".", "_"))}
        compacted = directory / COMPACTED_NAME
        held = _compacted_sources(compacted) if COMPACTED_NAME in files else []
        held_names = {name for name, _ in held}
        new = sorted(name for name in files if name != COMPACTED_NAME and name not in held_names)
        if new:
            parts = [pq.read_table(reader(compacted))] if held else []
            sources = list(held)
            for name in new:
                part = pq.read_table(reader(files[name]), schema=spec.file_schema)
                parts.append(part.replace_schema_metadata(None))
                sources.append((name, part.num_rows))
            merged = pa.concat_tables([p.replace_schema_metadata(None).cast(spec.file_schema) for p in parts])
            _write_compacted(compacted, merged, sources)  # the commit point: read() ignores the sources now
            written.append(compacted)
        for name in sorted(files):
            if name != COMPACTED_NAME and (name in held_names or name in new):
                files[name].unlink(missing_ok=True)
    return written


def _visible_files(directory: Location) -> list[Location]:
    return sorted(path for path in directory.rglob("*.parquet")
                  if not any(part.startswith((".", "_")) for part in path.relative_to(directory).parts))


def _unreadable(path: Location) -> str | None:
    try:
        _read_metadata(path)
    except (pa.ArrowException, OSError) as error:
        return " ".join(str(error).split())[:200] or type(error).__name__
    return None


def _corrupt_file_error(files: Iterable[Location | str], error: BaseException, where: Location) -> ResultsError:
    for path in files:
        reason = _unreadable(location(path))
        if reason is not None:
            return ResultsError(f"results file {str(path)!r}: not readable Parquet ({reason}); expected a file "
                                "written by mapper-pbt: move it away to read the rest of the table")
    reason = " ".join(str(error).split())[:300]
    return ResultsError(f"results table {str(where)!r}: cannot read ({type(error).__name__}: {reason})")


def check_files(run_dir: str | os.PathLike[str] | RemotePath, up_to: int | None = None) -> int:
    """Check the footer of every visible file of the run's tables (generation-partitioned ones only up to
    generation ``up_to`` when given): raises a :class:`ResultsError` naming the first unreadable file.
    ``train --resume`` calls it before it deletes anything. Returns the number of files checked."""
    run_dir = location(run_dir)
    checked = 0
    for table, spec in TABLES.items():
        directory = run_dir / table
        if not directory.is_dir():
            continue
        kept = [directory]
        if spec.partition == "generation" and up_to is not None:
            kept = [path for value, path in sorted(_partition_values(run_dir, table).items()) if value <= up_to]
        for path in (file for d in kept for file in _visible_files(d)):
            reason = _unreadable(path)
            if reason is not None:
                raise _corrupt_file_error([path], RuntimeError(reason), directory)
            checked += 1
    return checked


def has_files(run_dir: str | os.PathLike[str] | RemotePath, table: str) -> bool:
    """Whether ``table`` has at least one written (visible) file under ``run_dir``; no file is read."""
    directory = location(run_dir) / _spec(table).name
    return directory.is_dir() and _has_data(directory)


def _has_data(directory: Location) -> bool:
    # The files a Parquet reader would see: none of the path's parts hidden (temporary or removed).
    return any(not any(part.startswith((".", "_")) for part in path.relative_to(directory).parts)
               for path in directory.rglob("*.parquet"))


def generations(run_dir: str | os.PathLike[str] | RemotePath, table: str) -> set[int]:
    """Generations that have at least one written file in ``table`` (a generation-partitioned table)."""
    if table not in GENERATION_TABLES:
        raise ResultsError(f"results table {table!r}: not partitioned by generation; expected one of "
                           f"{list(GENERATION_TABLES)}")
    return {g for g, path in _partition_values(location(run_dir), table).items() if _has_data(path)}


def completed_generations(run_dir: str | os.PathLike[str] | RemotePath) -> set[int]:
    """Generations whose ``selection`` rows are written: by the coordinator's contract (module doc),
    every other row of those generations is written too."""
    return generations(run_dir, "selection")


def empty_frame(table: str) -> pd.DataFrame:
    """A frame with ``table``'s columns and dtypes and no rows."""
    return _to_pandas(_spec(table), _spec(table).schema.empty_table())


def _to_pandas(spec: TableSpec, table: pa.Table) -> pd.DataFrame:
    frame = table.select(spec.column_names).to_pandas()
    for column in spec.columns:
        # Fixed dtypes whatever the data: nullable ints and bools would otherwise turn float or object
        # depending on whether a null happens to be present.
        if column.kind == "int64":
            frame[column.name] = frame[column.name].astype("Int64" if column.nullable else "int64")
        elif column.kind == "bool":
            frame[column.name] = frame[column.name].astype("boolean" if column.nullable else "bool")
        elif column.kind == "float64":
            frame[column.name] = frame[column.name].astype("float64")
    return frame


#: How many times :func:`read` lists a table again when its files changed under it (module doc, "Reading a
#: live run"); each retry follows a compaction or a resume's deletes, which are seconds apart.
READ_ATTEMPTS = 20


@dataclass(frozen=True)
class _Listing:
    """The files :func:`read` is about to read, and what each compacted file among them held then."""

    files: tuple[Location, ...]
    held: Mapping[Location, tuple[tuple[str, int], ...]]


def _list_readable(directory: Location) -> _Listing:
    files = _visible_files(directory)
    held = {path: tuple(_compacted_sources(path)) for path in files if path.name == COMPACTED_NAME}
    taken = {path.parent / name for path, sources in held.items() for name, _ in sources}
    return _Listing(tuple(path for path in files if path not in taken), held)


def _read_twice(listing: _Listing) -> bool:
    """Whether rows read through ``listing`` may include some twice: a compacted file that was read beside
    part files was rewritten since it was listed (a compaction that ran again), so it may hold them too. A
    file that vanished after it was read is harmless: its rows were read once."""
    parents = {path.parent for path in listing.files if path.name != COMPACTED_NAME}
    return any(tuple(_compacted_sources(path)) != sources for path, sources in listing.held.items()
               if path.parent in parents)


def _changed(directory: Location, listing: _Listing) -> bool:
    """Whether the table's files changed since ``listing``: one of its files vanished (compacted then deleted,
    or removed by a resume), or a compacted file among them was rewritten."""
    try:
        now = _list_readable(directory)
    except (pa.ArrowException, OSError):
        return True
    return not set(listing.files) <= set(now.files) or any(now.held.get(path) != sources
                                                         for path, sources in listing.held.items())


def read(run_dir: str | os.PathLike[str] | RemotePath, table: str) -> pd.DataFrame:
    """All rows of ``table`` under ``run_dir`` (a path or an object-store URI) as a DataFrame with the
    schema's columns and dtypes, sorted by the table's keys. Files written before an optional column existed
    read it as null; a file that a compacted file holds is read once (module doc).

    Safe on a live run: when the table's files change between the listing and the reading (the driver
    compacted a generation, or a resume removed files), it lists and reads again, up to
    :data:`READ_ATTEMPTS` times, so every row is returned exactly once."""
    spec = _spec(table)
    directory = location(run_dir) / table
    partitioning = None
    if spec.partition is not None:
        field = spec.schema.field(spec.partition)
        partitioning = ds.partitioning(pa.schema([field]), flavor="hive")
    for attempt in range(READ_ATTEMPTS):
        last = attempt == READ_ATTEMPTS - 1
        if attempt:
            time.sleep(min(0.01 * 2**attempt, 1.0))  # let the compaction (or the resume) finish its deletes
        try:
            listing = _list_readable(directory)
        except (pa.ArrowException, OSError) as error:
            if last:
                raise _corrupt_file_error(_visible_files(directory), error, directory) from None
            continue  # a compacted file replaced or a partition removed while listing: list again
        if not listing.files:
            return empty_frame(table)
        base, filesystem = arrow_source(directory)
        try:
            def load(listing: Any = listing, filesystem: Any = filesystem, base: str = base) -> pa.Table:
                return ds.dataset([arrow_source(path)[0] for path in listing.files], format="parquet",
                                  filesystem=filesystem, partitioning=partitioning, partition_base_dir=base,
                                  schema=spec.schema).to_table()

            arrow = load() if filesystem is None else retrying(load, f"read {directory}")
        except (pa.ArrowException, OSError) as error:
            if not last and _changed(directory, listing):
                continue
            raise _corrupt_file_error(listing.files, error, directory) from None
        if _read_twice(listing):
            continue
        frame = _to_pandas(spec, arrow)
        if spec.sort_keys:
            frame = frame.sort_values(list(spec.sort_keys), kind="stable")
        return frame.reset_index(drop=True)
    raise ResultsError(f"results table {str(directory)!r}: its files changed while being read, "
                       f"{READ_ATTEMPTS} times in a row; expected them to settle (is something rewriting them "
                       "in a loop?)")
