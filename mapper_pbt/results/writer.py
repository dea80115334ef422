"""The :class:`ResultWriter` (buffered, validated rows of one writer process, one Parquet file per flush) and
the package versions a run manifest records. Part of :mod:`mapper_pbt.results.tables`."""

from __future__ import annotations

import datetime as dt
import json
import re
from collections.abc import Iterable, Mapping
from importlib import metadata
from typing import Any

from .compaction import remove_writer_rows, truncate_after
from .files import make_dirs
from .layout import _WRITER_ID, _arrow_table, _taken_names, _write_atomically, manifest_path
from .run_dir import RunDir, RunDirLike
from .schema import GENERATION_TABLES, RUN, TABLES, ResultsError, _spec, validate_rows
from .storage import Location


class ResultWriter:
    """Buffers validated rows per (table, partition) and writes each buffer as one Parquet file.

    ``append`` validates at once (the error names the table, column and value) and fills ``run_id``
    when a row leaves it out; ``flush`` writes every buffer (also when a buffer reaches ``flush_rows``,
    and on leaving a ``with`` block). One ``writer_id`` per process: it names the files, and the
    sequence number continues from the files this writer id already left in a partition (a resumed
    writer never overwrites its earlier files).
    """

    def __init__(self, run_dir: RunDirLike, run_id: str, writer_id: str = "driver",
                 flush_rows: int = 50_000) -> None:
        if not _WRITER_ID.fullmatch(writer_id):
            raise ResultsError(f"writer_id = {writer_id!r}: expected letters, digits, '_', '.', '-', not "
                               "starting with '.', '_' or '-'")
        if not run_id:
            raise ResultsError("run_id: expected a non-empty string")
        self.run_dir = RunDir.of(run_dir)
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
        directory = self.run_dir.table(table)
        if spec.partition is not None:
            directory = self.run_dir.partition(table, spec.partition, partition)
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
            self._next_sequence.pop(self.run_dir.partition(name, TABLES[name].partition, generation), None)
        return remove_writer_rows(self.run_dir, self.writer_id, [generation], tables)

    def truncate_after(self, generation: int) -> list[Location]:
        """Drop buffered rows and written partitions of generations > ``generation`` (see module doc)."""
        for key in [k for k in self._buffers if k[0] in GENERATION_TABLES and k[1] > generation]:
            del self._buffers[key]
        self._next_sequence.clear()
        return truncate_after(self.run_dir, generation)


_RECORDED_PACKAGES = ("mapper-pbt", "numpy", "numba", "torch", "ray", "pyarrow", "pandas", "pydantic",
                      "gymnasium", "pettingzoo")


def package_versions(names: Iterable[str] = _RECORDED_PACKAGES) -> dict[str, str]:
    """Installed versions of ``names`` (read from package metadata; nothing is imported)."""
    versions = {}
    for name in names:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions
