"""The data shaping the analysis notebooks (``analysis/*.ipynb``) and ``mapper-pbt report`` share: runs found
under a directory, method labels, per-generation aggregates, curve statistics, evaluation summaries with
intervals, the paper's Table I beside ours, goal ranges, and small helpers for notebook output.

The notebooks read Parquet only through :mod:`mapper_pbt.results` and the helpers here. This module imports
neither torch nor ray nor matplotlib at import time, and nothing of the ``report`` command
(:mod:`mapper_pbt.report`, which executes the notebooks).
"""

from __future__ import annotations

import json
import math
import os
import re
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from ..errors import MapperError
from ..results import tables as results
from ..results.run_dir import RunDir, RunDirLike, checkpoint_place
from ..results.storage import location


class ReportError(MapperError, ValueError):
    """The report cannot be made: no such run directory, no results tables in it, notebooks missing."""



# ---------------------------------------------------------------------- the paper's Table I
#: Table I of Liu et al. 2020, "MAPPER: Multi-Agent Path Planning with Evolutionary Reinforcement Learning in
#: Mixed Dynamic Environments" (IROS 2020), "Comparison of success rate over different experiment settings".
PAPER_CITATION = ("Liu, Z., Chen, B., Zhou, H., Koushik, G., Hebert, M., Zhao, D. (2020). MAPPER: Multi-Agent "
                  "Path Planning with Evolutionary Reinforcement Learning in Mixed Dynamic Environments. "
                  "IROS 2020, Table I")
PAPER_METHODS = ("MAPPER", "MAPPER w/o traj", "MAPPER w/o guid", "PRIMAL*", "LRA*")
_PAPER_ROWS = (  # map size, agents, dynamic obstacles, then the five methods in PAPER_METHODS order
    ("20x20", 15, 10, 1.0, 0.971, 0.877, 0.964, 0.996),
    ("20x20", 35, 30, 1.0, 0.961, 0.836, 0.980, 0.999),
    ("20x20", 45, 30, 0.999, 0.854, 0.607, 0.971, 0.997),
    ("60x65", 70, 100, 1.0, 0.256, 0.516, 0.352, 1.0),
    ("60x65", 130, 140, 1.0, 0.473, 0.221, 0.404, 0.992),
    ("120x130", 150, 40, 0.997, 0.324, 0.211, 0.389, 0.994),
)


def paper_table1() -> pd.DataFrame:
    """The paper's Table I: columns map_size, num_agents, num_dynamic and one per method of PAPER_METHODS."""
    return pd.DataFrame(list(_PAPER_ROWS), columns=["map_size", "num_agents", "num_dynamic", *PAPER_METHODS])


def map_size(name: str) -> str | None:
    """'20_20' -> '20x20', '60_65_hard' -> '60x65' (the paper's map-size column); None for 'random' or a path."""
    match = re.fullmatch(r"(\d+)_(\d+)(?:_\w+)?", str(name))
    return f"{match.group(1)}x{match.group(2)}" if match else None


# ---------------------------------------------------------------------- methods and runs
def method_label(config: Mapping[str, Any] | None) -> str:
    """The paper's name for the method a training config trains: 'PRIMAL*' (run.algorithm a3c), 'MAPPER w/o
    traj' (no trajectory channel), 'MAPPER w/o guid' (no guidance), both, or 'MAPPER'; 'MAPPER-code' for the
    authors' code's recipe (its reward table and Monte-Carlo returns; '(masked)' with the mask); 'MAPPER-general'
    (not one of the paper's columns) for another policy acting with carrot guidance or masked moves."""
    if not config:
        return "unknown"
    if (config.get("run") or {}).get("algorithm") == "a3c":
        return "PRIMAL*"
    env = config.get("env") or {}
    guidance = env.get("guidance") or {}
    if (env.get("reward") or {}).get("preset") == "code" and (config.get("a2c") or {}).get("returns") == "monte_carlo":
        # the authors' code's recipe (jobs/code_*.yaml), trained as it acts
        return "MAPPER-code" + (" (masked)" if (config.get("model") or {}).get("mask_blocked_moves") else "")
    if (config.get("model") or {}).get("mask_blocked_moves") or (
            guidance.get("enabled", True) and guidance.get("mode", "waypoints") != "waypoints"):
        return "MAPPER-general"
    without = [name for name, on in (("traj", (env.get("observation") or {}).get("trajectory", True)),
                                     ("guid", guidance.get("enabled", True))) if not on]
    return "MAPPER" + (f" w/o {', '.join(without)}" if without else "")


def _label_from_name(name: str) -> str | None:
    text = name.lower()
    if "lra" in text:
        return "LRA*"
    if "primal" in text:
        return "PRIMAL*"
    if "mapper" in text or "ablation" in text:
        if "traj" in text:
            return "MAPPER w/o traj"
        if "guid" in text:
            return "MAPPER w/o guid"
        return "MAPPER"
    return None


@dataclass
class RunInfo:
    """One results directory: its tables present and, when it has a manifest, its config and method label."""

    path: Path
    run_id: str
    tables: list[str]
    manifest: dict[str, Any] | None = None
    config: dict[str, Any] | None = None
    label: str = "unknown"
    has_checkpoint: bool = False

    @property
    def is_training(self) -> bool:
        return "episodes" in self.tables or "selection" in self.tables


def tables_present(run_dir: RunDirLike) -> list[str]:
    """The results tables with at least one written file under ``run_dir`` (a path or an object-store URI;
    cheap: no file is read)."""
    run_dir = RunDir.of(run_dir)
    present = []
    for name in results.TABLES:
        if name in results.GENERATION_TABLES:
            found = bool(results.generations(run_dir, name)) if run_dir.table(name).is_dir() else False
        else:
            found = results.has_files(run_dir, name)
        if found:
            present.append(name)
    return present


def run_info(run_dir: RunDirLike) -> RunInfo:
    """What :func:`find_runs` knows about one results directory."""
    run = RunDir.of(run_dir)
    path = run.root
    tables = tables_present(run)
    info = RunInfo(path=path, run_id=path.name, tables=tables, has_checkpoint=run.latest.is_file())
    if "run" in tables:
        manifest = results.read(run, "run")
        if len(manifest):
            row = manifest.iloc[0].to_dict()
            info.manifest = row
            info.run_id = str(row["run_id"])
            try:
                info.config = json.loads(row["config_json"])
            except (TypeError, ValueError):
                info.config = None
            info.label = method_label(info.config)
    if info.label == "unknown" and info.is_training:
        info.label = _label_from_name(path.name) or "unknown"
    return info


def find_runs(path: str | os.PathLike[str]) -> list[RunInfo]:
    """The results directories of ``path``: itself when it holds a results table, else its immediate
    subdirectories that do (sorted by name). ReportError when there is none, or no such directory. ``path``
    may be an object-store URI (``s3://bucket/prefix``)."""
    root = location(path)
    if not root.exists():
        raise ReportError(f"run directory {str(root)!r}: does not exist; expected a directory written by "
                          "`mapper-pbt train` or `mapper-pbt eval` (<output>/<run_id>)")
    if not root.is_dir():
        raise ReportError(f"run directory {str(root)!r}: not a directory")
    if tables_present(root):
        return [run_info(root)]
    runs = [run_info(child) for child in sorted(root.iterdir()) if child.is_dir() and tables_present(child)]
    if not runs:
        raise ReportError(f"run directory {str(root)!r}: no results tables ({', '.join(results.TABLES)}) in it "
                          "or in its subdirectories; expected the output of `mapper-pbt train` or `mapper-pbt eval`")
    return runs


def as_list(value: str | os.PathLike[str] | Iterable[str | os.PathLike[str]] | None) -> list[Path]:
    """A notebook parameter given as one path, a list of paths, or '' / None (none)."""
    if value is None or value == "":
        return []
    if isinstance(value, str | os.PathLike):
        return [location(value)]
    parts = [str(v) for v in value]
    # MAPPER_RUN_DIRS split on ':' cuts a URI in two ('s3', '//bucket/run'): join those back.
    joined: list[str] = []
    for part in parts:
        if joined and part.startswith("//") and re.fullmatch(r"[A-Za-z][A-Za-z0-9+.-]*", joined[-1]):
            joined[-1] = f"{joined[-1]}:{part}"
        else:
            joined.append(part)
    return [location(v) for v in joined]


def runs_of(paths: str | os.PathLike[str] | Iterable[str | os.PathLike[str]] | None) -> list[RunInfo]:
    """Every results directory under the given paths (see :func:`find_runs`); a path that does not exist or
    holds no results is skipped (the notebooks say so instead of failing)."""
    found: list[RunInfo] = []
    for path in as_list(paths):
        try:
            found.extend(find_runs(path))
        except ReportError:
            continue
    return found


def read_runs(runs: Sequence[RunInfo], table: str) -> pd.DataFrame:
    """``table`` of every run concatenated, with the run's ``run_dir`` and ``label`` as extra columns; the
    schema's empty frame (plus those columns) when no run has rows."""
    frames = []
    for run in runs:
        if table not in run.tables:
            continue
        frame = results.read(run.path, table)
        if len(frame):
            frames.append(frame.assign(run_dir=str(run.path), label=run.label))
    if not frames:
        return results.empty_frame(table).assign(run_dir=pd.Series(dtype=str), label=pd.Series(dtype=str))
    return pd.concat(frames, ignore_index=True)


# ---------------------------------------------------------------------- training aggregates
_MEMBER_METRICS = {"success_rate": "mean", "return": "mean", "collision_rate": "mean", "all_success": "mean",
                   "steps": "mean", "episode": "count", "env_steps": "max", "wall_time_s": "max", "stage": "last"}


def member_generations(episodes: pd.DataFrame) -> pd.DataFrame:
    """One row per (run, generation, member): the mean of the member's episodes of that generation (its K
    episodes), the episode count, and the member's env_steps / wall time at the generation's end."""
    keys = [k for k in ("run_dir", "label") if k in episodes.columns] + ["run_id", "generation", "member_id"]
    if not len(episodes):
        return pd.DataFrame(columns=[*keys, *_MEMBER_METRICS])
    frame = episodes.astype({"all_success": float})
    out = frame.groupby(keys, sort=True, dropna=False).agg(_MEMBER_METRICS).reset_index()
    return out.rename(columns={"episode": "episodes"})


def generation_table(episodes: pd.DataFrame, selection: pd.DataFrame | None = None) -> pd.DataFrame:
    """One row per generation of one run: best / mean member success, mean and best return, mean collision
    rate, episodes, agent-steps so far (summed over members), wall time, and from ``selection`` the best
    member and how many members were replaced."""
    members = member_generations(episodes)
    columns = ["generation", "stage", "episodes", "best_success", "mean_success", "mean_return", "best_return",
               "collision_rate", "env_steps", "wall_time_s", "best_member", "replaced"]
    if not len(members):
        return pd.DataFrame(columns=columns)
    grouped = members.groupby("generation", sort=True)
    table = pd.DataFrame({
        "stage": grouped["stage"].last(),
        "episodes": grouped["episodes"].sum(),
        "best_success": grouped["success_rate"].max(),
        "mean_success": grouped["success_rate"].mean(),
        "mean_return": grouped["return"].mean(),
        "best_return": grouped["return"].max(),
        "collision_rate": grouped["collision_rate"].mean(),
        "env_steps": grouped["env_steps"].sum(),
        "wall_time_s": grouped["wall_time_s"].max(),
    })
    if selection is not None and len(selection):
        sel = selection.groupby("generation", sort=True)
        table["best_member"] = sel["best_member_id"].last().astype("Int64")
        table["replaced"] = sel["replaced"].sum().astype("Int64")
    else:
        table["best_member"] = pd.array([pd.NA] * len(table), dtype="Int64")
        table["replaced"] = pd.array([pd.NA] * len(table), dtype="Int64")
    return table.reset_index()[columns]


def curve_stats(members: pd.DataFrame, metric: str, by: str = "label", x: str = "generation") -> pd.DataFrame:
    """Per (``by``, ``x``): the mean, min, max, 25 % and 75 % quantiles of ``metric`` over every member of
    every run (seed) in the group, with the numbers of members and runs behind each point."""
    if not len(members):
        return pd.DataFrame(columns=[by, x, "mean", "min", "max", "q25", "q75", "members", "runs"])
    grouped = members.groupby([by, x], sort=True)[metric]
    stats = pd.DataFrame({"mean": grouped.mean(), "min": grouped.min(), "max": grouped.max(),
                          "q25": grouped.quantile(0.25), "q75": grouped.quantile(0.75), "members": grouped.size()})
    stats["runs"] = members.groupby([by, x], sort=True)["run_dir" if "run_dir" in members else "run_id"].nunique()
    return stats.reset_index()


def lineage_grid(selection: pd.DataFrame, column: str = "source_member_id") -> pd.DataFrame:
    """generation x member_id of ``column`` (by default whose weights each member holds after selection)."""
    if not len(selection):
        return pd.DataFrame()
    return selection.pivot_table(index="generation", columns="member_id", values=column, aggfunc="last")


# ---------------------------------------------------------------------- evaluation aggregates
def eval_label(method: str, checkpoint: str | None = None) -> str:
    """The paper's column for an eval method: a shipped policy's column (``policy_dirs.METHODS``: MAPPER-doors for
    ``mapper-doors``, whose recipe alone would read MAPPER-code) when the method is one evaluated from its
    shipped folder; else the training config of its checkpoint's run when it can be read, else a guess from the
    method's name; the method's own name when none says."""
    from ..learning.policy_dirs import METHODS

    if method == "lra_star":
        return "LRA*"
    if isinstance(checkpoint, str) and checkpoint:
        path = Path(checkpoint)
        manifest_file = path.parent / "manifest.json"  # a shipped policy: policies/<name>/weights.pt
        if path.name == "weights.pt" and manifest_file.is_file():
            if path.parent.name == method and method in METHODS:
                return METHODS[method]
            try:
                return method_label(json.loads(manifest_file.read_text()).get("config"))
            except (OSError, ValueError, AttributeError):
                pass
        run_dir = checkpoint_place(path).run
        if run_dir is not None and run_dir.table("run").is_dir():
            manifest = results.read(run_dir, "run")
            if len(manifest):
                try:
                    return method_label(json.loads(manifest["config_json"].iloc[0]))
                except (TypeError, ValueError):
                    pass
    return _label_from_name(method) or method


#: Bootstrap resamples of the success-rate interval, and their fixed seed (the report is reproducible).
BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED = 2000, 0


def wilson_interval(successes: float, trials: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval (95 % by default) of a binomial share: used for CSR, the share of episodes in
    which every agent arrived (one Bernoulli outcome per episode)."""
    if trials <= 0:
        return math.nan, math.nan
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / (1 + z * z / trials)
    return max(0.0, centre - half), min(1.0, centre + half)


def bootstrap_interval(values: Sequence[float], level: float = 0.95, resamples: int = BOOTSTRAP_RESAMPLES,
                       seed: int = BOOTSTRAP_SEED) -> tuple[float, float]:
    """A percentile bootstrap interval of the mean over episodes: used for the success rate, a share of agents
    per episode whose agents are not independent of each other (so no binomial interval over agents)."""
    import numpy as np

    data = np.asarray(list(values), dtype=float)
    data = data[np.isfinite(data)]
    if not len(data):
        return math.nan, math.nan
    means = np.random.default_rng(seed).choice(data, size=(resamples, len(data))).mean(axis=1)
    low, high = np.quantile(means, [(1 - level) / 2, 1 - (1 - level) / 2])
    return float(low), float(high)


def method_column(method: str, acting: Any, override: Any = None) -> str:
    """A method's name in the tables: a learned policy's with how it acted, 'mapper (sampled)', and where its rows
    acted otherwise than it was trained (the ``acting_override`` column) that too, as ``eval --act`` names it:
    'mapper-general (sampled) [acting: guidance.mode=carrot, ...]'."""
    name = f"{method} ({acting})" if isinstance(acting, str) and acting else method
    if isinstance(override, str) and override and "[acting:" not in method:
        name += f" [acting: {override}]"
    return name


def method_columns(frame: pd.DataFrame) -> list[str]:
    """:func:`method_column` of every row of an eval frame or summary (``method``, ``acting`` and, where the
    frame has it, ``acting_override``)."""
    acting = frame["acting"] if "acting" in frame else pd.Series([None] * len(frame), index=frame.index)
    override = (frame["acting_override"] if "acting_override" in frame
                else pd.Series([None] * len(frame), index=frame.index))
    return [method_column(m, None if pd.isna(a) else a, None if pd.isna(o) else o)
            for m, a, o in zip(frame["method"], acting, override, strict=True)]


def eval_summary(frame: pd.DataFrame) -> pd.DataFrame:
    """One row per (suite, setting, method, acting): map, map size, agents, dynamic obstacles, episodes (ok
    and failed), mean success with its 95 % percentile-bootstrap interval over episodes (``success_low``,
    ``success_high``), the share of all-success episodes (CSR) with its 95 % Wilson interval, the mean
    collision rate and mean collisions per episode by kind (static, agent, dynamic), mean makespan (of the
    all-success episodes), mean extra-time ratio, mean decision time per step, and the method's paper
    column (``paper_method``). ``acting``: 'sampled' or 'greedy' for learned policies, '' for planners."""
    columns = ["suite", "setting", "map", "map_size", "num_agents", "num_dynamic", "method", "acting",
               "acting_override", "paper_method", "episodes", "failed", "success_rate", "success_low", "success_high",
               "all_success", "all_success_low", "all_success_high", "collision_rate", "collisions_static",
               "collisions_agent", "collisions_dynamic", "makespan", "extra_time_ratio", "step_time_ms"]
    if not len(frame):
        return pd.DataFrame(columns=columns)
    acting = frame["acting"] if "acting" in frame else pd.Series([None] * len(frame), index=frame.index)
    override = (frame["acting_override"] if "acting_override" in frame
                else pd.Series([None] * len(frame), index=frame.index))
    frame = frame.assign(ok=frame["status"] == "ok", acting=acting.astype(object).where(acting.notna(), ""),
                         acting_override=override.astype(object).where(override.notna(), ""))
    checkpoints = frame.groupby("method")["checkpoint"].agg(lambda s: s.dropna().iloc[0] if s.notna().any() else None)
    labels = {m: eval_label(m, checkpoints.get(m)) for m in frame["method"].unique()}
    keys = ["suite", "setting", "map", "num_agents", "num_dynamic", "method", "acting", "acting_override"]
    rows = []
    for key, group in frame.groupby(keys, sort=False):
        ok = group[group["ok"]]
        row = dict(zip(keys, key, strict=True))
        row.update(map_size=map_size(row["map"]), paper_method=labels[row["method"]], episodes=len(group),
                   failed=int((~group["ok"]).sum()))
        for name in ("success_rate", "collision_rate", "collisions_static", "collisions_agent",
                     "collisions_dynamic", "extra_time_ratio", "step_time_ms"):
            row[name] = float(ok[name].astype(float).mean()) if len(ok) else math.nan
        row["success_low"], row["success_high"] = bootstrap_interval(ok["success_rate"].astype(float))
        row["all_success"] = float(ok["all_success"].astype(float).mean()) if len(ok) else math.nan
        row["all_success_low"], row["all_success_high"] = wilson_interval(
            float(ok["all_success"].astype(float).sum()), len(ok))
        row["makespan"] = float(ok["makespan"].astype(float).mean()) if ok["makespan"].notna().any() else math.nan
        rows.append(row)
    out = pd.DataFrame(rows, columns=columns)
    size_order = out["map_size"].map(lambda s: _area(s))
    return (out.assign(_area=size_order).sort_values(["suite", "_area", "num_agents", "num_dynamic", "setting",
                                                      "method"], kind="stable")
            .drop(columns="_area").reset_index(drop=True))


def _area(size: Any) -> int:
    if not isinstance(size, str) or "x" not in size:
        return sys.maxsize
    height, width = (int(v) for v in size.split("x"))
    return height * width


def table1_comparison(summary: pd.DataFrame) -> pd.DataFrame:
    """Our mean success per setting (rows) and method beside the paper's number for the same map size, agents
    and dynamic obstacles: columns '<method> (ours)' and, for the paper's methods, '<column> (paper)'."""
    if not len(summary):
        return pd.DataFrame()
    keys = ["suite", "setting", "map", "map_size", "num_agents", "num_dynamic"]
    summary = summary.assign(method=method_columns(summary))
    ours = summary.pivot_table(index=keys, columns="method", values="success_rate", aggfunc="mean", sort=False,
                               dropna=False)
    ours = ours.dropna(how="all")  # dropna=False keeps map sizes of None (random maps) and adds empty combinations
    labels = summary.drop_duplicates("method").set_index("method")["paper_method"].to_dict()
    episodes = summary.groupby(keys, sort=False, dropna=False)["episodes"].max().reindex(ours.index)
    paper = paper_table1().set_index(["map_size", "num_agents", "num_dynamic"])
    table = ours.reset_index()[keys].copy()
    table["episodes"] = episodes.to_numpy()
    order = sorted(ours.columns, key=lambda m: (PAPER_METHODS.index(labels[m]) if labels[m] in PAPER_METHODS
                                                else len(PAPER_METHODS), m))
    used_paper = set()
    for method in order:
        label = labels[method]
        name = f"{method} (ours)" if label == method else f"{label} [{method}] (ours)"
        table[name] = ours[method].to_numpy()
        if label in PAPER_METHODS and label not in used_paper:
            used_paper.add(label)
            table[f"{label} (paper)"] = [paper[label].get((s, a, d), math.nan) for s, a, d in
                                         zip(table["map_size"], table["num_agents"], table["num_dynamic"],
                                             strict=True)]
    return table


def _with_interval(value: float, low: float, high: float, digits: int = 3) -> str:
    if not math.isfinite(value):
        return "-"
    return f"{value:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def table1_details(summary: pd.DataFrame) -> pd.DataFrame:
    """Table I in full, one row per setting and method (learned ones once sampled, once greedy when both were
    evaluated): success with its 95 % bootstrap interval, CSR with its 95 % Wilson interval, collisions per
    episode by kind, makespan, extra-time ratio, and the paper's success rate for that method and setting."""
    if not len(summary):
        return pd.DataFrame()
    paper = paper_table1().set_index(["map_size", "num_agents", "num_dynamic"])
    rows = []
    for _, r in summary.iterrows():
        label = r["paper_method"]
        in_paper = label in PAPER_METHODS and (r["map_size"], r["num_agents"], r["num_dynamic"]) in paper.index
        rows.append({
            "setting": r["setting"], "method": r["method"],
            "acting": (r.get("acting") or "-") + (f" [acting: {r['acting_override']}]"
                                                  if r.get("acting_override") else ""),
            "paper column": label, "episodes": int(r["episodes"]),
            "success [95% CI]": _with_interval(r["success_rate"], r["success_low"], r["success_high"]),
            "paper success": (f"{paper.loc[(r['map_size'], r['num_agents'], r['num_dynamic']), label]:.3f}"
                              if in_paper else "-"),
            "CSR [95% CI]": _with_interval(r["all_success"], r["all_success_low"], r["all_success_high"]),
            "collisions static / agent / dynamic": " / ".join(
                "-" if not math.isfinite(r[c]) else f"{r[c]:.2f}"
                for c in ("collisions_static", "collisions_agent", "collisions_dynamic")),
            "makespan": "-" if not math.isfinite(r["makespan"]) else f"{r['makespan']:.1f}",
            "extra-time ratio": "-" if not math.isfinite(r["extra_time_ratio"]) else f"{r['extra_time_ratio']:.3f}",
            "failed": int(r["failed"])})
    return pd.DataFrame(rows)


#: How the intervals of table1_details are computed, for the report's text.
INTERVALS_NOTE = (f"Success: the mean over episodes of the share of agents that arrived, with a 95 % percentile "
                  f"bootstrap interval over episodes ({BOOTSTRAP_RESAMPLES} resamples, seed {BOOTSTRAP_SEED}; the "
                  "agents of one episode are not independent, so no binomial interval over agents). CSR: the "
                  "share of episodes in which every agent arrived, with a 95 % Wilson score interval. Collisions: "
                  "mean blocked moves per episode by what blocked them. Makespan: mean over all-success episodes. "
                  "Learned policies act sampled (the paper's stochastic policy) and, where evaluated with "
                  "`--greedy`, greedily.")


# ---------------------------------------------------------------------- goal ranges
_GOAL_RANGE_NAME = re.compile(r"(?:^|[^a-z])(?:gr|goal_?range|goal|range)[_=-]?(\d+)(?![0-9])", re.IGNORECASE)


def setting_goal_ranges(frame: pd.DataFrame, suite_files: Iterable[str | os.PathLike[str]] = (),
                        search_dirs: Iterable[str | os.PathLike[str]] = ()) -> dict[tuple[str, str], int | None]:
    """(suite, setting) -> goal range of every setting in an eval frame: from the suite files given, else a
    suite file in ``search_dirs`` (default ``jobs/eval/`` of the checkout) whose name is the suite's, else the
    setting's name ('..._gr15', 'goal_range_15', 'range15'); None where none of them says."""
    from ..evaluation.suite import load_suite

    pairs = frame[["suite", "setting"]].drop_duplicates() if len(frame) else pd.DataFrame(columns=["suite", "setting"])
    known: dict[tuple[str, str], int | None] = {}
    candidates = [Path(p) for p in suite_files]
    dirs = [Path(d) for d in search_dirs] or [Path(__file__).resolve().parents[2] / "jobs" / "eval"]
    for directory in dirs:
        if directory.is_dir():
            candidates.extend(sorted(directory.glob("*.yaml")))
    suites_wanted = set(pairs["suite"])
    for path in candidates:
        try:
            suite = load_suite(path)
        except MapperError:
            continue
        if suite.name not in suites_wanted:
            continue
        for setting in suite.settings:
            known.setdefault((suite.name, setting.name), setting.goal_range)
    out: dict[tuple[str, str], int | None] = {}
    for suite_name, setting in pairs.itertuples(index=False):
        value = known.get((suite_name, setting))
        if value is None:
            match = _GOAL_RANGE_NAME.search(setting)
            value = int(match.group(1)) if match else None
        out[(suite_name, setting)] = value
    return out


def goal_range_suites(frame: pd.DataFrame, **kwargs: Any) -> list[str]:
    """The suites of an eval frame with at least two distinct known goal ranges (a goal-range sweep)."""
    ranges = setting_goal_ranges(frame, **kwargs)
    per_suite: dict[str, set[int]] = {}
    for (suite, _setting), value in ranges.items():
        if value is not None:
            per_suite.setdefault(suite, set()).add(value)
    return sorted(suite for suite, values in per_suite.items() if len(values) >= 2)


# ---------------------------------------------------------------------- helpers for the notebooks
def note(text: str) -> None:
    """Show ``text`` as markdown output of a notebook cell (printed outside IPython)."""
    try:
        from IPython.display import Markdown, display
    except ImportError:  # not in a notebook
        print(text)
        return
    display(Markdown(text))


def save_figure(fig: Any, out_dir: str | os.PathLike[str], name: str, show: bool = True) -> Path:
    """Save a matplotlib figure as ``out_dir/name`` (PNG), close it and show the file in the notebook."""
    import matplotlib.pyplot as plt

    path = Path(out_dir) / name
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    if show:
        try:
            from IPython.display import Image, display
        except ImportError:
            return path
        display(Image(filename=str(path)))
    return path


def markdown_table(frame: pd.DataFrame, digits: int = 3, index: bool = False, max_rows: int | None = None) -> str:
    """A GitHub markdown table of ``frame``; floats to ``digits`` places, missing values as '-'."""
    if index:
        frame = frame.reset_index()
    if max_rows is not None and len(frame) > max_rows:
        frame = frame.iloc[:max_rows]

    def cell(value: Any) -> str:
        if value is None or (not isinstance(value, str) and pd.api.types.is_scalar(value) and pd.isna(value)):
            return "-"
        if isinstance(value, bool):
            return str(value)
        if isinstance(value, float):
            return f"{value:.{digits}f}"
        return str(value).replace("|", "\\|").replace("\n", " ")

    header = "| " + " | ".join(str(c) for c in frame.columns) + " |"
    rule = "|" + "|".join("---" for _ in frame.columns) + "|"
    body = ["| " + " | ".join(cell(v) for v in row) + " |" for row in frame.itertuples(index=False)]
    return "\n".join([header, rule, *body])


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "run"
