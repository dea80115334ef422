"""Packing evaluation rows into the compact form the repository keeps (``mapper-pbt report RUN --pack
docs/results``): one Parquet file per suite and setting, sittings adding up per method, acting and setting,
every packed setting's weights checked for one digest (:func:`mixed_weights`). ``make results`` draws every
table and figure of ``docs/results.md`` from these rows."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pandas as pd

from ..results import tables as results
from ..results.run_dir import RunDir
from .frames import ReportError, find_runs, read_runs, slug


def acting_key(frame: pd.DataFrame) -> pd.Series:
    """How a row's method acted ('sampled', 'greedy'), '' for a planner (no acting)."""
    acting = frame["acting"] if "acting" in frame.columns else pd.Series("", index=frame.index)
    return acting.astype(object).where(acting.notna(), "").astype(str)


def _swap_in(new: Path, target: Path, aside: Path) -> None:
    """Put the directory ``new`` at ``target``; an existing ``target`` is first renamed to ``aside`` (on the same
    file system) and renamed back if ``new`` cannot take its place, so ``target`` is never lost."""
    had = target.is_dir()
    if had:
        target.rename(aside)
    try:
        new.rename(target)
    except BaseException:
        if had:
            aside.rename(target)
        raise


def mixed_weights(rows: pd.DataFrame) -> list[str]:
    """One line per (suite, method, acting) of ``rows`` whose settings were measured with different weights
    (``weights_digest``): after a policy is trained further and only some settings are evaluated again, or
    rows from before digests were recorded beside rows with one. Planners (no acting) have no weights."""
    if "weights_digest" not in rows.columns:
        rows = rows.assign(weights_digest=None)
    lines = []
    keyed = rows.assign(acting=acting_key(rows))
    for (suite, method, acting), group in keyed[keyed.acting != ""].groupby(["suite", "method", "acting"],
                                                                             sort=True, observed=True):
        digest = group.weights_digest.astype(object).where(group.weights_digest.notna(), "unrecorded")
        per_weights = group.assign(weights=digest.astype(str).str[:8]).groupby("weights").setting.nunique()
        if len(per_weights) > 1:
            parts = ", ".join(f"{w} in {n} setting{'s' if n != 1 else ''}" for w, n in per_weights.items())
            lines.append(f"suite {suite!r}, {method} ({acting}): rows of {len(per_weights)} sets of weights "
                         f"({parts}); evaluate the other settings again to compare one policy")
    return lines


def pack_eval(source: str | os.PathLike[str], out_root: str | os.PathLike[str],
              notes: list[str] | None = None) -> list[Path]:
    """Copy the ``eval`` rows under ``source`` (an eval run directory, or a directory of them) into
    ``out_root/<suite>/eval/``: one Parquet file per setting (the compact form ``make results`` reads and the
    repository keeps, e.g. ``docs/results/table1/``). Into a suite packed before, a method (with its way of
    acting) in ``source`` replaces its rows of each setting ``source`` has for it; every other row stays (other
    methods, other acting, and this method's settings that ``source`` lacks, as in an evaluation stopped part
    way), so evaluations made in several sittings add up. An episode twice in ``source`` (the same method,
    acting, setting and episode in two runs) is a :class:`ReportError`, and nothing is written. ``notes``, when
    given, gets a line (:func:`mixed_weights`) for each method whose packed settings now hold rows of
    different weights."""
    runs = [r for r in find_runs(source) if "eval" in r.tables]
    frame = read_runs(runs, "eval")
    if not len(frame):
        raise ReportError(f"--pack: no eval rows under {str(source)!r}; expected eval run directories")
    episode = ["method", "acting", "setting", "episode"]
    keyed = frame.assign(acting=acting_key(frame))
    twice = keyed[keyed.duplicated(["suite", *episode], keep=False)]
    if len(twice):
        first = twice.iloc[0]
        raise ReportError(f"--pack: suite {first['suite']!r}, method {first['method']!r} "
                          f"({first['acting'] or 'no acting'}), setting {first['setting']!r}, episode "
                          f"{first['episode']} is in {str(source)!r} more than once (runs "
                          f"{sorted(set(twice.run_id.astype(str)))}); expected each episode once")
    written = []
    for suite, rows in frame.groupby("suite", sort=True):
        target = Path(out_root) / slug(str(suite))
        packed = RunDir(target)  # a packed suite is read as an eval run is
        if packed.table("eval").is_dir():
            old = results.read(packed, "eval")
            replaced = set(zip(rows["method"], acting_key(rows), rows["setting"], strict=True))
            keep = [key not in replaced for key in zip(old["method"], acting_key(old), old["setting"], strict=True)]
            rows = pd.concat([old[keep], rows], ignore_index=True)
        if notes is not None:
            notes.extend(mixed_weights(rows))
        columns = [c for c in results.EVAL.column_names if c in rows.columns and c != "run_id"]
        records = [{k: (None if pd.isna(v) else v) for k, v in row.items()}
                   for row in rows[columns].astype(object).to_dict("records")]
        # Written beside the suite first, then swapped in by two renames (the old rows are moved aside, not
        # deleted, until the new ones are in place): a failed write or rename leaves the packed rows as they were.
        target.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{target.name}-packing-", dir=target.parent))
        try:
            with results.ResultWriter(staging, slug(str(suite)), "packed", flush_rows=10**9) as writer:
                writer.append("eval", records)
            _swap_in(RunDir(staging).table("eval"), packed.table("eval"), staging / "replaced")
        finally:
            shutil.rmtree(staging, ignore_errors=True)
        written.append(target)
    return written
