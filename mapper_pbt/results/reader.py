"""Reading a run's rows: :func:`read` (every row once while a run compacts and resumes, module doc of
:mod:`mapper_pbt.results.tables`), :func:`check_files`, :func:`generations`, :func:`completed_generations`,
:func:`has_files`."""

from __future__ import annotations

import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.dataset as ds

from .layout import COMPACTED_NAME, _compacted_sources, _partition_values, _read_metadata, _visible_files
from .run_dir import RunDir, RunDirLike
from .schema import GENERATION_TABLES, TABLES, ResultsError, _spec, _to_pandas, empty_frame
from .storage import Location, StorageUnavailable, arrow_source, location, retrying


def _unreadable(path: Location) -> str | None:
    try:
        _read_metadata(path)
    except StorageUnavailable:
        raise  # the store is away, which says nothing of the file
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


def check_files(run_dir: RunDirLike, up_to: int | None = None) -> int:
    """Check the footer of every visible file of the run's tables (generation-partitioned ones only up to
    generation ``up_to`` when given): raises a :class:`ResultsError` naming the first unreadable file.
    ``train --resume`` calls it before it deletes anything. Returns the number of files checked."""
    run_dir = RunDir.of(run_dir)
    checked = 0
    for table, spec in TABLES.items():
        directory = run_dir.table(table)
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


def has_files(run_dir: RunDirLike, table: str) -> bool:
    """Whether ``table`` has at least one written (visible) file under ``run_dir``; no file is read."""
    directory = RunDir.of(run_dir).table(_spec(table).name)
    return directory.is_dir() and _has_data(directory)


def _has_data(directory: Location) -> bool:
    # The files a Parquet reader would see: none of the path's parts hidden (temporary or removed).
    return any(not any(part.startswith((".", "_")) for part in path.relative_to(directory).parts)
               for path in directory.rglob("*.parquet"))


def generations(run_dir: RunDirLike, table: str) -> set[int]:
    """Generations that have at least one written file in ``table`` (a generation-partitioned table)."""
    if table not in GENERATION_TABLES:
        raise ResultsError(f"results table {table!r}: not partitioned by generation; expected one of "
                           f"{list(GENERATION_TABLES)}")
    return {g for g, path in _partition_values(run_dir, table).items() if _has_data(path)}


def completed_generations(run_dir: RunDirLike) -> set[int]:
    """Generations whose ``selection`` rows are written: by the coordinator's contract (module doc),
    every other row of those generations is written too."""
    return generations(run_dir, "selection")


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
    except StorageUnavailable:
        raise
    except (pa.ArrowException, OSError):
        return True
    return not set(listing.files) <= set(now.files) or any(now.held.get(path) != sources
                                                         for path, sources in listing.held.items())


def read(run_dir: RunDirLike, table: str) -> pd.DataFrame:
    """All rows of ``table`` under ``run_dir`` (a path or an object-store URI) as a DataFrame with the
    schema's columns and dtypes, sorted by the table's keys. Files written before an optional column existed
    read it as null; a file that a compacted file holds is read once (module doc).

    Safe on a live run: when the table's files change between the listing and the reading (the driver
    compacted a generation, or a resume removed files), it lists and reads again, up to
    :data:`READ_ATTEMPTS` times, so every row is returned exactly once."""
    spec = _spec(table)
    directory = RunDir.of(run_dir).table(table)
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
        except StorageUnavailable:
            # past run.storage_retry_s: not files that changed while listed, so not listed again (each new
            # attempt met the outage once more: a run stopped by one took about a minute to say so)
            raise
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
        except StorageUnavailable:
            raise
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
