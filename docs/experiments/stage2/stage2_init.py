"""Stage 2 started from a stage-1 policy (`train jobs/stage2.yaml --init-from <stage-1 run>`): which loss
settings keep the policy the stage-1 run learned (docs/experiments/stage2/README.md).

    python docs/experiments/stage2/stage2_init.py RUN_DIR=LABEL [RUN_DIR=LABEL ...]   # -> stage2_init.parquet
    python docs/experiments/stage2/stage2_init.py --redraw      # the figure from the compact table

The compact table has one row per (run, update): the members' mean policy entropy, value loss, gradient norm
(before clipping) and n-step return target, and the generation's mean success (the population's episodes of
that generation). Reads the runs through mapper_pbt.results (the schemas' owner).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from mapper_pbt import results

OUT = Path(__file__).resolve().parent  # this experiment's folder: its compact rows, figures and summary
COMPACT = OUT / "stage2_init.parquet"


def compact(specs: list[str]) -> pd.DataFrame:
    frames = []
    for spec in specs:
        path, _, label = spec.partition("=")
        run_dir = Path(path)
        updates = results.read(run_dir, "updates")
        episodes = results.read(run_dir, "episodes")
        done = set(results.read(run_dir, "selection").generation)
        updates, episodes = updates[updates.generation.isin(done)], episodes[episodes.generation.isin(done)]
        per_update = updates.groupby(["generation", "update"]).agg(
            entropy=("entropy", "mean"), value_loss=("value_loss", "mean"), grad_norm=("grad_norm", "mean"),
            return_mean=("return_mean", "mean")).reset_index()
        success = episodes.groupby("generation").success_rate.mean()
        per_update["success"] = per_update.generation.map(success)
        per_update.insert(0, "run", label or run_dir.name)
        frames.append(per_update)
    frame = pd.concat(frames, ignore_index=True)
    OUT.mkdir(parents=True, exist_ok=True)
    frame.to_parquet(COMPACT, index=False)
    return frame


def redraw(frame: pd.DataFrame) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for run, g in frame.groupby("run", sort=False):
        g = g.sort_values("update")
        x = g["update"]  # not g.update: DataFrame.update is a method
        axes[0].plot(x, g.entropy, label=run)
        axes[1].plot(x, g.value_loss, label=run)
        per_gen = g.groupby("generation").success.first()
        axes[2].plot(per_gen.index, per_gen.values, marker="o", label=run)
    for ax, title in zip(axes, ("policy entropy (members' mean)", "value loss (scaled rewards)",
                                "success (population, per generation)"), strict=True):
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].set_xlabel("update")
    axes[1].set_xlabel("update")
    axes[1].set_yscale("log")
    axes[2].set_xlabel("generation (K = 50 episodes)")
    axes[2].legend(fontsize=8)
    fig.suptitle("Stage 2 (32x32, 20 agents, 30 dynamic obstacles) from a stage-1 policy, seed 0")
    fig.tight_layout()
    fig.savefig(OUT / "stage2_init.png", dpi=110)
    summary = frame.groupby(["run", "generation"]).agg(entropy=("entropy", "mean"), min_entropy=("entropy", "min"),
                                                       success=("success", "first")).round(3)
    print(summary.to_string())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="*", help="RUN_DIR=LABEL")
    parser.add_argument("--redraw", action="store_true")
    args = parser.parse_args()
    frame = compact(args.runs) if args.runs else pd.read_parquet(COMPACT)
    redraw(frame)


if __name__ == "__main__":
    main()
