"""The experiment folders for the tests that check a page against its rows: where they are, their scripts
(docs/experiments/<folder>/<name>.py, not package modules) loaded as modules, and the packed eval rows of
docs/results/ that the pages quote."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ROOT / "docs" / "experiments"


def script(folder: str, name: str = "analysis", prefix: str = "") -> ModuleType:
    """docs/experiments/<folder>/<name>.py loaded as a module (``prefix`` keeps two loads of one script apart)."""
    spec = importlib.util.spec_from_file_location(f"{prefix}{folder}_{name}", EXPERIMENTS / folder / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def packed_success(suite: str) -> pd.DataFrame:
    """Mean success per (setting, method) of the packed sampled rows of docs/results/<suite>."""
    rows = pd.read_parquet(ROOT / "docs" / "results" / suite / "eval")
    rows = rows[rows.acting.fillna("sampled") != "greedy"]
    return rows.pivot_table(index="setting", columns="method", values="success_rate", aggfunc="mean")
