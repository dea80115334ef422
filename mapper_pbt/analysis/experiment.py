"""What the experiment pages' analyses share (``docs/experiments/<name>/*.py``): one row per completed generation
of a training run (:func:`generation_rows`), a compact table that keeps the rows of runs measured elsewhere
(:func:`merge_kept`), the CPU and precision a run trained on, and a markdown table. Reads runs through
:mod:`mapper_pbt.results` (the schemas' owner)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd

from ..results import tables as results

#: an experiment's run directory name: <variant>-s<seed>
RUN_NAME = re.compile(r"(?P<variant>.+)-s(?P<seed>\d+)")
COLLISIONS = ("collisions_static", "collisions_agent", "collisions_dynamic")


def generation_rows(run_dir: Path) -> pd.DataFrame:
    """One row per completed generation of the run in ``run_dir``: the population's mean success, return and
    collision rate over the generation's episodes, the run's agent-steps and wall time at its end, its status,
    CPU and precision; empty when the run has no completed generation."""
    episodes = results.read(run_dir, "episodes")
    selection = results.read(run_dir, "selection")
    if episodes.empty or selection.empty:
        return pd.DataFrame()
    done = set(selection.generation)  # generations that completed (selection rows are written last)
    episodes = episodes[episodes.generation.isin(done)]
    per_gen = episodes.groupby("generation").agg(
        success=("success_rate", "mean"), own_success=("own_success_rate", "mean"),
        ret=("return", "mean"), collision_rate=("collision_rate", "mean"),
        wall_time_s=("wall_time_s", "max"), episodes=("episode", "size"),
        **{kind: (kind, "mean") for kind in COLLISIONS}).reset_index()
    alerts = results.read(run_dir, "alerts")
    fired = alerts.groupby("generation").size() if len(alerts) else pd.Series(dtype="int64")
    per_gen["alerts"] = per_gen.generation.map(fired).fillna(0).astype("int64")
    steps = episodes.groupby(["generation", "member_id"]).env_steps.max().unstack().ffill().sum(axis=1)
    per_gen["agent_steps"] = per_gen.generation.map(steps).astype("int64")
    manifest = results.read(run_dir, "run")
    per_gen["status"] = manifest.status.iloc[0] if len(manifest) else "unknown"
    per_gen["cpu"] = cpu(manifest)
    per_gen["precision"] = precision(manifest)
    return per_gen


def merge_kept(frame: pd.DataFrame, compact_path: Path, key: str = "run", prepare=None) -> pd.DataFrame:
    """``frame`` with the rows already in the compact table at ``compact_path`` whose ``key`` it does not hold:
    runs measured elsewhere (another machine, a run directory since removed) keep their rows, a run compacted
    again replaces its own. ``prepare(kept)`` brings an older table's columns up to date first."""
    if not compact_path.exists():
        return frame
    kept = pd.read_parquet(compact_path)
    if prepare is not None:
        kept = prepare(kept)
    return pd.concat([kept[~kept[key].isin(set(frame[key]))], frame], ignore_index=True)


def sessions(manifest: pd.DataFrame) -> list[dict]:
    if manifest.empty or "budget_json" not in manifest or not isinstance(manifest.budget_json.iloc[0], str):
        return []
    budget = json.loads(manifest.budget_json.iloc[0])
    return [s.get("machine") or {} for s in budget.get("sessions") or []] or [budget.get("machine") or {}]


def precision(manifest: pd.DataFrame) -> str:
    """'bf16' or 'fp32': what the learner ran in, from the run's a2c.bf16 and its machines' ``bf16_native``
    (an explicit true on a machine that did not record it counts as bf16; 'auto' there as unknown)."""
    if manifest.empty or not isinstance(manifest.config_json.iloc[0], str):
        return "unknown"
    asked = json.loads(manifest.config_json.iloc[0]).get("a2c", {}).get("bf16", False)
    native = {m.get("bf16_native") for m in sessions(manifest)}
    if asked is False or native == {False}:
        return "fp32"
    if native == {True} or asked is True and native <= {None, True}:
        return "bf16"
    return "mixed" if native == {True, False} else "unknown"


def cpu(manifest: pd.DataFrame) -> str:
    """The CPU model(s) of a run's sessions, from its manifest's budget (several when it resumed elsewhere)."""
    machines = sessions(manifest)
    models = [f"{m.get('cpu_model') or 'unknown'} ({m.get('cpu_count')} cores)" for m in machines]
    return " + ".join(dict.fromkeys(models)) or "unknown"


def markdown(table: pd.DataFrame) -> str:
    def cell(value: object) -> str:
        if value is None or (isinstance(value, float) and np.isnan(value)):
            return "-"
        return f"{value:.3f}" if isinstance(value, float) else str(value)

    lines = ["| " + " | ".join(table.columns) + " |", "|" + " --- |" * len(table.columns)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in table.itertuples(index=False)]
    return "\n".join(lines) + "\n"
