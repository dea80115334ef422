"""docs/results.md is redrawn by one command (`make results`) from the compact eval rows committed in
docs/results/: run here as the Makefile runs it, with paths relative to the repository root."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from mapper_pbt import report, results

ROOT = Path(__file__).resolve().parents[1]
PACKED = ROOT / "docs" / "results"


def test_the_committed_results_hold_table1_rows_of_the_shipped_policy_and_lra_star():
    rows = results.read(PACKED / "table1", "eval")
    assert {"lra_star", "mapper"} <= set(rows.method)
    assert set(rows[rows.method == "mapper"].acting) == {"sampled", "greedy"}
    assert (rows.status == "ok").all()


@pytest.mark.notebook
def test_make_results_with_relative_paths_draws_table1(tmp_path, monkeypatch):
    """The notebooks run in their own working directory: a relative docs/results must still reach them
    (it did not: the table notebook found no rows and drew nothing)."""
    monkeypatch.chdir(ROOT)
    out = tmp_path / "out"
    _, jobs = report.make_report(os.path.relpath(PACKED, ROOT), out, markdown=tmp_path / "results.md", quiet=True)
    assert [j.status for j in jobs] == ["ok"] * len(jobs)
    assert (out / "table1.png").is_file() and (out / "table1_details.csv").is_file()
    assert "table1.png" in (tmp_path / "results.md").read_text()
