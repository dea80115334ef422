"""``mapper-pbt report RUN_DIR [--output DIR] [--markdown FILE] [--wait-maps N]``: the analysis notebooks executed
on a run, their figures and a markdown summary (:mod:`mapper_pbt.report`); ``--pack DIR``: the eval rows in the
compact per-setting form (:mod:`mapper_pbt.analysis.pack`)."""

from __future__ import annotations

import sys
from typing import Any

from ..analysis.pack import pack_eval
from ..report import ReportError, make_report


def main(args: Any) -> int:
    """``mapper-pbt report RUN_DIR``; 0 when every notebook ran, 1 when one failed (its error is in summary.md)."""
    if getattr(args, "pack", None):
        notes: list[str] = []
        for target in pack_eval(args.run_dir, args.pack, notes):
            print(f"packed {target}")
        for line in notes:
            print(f"note: {line}", file=sys.stderr)
        return 0
    replays = getattr(args, "wait_maps", 1)
    if replays < 0:
        raise ReportError(f"--wait-maps {replays}: expected >= 0 (0: no wait maps, nothing replayed)")
    _, jobs = make_report(args.run_dir, getattr(args, "output", None), markdown=getattr(args, "markdown", None),
                          wait_maps=replays)
    failed = [j for j in jobs if j.status != "ok"]
    for job in failed:
        print(f"error: notebook {job.name} failed: {job.error}", file=sys.stderr)
    return 1 if failed else 0
