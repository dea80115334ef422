"""Compact results and figures of the recipe experiment (jobs/experiments/recipe.sh).

    python analysis/experiments.py RUNS_DIR            # compact RUNS_DIR/* into docs/experiments/recipe.parquet
                                                       # (rows of runs not in RUNS_DIR are kept)
    python analysis/experiments.py --redraw            # every figure + its <figure>_summary.md from it
    python analysis/experiments.py --redraw --figure fig3   # one figure

Two figures share the compact table (they share MAPPER's stage-1 runs, `shared-evo`): `recipe`
(jobs/experiments/recipe.sh: the population scheme, evolution on/off, the paper's plain A2C) and `fig3`
(jobs/experiments/fig3.sh: the paper's Fig. 3, MAPPER against both ablations and PRIMAL*).

The compact table has one row per (run, generation): the population's mean success, return and collision
rate over the generation's episodes, and the run's cumulative agent-steps and wall time at its end. Runs are
named <variant>-s<seed>. Reads the runs through mapper_pbt.results (the schemas' owner).
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np
import pandas as pd

from mapper_pbt import results

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "experiments"
COMPACT = OUT / "recipe.parquet"
_RUN = re.compile(r"(?P<variant>.+)-s(?P<seed>\d+)")
TARGET = 0.9
#: figure -> {variant: label}: which runs each figure draws, in legend order
FIGURES: dict[str, dict[str, str]] = {
    "recipe": {"shared-evo": "shared-evo", "shared-evo-bf16": "shared-evo", "self-evo": "self-evo",
               "shared-noevo": "shared-noevo", "self-noevo": "self-noevo", "shared-paper": "shared-paper"},
    "precision": {"shared-evo": "shared-evo", "shared-evo-bf16": "shared-evo"},
    "fig3": {"shared-evo": "MAPPER", "shared-evo-bf16": "MAPPER", "no-traj": "MAPPER w/o traj",
             "no-traj-bf16": "MAPPER w/o traj", "no-guid": "MAPPER w/o guid", "no-guid-bf16": "MAPPER w/o guid",
             "primal-star": "PRIMAL*"},
    # jobs/experiments/code_recipe.sh (issue 24): the authors' code's recipe, with and without the blocked-move
    # mask, then success fitness and explore on the masked one; the paper's recipe is shared-evo (fp32 rows)
    "code_recipe": {"shared-evo": "paper's recipe (jobs/stage1.yaml)", "code": "code's recipe",
                    "code-mask": "code's recipe + mask", "code-mask-success": "code + mask, success fitness",
                    "code-mask-explore": "code + mask, explore"},
}
#: figures that draw every seed's own curve as well as the mean and the band
EVERY_SEED = {"code_recipe"}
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
    per_gen["cpu"] = _cpu(manifest)
    per_gen["precision"] = _precision(manifest)
    return per_gen


def compact(runs_dir: Path, compact_path: Path = COMPACT) -> pd.DataFrame:
    """Compact every ``<variant>-s<seed>`` run under ``runs_dir`` into ``compact_path`` (one row per run and
    completed generation), keeping the rows of runs that are not under ``runs_dir``."""
    frames = []
    for run_dir in sorted(p for p in runs_dir.iterdir() if p.is_dir()):
        match = _RUN.fullmatch(run_dir.name)
        if not match:
            continue
        per_gen = generation_rows(run_dir)
        if per_gen.empty:
            continue
        per_gen.insert(0, "seed", int(match["seed"]))
        per_gen.insert(0, "variant", match["variant"])
        per_gen.insert(0, "run", run_dir.name)
        frames.append(per_gen)
    if not frames:
        raise SystemExit(f"{runs_dir}: no run directories named <variant>-s<seed> with finished generations")
    frame = merge_kept(pd.concat(frames, ignore_index=True), compact_path, prepare=_earlier_columns)
    frame = frame.sort_values(["variant", "seed", "generation"], ignore_index=True)
    compact_path.parent.mkdir(parents=True, exist_ok=True)
    frame.to_parquet(compact_path, index=False)
    return frame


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


def _earlier_columns(kept: pd.DataFrame) -> pd.DataFrame:
    for column in (*COLLISIONS, "alerts"):  # compacted before these were: unknown
        if column not in kept:
            kept[column] = np.nan
    if "cpu" not in kept:
        kept["cpu"] = EARLIER_CPU
    if "precision" not in kept:
        kept["precision"] = "fp32"  # that machine had no native bf16: every run there trained in fp32
    return kept


#: the machine of the rows compacted before the table had a ``cpu`` column (2026-12-15, recipe.md)
EARLIER_CPU = "Intel Xeon (Skylake, 2 cores)"


def _sessions(manifest: pd.DataFrame) -> list[dict]:
    if manifest.empty or "budget_json" not in manifest or not isinstance(manifest.budget_json.iloc[0], str):
        return []
    budget = json.loads(manifest.budget_json.iloc[0])
    return [s.get("machine") or {} for s in budget.get("sessions") or []] or [budget.get("machine") or {}]


def _precision(manifest: pd.DataFrame) -> str:
    """'bf16' or 'fp32': what the learner ran in, from the run's a2c.bf16 and its machines' ``bf16_native``
    (an explicit true on a machine that did not record it counts as bf16; 'auto' there as unknown)."""
    if manifest.empty or not isinstance(manifest.config_json.iloc[0], str):
        return "unknown"
    asked = json.loads(manifest.config_json.iloc[0]).get("a2c", {}).get("bf16", False)
    native = {m.get("bf16_native") for m in _sessions(manifest)}
    if asked is False or native == {False}:
        return "fp32"
    if native == {True} or asked is True and native <= {None, True}:
        return "bf16"
    return "mixed" if native == {True, False} else "unknown"


def _cpu(manifest: pd.DataFrame) -> str:
    """The CPU model(s) of a run's sessions, from its manifest's budget (several when it resumed elsewhere)."""
    machines = _sessions(manifest)
    models = [f"{m.get('cpu_model') or 'unknown'} ({m.get('cpu_count')} cores)" for m in machines]
    return " + ".join(dict.fromkeys(models)) or "unknown"


def summary_table(frame: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for _, g in frame.groupby("run"):
        g = g.sort_values("generation")
        hit = g[g.success.rolling(3, min_periods=3).mean() >= TARGET]
        tail = g.tail(5)
        smooth = g.success.rolling(3, min_periods=1).mean()
        at = {f"success_at_{m}M": (float(smooth[g.agent_steps >= m * 1e6].iloc[0])
                                   if (g.agent_steps >= m * 1e6).any() else None) for m in (0.5, 1.0, 1.5)}
        rows.append({"variant": g.variant.iloc[0], "seed": int(g.seed.iloc[0]), "status": g.status.iloc[-1],
                     "precision": g.precision.iloc[-1] if "precision" in g else "fp32",
                     "generations": int(g.generation.max()) + 1, "agent_steps": int(g.agent_steps.iloc[-1]),
                     "wall_min": g.wall_time_s.iloc[-1] / 60,
                     "agent_steps_to_0.9": int(hit.agent_steps.iloc[0]) if len(hit) else None,
                     "minutes_to_0.9": hit.wall_time_s.iloc[0] / 60 if len(hit) else None,
                     "final_success": tail.success.mean(), "final_collision_rate": tail.collision_rate.mean(),
                     "final_return": tail.ret.mean(), **at,
                     **{f"final_{k}": tail[k].mean() for k in COLLISIONS if k in g and g[k].notna().any()},
                     **({"alerts": int(g.alerts.sum())} if "alerts" in g and g.alerts.notna().any() else {})})
    return pd.DataFrame(rows).sort_values(["variant", "seed"])


def markdown(table: pd.DataFrame) -> str:
    def cell(value: object) -> str:
        if value is None or (isinstance(value, float) and np.isnan(value)):
            return "-"
        return f"{value:.3f}" if isinstance(value, float) else str(value)

    lines = ["| " + " | ".join(table.columns) + " |", "|" + " --- |" * len(table.columns)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in table.itertuples(index=False)]
    return "\n".join(lines) + "\n"


def redraw(frame: pd.DataFrame, figure: str = "recipe") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = FIGURES[figure]
    frame = frame[frame.variant.isin(labels)]
    live = sorted(set(frame.run[frame.status != "completed"]))
    if live:  # a run still going (or stopped short of its budget) would cut its arm's curves at its last generation
        print(f"{figure}: left out, not completed: {', '.join(live)}")
        frame = frame[~frame.run.isin(live)]
    if frame.empty:
        print(f"{figure}: no runs of {', '.join(labels)} in the compact table yet")
        return
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    for ax, x, label in ((axes[0], "agent_steps", "agent-steps (population total)"),
                         (axes[1], "wall_time_s", "wall time (s)")):
        for variant in (v for v in labels if v in set(frame.variant)):
            v = frame[frame.variant == variant]
            grid = np.linspace(0, v.groupby("run")[x].max().min(), 60)
            curves = []
            for _, g in v.groupby("run"):
                g = g.sort_values(x)
                curves.append(np.interp(grid, g[x], g.success.rolling(3, min_periods=1).mean()))
            curves = np.array(curves)
            precision = "/".join(sorted(set(v.precision))) if "precision" in v else "fp32"
            line, = ax.plot(grid, curves.mean(axis=0),
                            label=f"{labels[variant]}, {precision} ({len(curves)} seeds)")
            ax.fill_between(grid, curves.min(axis=0), curves.max(axis=0), color=line.get_color(), alpha=0.2)
            if figure in EVERY_SEED:  # every seed's own curve, none picked
                for _, g in v.groupby("run"):
                    g = g.sort_values(x)
                    ax.plot(g[x], g.success.rolling(3, min_periods=1).mean(), color=line.get_color(), lw=0.6,
                            alpha=0.6)
        ax.axhline(TARGET, color="grey", lw=0.8, ls="--")
        ax.set_xlabel(label)
        ax.set_ylabel("mean success (3-generation average)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{figure}: stage 1, equal agent-step budgets; mean over seeds, band = min-max")
    fig.tight_layout()
    fig.savefig(OUT / f"{figure}_success.png", dpi=110)
    table = summary_table(frame)
    (OUT / f"{figure}_summary.md").write_text(markdown(table))
    print(f"{figure}:")
    print(table.to_string(index=False))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs_dir", nargs="?", type=Path)
    parser.add_argument("--redraw", action="store_true")
    parser.add_argument("--figure", choices=sorted(FIGURES), action="append",
                        help="draw only this figure (repeatable; default: every figure)")
    args = parser.parse_args()
    frame = compact(args.runs_dir) if args.runs_dir else pd.read_parquet(COMPACT)
    for figure in args.figure or FIGURES:
        redraw(frame, figure)


if __name__ == "__main__":
    main()
