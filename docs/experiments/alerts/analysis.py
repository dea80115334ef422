"""The reward-hacking alert replayed on this project's own learning curves (docs/experiments/alerts/README.md).

    python docs/experiments/alerts/analysis.py               # alerts_summary.md beside it, from the compact curves
    python docs/experiments/alerts/analysis.py RUN_DIR [...] # also each member of these run directories (printed)

The rules (mapper_pbt.population.alerts.reward_hacking) are applied exactly as the coordinator applies them: one
(mean return, mean success) point per generation, the rule on the history after every generation. The curves are
the population means of docs/experiments/recipe/recipe.parquet (stage 1 runs: the recipe experiment and Fig. 3),
docs/experiments/general/general.parquet (drawn-layout runs; its per-family rows are weighted by their episodes) and
docs/experiments/stage2/stage2_runs.parquet (the stage 2 of the ablations and PRIMAL*). Whether a run "learnt"
is read off its curve: its last 20 generations' success against its first 20.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from mapper_pbt import results
from mapper_pbt.analysis.frames import markdown_table
from mapper_pbt.population.alerts import reward_hacking

OUT = Path(__file__).resolve().parent  # this experiment's folder: its compact rows, figures and summary
EXPERIMENTS = OUT.parent
WINDOW = 10  # run.alert_window's default


def curves() -> pd.DataFrame:
    """run, generation, ret, success: one population point per generation of every compacted run."""
    recipe = pd.read_parquet(EXPERIMENTS / "recipe" / "recipe.parquet")[["run", "generation", "ret", "success"]]
    general = pd.read_parquet(EXPERIMENTS / "general" / "general.parquet")
    weighted = general.assign(ret=general.ret * general.episodes, success=general.success * general.episodes)
    sums = weighted.groupby(["run", "generation"])[["ret", "success", "episodes"]].sum()
    general = sums[["ret", "success"]].div(sums.episodes, axis=0).reset_index()
    stage2 = pd.read_parquet(EXPERIMENTS / "stage2" / "stage2_runs.parquet")[["run", "generation", "ret", "success"]]
    # Stage-2 run ids can be Fig. 3's too (`primal-star-s2` is PRIMAL*'s stage 2 there, seed 2 here): keep apart.
    stage2 = stage2.assign(run="stage2/" + stage2.run.astype(str))
    return pd.concat([recipe, general, stage2], ignore_index=True).sort_values(["run", "generation"], kind="stable")


def first_alerts(points: Sequence[tuple[float, float]], window: int = WINDOW) -> dict[str, int | None]:
    """The first generation (index into ``points``) at which each kind of alert fires, None where it never does."""
    first: dict[str, int | None] = {"reward hacking": None, "slow reward hacking": None}
    for end in range(1, len(points) + 1):
        alert = reward_hacking(points[:end], window, -1)
        if alert is not None and first[alert.kind] is None:
            first[alert.kind] = end - 1
    return first


def replay(frame: pd.DataFrame, window: int = WINDOW) -> pd.DataFrame:
    rows = []
    for run, curve in frame.groupby("run", sort=True):
        points = list(zip(curve.ret.astype(float), curve.success.astype(float), strict=True))
        first = first_alerts(points, window)
        start, end = curve.success.iloc[:20].mean(), curve.success.iloc[-20:].mean()
        rows.append({"run": run, "generations": len(points), "success first 20": round(start, 3),
                     "success last 20": round(end, 3), "return first 20": round(curve.ret.iloc[:20].mean(), 2),
                     "return last 20": round(curve.ret.iloc[-20:].mean(), 2), "learnt": bool(end > start + 0.1),
                     "fast alert": first["reward hacking"], "slow alert": first["slow reward hacking"]})
    return pd.DataFrame(rows).astype({"fast alert": "Int64", "slow alert": "Int64"})


def member_replay(run_dir: Path, window: int = WINDOW) -> pd.DataFrame:
    """Each member's own points (its episodes' mean return and success per complete generation)."""
    episodes = results.read(run_dir, "episodes")
    complete = set(results.read(run_dir, "selection").generation)
    episodes = episodes[episodes.generation.isin(complete)]
    if episodes.empty:
        raise SystemExit(f"docs/experiments/alerts/analysis.py: {run_dir}: no episodes of a complete generation "
                         "(expected a run directory)")
    means = episodes.groupby(["member_id", "generation"])[["return", "success_rate"]].mean()
    rows = []
    for member, curve in means.groupby(level=0):
        first = first_alerts(list(zip(curve["return"], curve["success_rate"], strict=True)), window)
        rows.append({"run": run_dir.name, "member": member, "generations": len(curve),
                     "fast alert": first["reward hacking"], "slow alert": first["slow reward hacking"]})
    return pd.DataFrame(rows).astype({"fast alert": "Int64", "slow alert": "Int64"})


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="*", type=Path, help="run directories whose members to replay as well")
    args = parser.parse_args(argv)
    table = replay(curves())
    text = ("<!-- written by docs/experiments/alerts/analysis.py from recipe.parquet, general.parquet and "
            "stage2_runs.parquet -->\n"
            f"Population alerts replayed with run.alert_window = {WINDOW} (generation of the first alert, "
            "- for none):\n\n" + markdown_table(table) + "\n")
    (OUT / "alerts_summary.md").write_text(text)
    print(text)
    for run_dir in args.runs:
        print(markdown_table(member_replay(run_dir)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
