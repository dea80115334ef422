"""Two runs' rows side by side: a seeded run that met faults must end with exactly the rows of the same run
that met none (timing columns aside), so the comparison is the test of every fault guarantee::

    report = compare_runs(control_run_dir, faulted_run_dir)   # episodes, updates, selection, alerts
    report.same                                              # no row lost, doubled, extra or differing
    report.lost, report.doubled, report.extra, report.differing
    print(report.describe())                                 # one line per table

Rows are matched by their key (:data:`KEYS`: a member's episode and update counters, a generation's member);
a key the control has and the other run lacks is *lost*, one the other run holds more than once is *doubled*
(each copy past the first), one only the other run has is *extra*, and a key in both whose values differ in
any column but :data:`TIMING_COLUMNS` is *differing*. Floats are compared exactly (a seeded run repeats
bit for bit on one machine); NaN equals NaN, null equals null. Rows pinned on another machine differ in the
last bits of float columns (the CPU's kernels sum in another order), so ``compare_tables(..., rtol=, atol=)``
accepts float values within ``|a - b| <= atol + rtol * |a|``; every other column stays exact. Reads through
``tables.read``, so either run may lie on object storage.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import pandas as pd

from .storage import RemotePath
from .tables import read

#: Columns that measure the machine, not the run: wall clock, throughput, time spent (and the run id).
TIMING_COLUMNS = ("run_id", "wall_time_s", "samples_per_s", "update_s", "selection_s", "copy_s")
#: The key of a row in each compared table.
KEYS = {"episodes": ("member_id", "episode"), "updates": ("member_id", "update"),
        "selection": ("generation", "member_id"), "alerts": ("generation", "member_id", "kind")}
#: The tables a training run is compared by.
COMPARED_TABLES = tuple(KEYS)


@dataclass(frozen=True)
class TableComparison:
    """One table of two runs (module doc). ``columns``: the columns that differ; ``first``: the key of the
    first differing, lost or extra row, for the message."""

    table: str
    rows: int  # the control's rows
    lost: int
    doubled: int
    extra: int
    differing: int
    columns: tuple[str, ...] = ()
    first: str | None = None

    @property
    def same(self) -> bool:
        return not (self.lost or self.doubled or self.extra or self.differing)

    def describe(self) -> str:
        line = (f"{self.table}: {self.rows} rows, {self.lost} lost, {self.doubled} doubled, {self.extra} extra, "
                f"{self.differing} differing")
        if self.columns:
            line += f" (columns {list(self.columns)})"
        if self.first is not None:
            line += f", first at {self.first}"
        return line


@dataclass(frozen=True)
class RunComparison:
    """Every compared table of two runs."""

    tables: tuple[TableComparison, ...]

    @property
    def same(self) -> bool:
        return all(t.same for t in self.tables)

    @property
    def lost(self) -> int:
        return sum(t.lost for t in self.tables)

    @property
    def doubled(self) -> int:
        return sum(t.doubled for t in self.tables)

    @property
    def extra(self) -> int:
        return sum(t.extra for t in self.tables)

    @property
    def differing(self) -> int:
        return sum(t.differing for t in self.tables)

    def describe(self) -> str:
        return "\n".join(t.describe() for t in self.tables)


def _values(frame: pd.DataFrame) -> pd.DataFrame:
    return frame.drop(columns=[c for c in TIMING_COLUMNS if c in frame.columns])


def _equal(a: pd.Series, b: pd.Series, rtol: float = 0.0, atol: float = 0.0) -> pd.Series:
    # Value by value: nullable columns hold pd.NA, whose == is neither True nor False.
    missing_a, missing_b = a.isna().to_numpy(), b.isna().to_numpy()
    close = (rtol or atol) and a.dtype.kind == "f" and b.dtype.kind == "f"
    same = [bool(ma and mb) if (ma or mb) else
            bool(abs(x - y) <= atol + rtol * abs(x)) if close else bool(x == y)
            for x, y, ma, mb in zip(a.to_numpy(), b.to_numpy(), missing_a, missing_b, strict=True)]
    return pd.Series(same, index=a.index, dtype=bool)


def compare_tables(control: pd.DataFrame, candidate: pd.DataFrame, table: str, rtol: float = 0.0,
                   atol: float = 0.0) -> TableComparison:
    """Compare one table's rows (frames as ``tables.read`` returns them) by its key (module doc); float columns
    within ``atol + rtol * |control|`` count as equal (default: exactly equal)."""
    if rtol < 0 or atol < 0:
        raise ValueError(f"compare_tables: rtol={rtol!r}, atol={atol!r}; expected tolerances >= 0")
    keys = list(KEYS[table])
    control, candidate = _values(control), _values(candidate)
    doubled = int(candidate.duplicated(keys).sum())
    candidate = candidate.drop_duplicates(keys)
    control = control.drop_duplicates(keys)
    if not len(control) or not len(candidate):  # (an empty frame's columns have no type to merge on)
        first = next((", ".join(f"{k} {f.iloc[0][k]}" for k in keys) for f in (control, candidate) if len(f)), None)
        return TableComparison(table=table, rows=len(control), lost=len(control) if not len(candidate) else 0,
                               doubled=doubled, extra=len(candidate) if not len(control) else 0, differing=0,
                               first=first)
    merged = control.merge(candidate, on=keys, how="outer", suffixes=("", " (other)"), indicator=True)
    lost_rows = merged[merged["_merge"] == "left_only"]
    extra_rows = merged[merged["_merge"] == "right_only"]
    both = merged[merged["_merge"] == "both"]
    columns = [c for c in control.columns if c not in keys and c in candidate.columns]
    unequal = pd.Series(False, index=both.index)
    differing_columns = []
    for column in columns:
        differs = ~_equal(both[column], both[f"{column} (other)"], rtol, atol)
        if differs.any():
            differing_columns.append(column)
            unequal |= differs
    missing_columns = sorted(set(control.columns) ^ set(candidate.columns))
    first = None
    for rows in (lost_rows, extra_rows, both[unequal]):
        if len(rows):
            first = ", ".join(f"{k} {rows.iloc[0][k]}" for k in keys)
            break
    return TableComparison(table=table, rows=len(control), lost=len(lost_rows), doubled=doubled,
                           extra=len(extra_rows), differing=int(unequal.sum()),
                           columns=tuple(differing_columns + missing_columns), first=first)


def compare_runs(control: str | RemotePath, candidate: str | RemotePath,
                 tables: Iterable[str] = COMPARED_TABLES) -> RunComparison:
    """Compare the rows of two runs (run directories or object-store URIs) table by table (module doc)."""
    return RunComparison(tuple(compare_tables(read(control, t), read(candidate, t), t) for t in tables))
