"""Every Parquet table a run writes: the schemas, the writer and the reader (pyarrow + pandas only). This
module re-exports the names of :mod:`.schema` (columns and row checks), :mod:`.layout` (file names),
:mod:`.writer` (:class:`ResultWriter`), :mod:`.compaction` (truncation, removal, compaction) and
:mod:`.reader` (:func:`read`); import from here.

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

The modules of this facade are the only ones that name a column list (:mod:`.schema`) or a file path
(:mod:`.layout`) of a table: callers use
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

from .compaction import compact, remove_writer_rows, truncate_after, writer_has_rows
from .layout import COMPACTED_NAME, manifest_path
from .reader import READ_ATTEMPTS, check_files, completed_generations, generations, has_files, read
from .schema import (
    ALERTS,
    EPISODES,
    EVAL,
    GENERATION_TABLES,
    RUN,
    SELECTION,
    TABLES,
    UPDATES,
    Column,
    ResultsError,
    TableSpec,
    empty_frame,
    failed_eval_row,
    row_values,
    validate_rows,
)
from .writer import ResultWriter, package_versions

__all__ = [
    "ALERTS", "COMPACTED_NAME", "EPISODES", "EVAL", "GENERATION_TABLES", "READ_ATTEMPTS", "RUN", "SELECTION",
    "TABLES", "UPDATES", "Column", "ResultWriter", "ResultsError", "TableSpec", "check_files", "compact",
    "completed_generations", "empty_frame", "failed_eval_row", "generations", "has_files", "manifest_path",
    "package_versions", "read", "remove_writer_rows", "row_values", "truncate_after", "validate_rows",
    "writer_has_rows",
]
