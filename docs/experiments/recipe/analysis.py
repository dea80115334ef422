"""Compact results and figures of the stage-1 runs at equal agent-step budgets: the recipe experiment (run.sh
beside this file), Fig. 3 (../fig3/run.sh) and the authors' code's recipe (../code_recipe/run.sh).

    python docs/experiments/recipe/analysis.py RUNS_DIR     # compact RUNS_DIR/* into recipe/recipe.parquet
                                                            # (rows of runs not in RUNS_DIR are kept), then draw
    python docs/experiments/recipe/analysis.py --redraw     # every figure + its <figure>_summary.md from it
    python docs/experiments/recipe/analysis.py --redraw --figure fig3   # one figure
    python docs/experiments/recipe/analysis.py RUNS_DIR --figure code_recipe   # new code-recipe seeds, one figure

The figures share the compact table (they share MAPPER's stage-1 runs, `shared-evo`): `recipe` and
`precision` (this folder: the population scheme, evolution on/off, the paper's plain A2C; fp32 against bf16),
`fig3` (../fig3/: the paper's Fig. 3, MAPPER against both ablations and PRIMAL*) and `code_recipe`
(../code_recipe/); each figure and its summary land in its experiment's folder (FOLDER).

The compact table has one row per (run, generation): the population's mean success, return and collision
rate over the generation's episodes, and the run's cumulative agent-steps and wall time at its end. Runs are
named <variant>-s<seed>. Reads the runs through mapper_pbt.analysis.experiment.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from mapper_pbt.analysis.experiment import COLLISIONS, RUN_NAME, generation_rows, markdown, merge_kept

HERE = Path(__file__).resolve().parent
EXPERIMENTS = HERE.parent
COMPACT = HERE / "recipe.parquet"
TARGET = 0.9
#: figure -> {variant: label}: which runs each figure draws, in legend order
FIGURES: dict[str, dict[str, str]] = {
    "recipe": {"shared-evo": "shared-evo", "shared-evo-bf16": "shared-evo", "self-evo": "self-evo",
               "shared-noevo": "shared-noevo", "self-noevo": "self-noevo", "shared-paper": "shared-paper",
               "algorithm1": "Algorithm 1 (MC, discounted R_i)",
               "algorithm1-paper": "Algorithm 1, its plain loss too"},
    "precision": {"shared-evo": "shared-evo", "shared-evo-bf16": "shared-evo"},
    "fig3": {"shared-evo": "MAPPER", "shared-evo-bf16": "MAPPER", "no-traj": "MAPPER w/o traj",
             "no-traj-bf16": "MAPPER w/o traj", "no-guid": "MAPPER w/o guid", "no-guid-bf16": "MAPPER w/o guid",
             "primal-star": "PRIMAL*"},
    # ../code_recipe/run.sh (issue 24): the authors' code's recipe, with and without the blocked-move
    # mask, then success fitness and explore on the masked one; the paper's recipe is shared-evo (fp32 rows)
    "code_recipe": {"shared-evo": "paper's recipe (jobs/stage1.yaml)", "code": "code's recipe",
                    "code-mask": "code's recipe + mask", "code-mask-success": "code + mask, success fitness",
                    "code-mask-explore": "code + mask, explore", "code-mask-m2": "code + mask, 2 members"},
}
#: figures that draw every seed's own curve as well as the mean and the band
EVERY_SEED = {"code_recipe"}
#: the experiment folder (docs/experiments/<folder>/) each figure and its summary are written to
FOLDER = {"recipe": "recipe", "precision": "recipe", "fig3": "fig3", "code_recipe": "code_recipe"}


def compact(runs_dir: Path, compact_path: Path = COMPACT) -> pd.DataFrame:
    """Compact every ``<variant>-s<seed>`` run under ``runs_dir`` into ``compact_path`` (one row per run and
    completed generation), keeping the rows of runs that are not under ``runs_dir``."""
    frames = []
    for run_dir in sorted(p for p in runs_dir.iterdir() if p.is_dir()):
        match = RUN_NAME.fullmatch(run_dir.name)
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


def _earlier_columns(kept: pd.DataFrame) -> pd.DataFrame:
    for column in (*COLLISIONS, "alerts"):  # compacted before these were: unknown
        if column not in kept:
            kept[column] = np.nan
    if "cpu" not in kept:
        kept["cpu"] = EARLIER_CPU
    if "precision" not in kept:
        kept["precision"] = "fp32"  # that machine had no native bf16: every run there trained in fp32
    return kept


#: the machine of the rows compacted before the table had a ``cpu`` column (2026-12-15, README.md)
EARLIER_CPU = "Intel Xeon (Skylake, 2 cores)"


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
    out = EXPERIMENTS / FOLDER[figure]
    fig.savefig(out / f"{figure}_success.png", dpi=110)
    table = summary_table(frame)
    (out / f"{figure}_summary.md").write_text(markdown(table))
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
