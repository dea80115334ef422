"""Changing the files a run already wrote: :func:`truncate_after` (a resume), :func:`remove_writer_rows` (a
member's unfinished generation), :func:`writer_has_rows` and :func:`compact` (a generation's files merged into
one, the commit point described in :mod:`mapper_pbt.results.tables`)."""

from __future__ import annotations

import json
from collections.abc import Iterable

import pyarrow as pa
import pyarrow.parquet as pq

from .layout import (
    _SOURCES_KEY,
    COMPACTED_NAME,
    _children,
    _compacted_sources,
    _partition_values,
    _write_atomically,
    _writer_pattern,
)
from .run_dir import RunDir, RunDirLike
from .schema import GENERATION_TABLES, TABLES, _spec
from .storage import Location, reader, remove_tree


def truncate_after(run_dir: RunDirLike, generation: int) -> list[Location]:
    """Remove the partitions of generations > ``generation`` from every generation-partitioned table,
    so that a run resumed from the checkpoint of ``generation`` writes no row twice. Locally each partition
    is renamed to a hidden name first (readers skip it at once), then deleted. Returns the removed paths."""
    removed = []
    for table in GENERATION_TABLES:
        for value, path in sorted(_partition_values(run_dir, table).items()):
            if value > generation:
                remove_tree(path)
                removed.append(path)
    return removed


def remove_writer_rows(run_dir: RunDirLike, writer_id: str,
                       generations: Iterable[int], tables: Iterable[str] = GENERATION_TABLES) -> list[Location]:
    """Delete one writer's rows of ``generations`` from ``tables`` (default: every generation table): its
    files (``part-<writer_id>-*``), and its rows inside a compacted file (rewritten without them). A resume
    does it for a member that restarts from an older checkpoint, so its counters match its rows; a member
    does it (:meth:`ResultWriter.remove_generation`) before it runs a generation again. Returns the files
    removed or rewritten."""
    removed: list[Location] = []
    pattern = _writer_pattern(writer_id)
    run_dir = RunDir.of(run_dir)
    for table in tables:
        spec = _spec(table)
        for value in sorted(set(generations)):
            path = run_dir.partition(table, spec.partition, value)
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


def writer_has_rows(run_dir: RunDirLike, writer_id: str, table: str, generation: int) -> bool:
    """Whether ``writer_id`` has rows of ``generation`` in ``table`` (its own files or a compacted file)."""
    spec = _spec(table)
    directory = RunDir.of(run_dir).partition(table, spec.partition, generation)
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


def compact(run_dir: RunDirLike, generation: int) -> list[Location]:
    """Merge every generation table's files of ``generation`` into one compacted file per table (module
    doc); call only once the generation is complete (no writer adds rows to it any more). Returns the
    compacted files written."""
    run_dir = RunDir.of(run_dir)
    written = []
    for table in GENERATION_TABLES:
        spec = TABLES[table]
        directory = run_dir.partition(table, spec.partition, generation)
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
