"""The experiment folders for the tests that check a page against its rows: where they are, and their scripts
(docs/experiments/<folder>/<name>.py, not package modules) loaded as modules."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ROOT / "docs" / "experiments"


def script(folder: str, name: str = "analysis", prefix: str = "") -> ModuleType:
    """docs/experiments/<folder>/<name>.py loaded as a module (``prefix`` keeps two loads of one script apart)."""
    spec = importlib.util.spec_from_file_location(f"{prefix}{folder}_{name}", EXPERIMENTS / folder / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
