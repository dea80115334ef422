"""The files of a table (``part-<writer>-<seq>.parquet``, the compacted file and the footer key that lists what
it holds), a table's partitions found on disk, and the atomic write of one file. Part of
:mod:`mapper_pbt.results.tables`; the only module that spells a part file's name. The directories they lie in
(``<table>/generation=<g>/``, ``run/manifest.parquet``) are :class:`~mapper_pbt.results.run_dir.RunDir`'s."""

from __future__ import annotations

import json
import re
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from .files import atomic_write
from .run_dir import RunDir, RunDirLike, partition_name, partition_value
from .schema import _spec
from .storage import Location, arrow_source, retrying

_WRITER_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")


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


def manifest_path(run_dir: RunDirLike) -> Location:
    """``<run_dir>/run/manifest.parquet``: the one file of the ``run`` table."""
    return RunDir.of(run_dir).manifest


def _partition_values(run_dir: RunDirLike, table: str) -> dict[Any, Location]:
    spec = _spec(table)
    directory = RunDir.of(run_dir).table(table)
    if spec.partition is None or not directory.is_dir():
        return {}
    found: dict[Any, Location] = {}
    for path in directory.iterdir():
        if path.is_dir() and (raw := partition_value(spec.partition, path.name)) is not None:
            if spec.partition == "generation":
                if raw.isdigit() and partition_name(spec.partition, raw) == path.name:  # digits, not escaped
                    found[int(raw)] = path
            else:
                found[raw] = path
    return found


def _writer_pattern(writer_id: str) -> re.Pattern[str]:
    return re.compile(rf"part-{re.escape(writer_id)}-\d+\.parquet")


def _visible_files(directory: Location) -> list[Location]:
    return sorted(path for path in directory.rglob("*.parquet")
                  if not any(part.startswith((".", "_")) for part in path.relative_to(directory).parts))
