"""Compact results and figure of the shipped policies' stage-2 runs (docs/experiments/paper_policies/run.sh; issue 8).

    python docs/experiments/stage2/analysis.py RUN_DIR=POLICY [...]
        # compact these runs into stage2_runs.parquet beside it (the rows of runs not named here are kept)
    python docs/experiments/stage2/analysis.py --redraw
        # stage2_runs.png and stage2_runs_summary.md from it

One row per (policy, completed generation), as the recipe experiment's table
(mapper_pbt.analysis.experiment.generation_rows): the population's mean training success, return and collision rate,
the run's agent-steps and wall time. `mapper`'s stage-2 run directory did not survive its machine; its curve is the
shipped run's rows in stage2_init.parquet (per update, there), so the figure draws it from that table.

A policy trained over several sittings (``paper_policies.sh more-<policy>``: a run ``--init-from`` the shipped
policy of the same name) has a run per sitting; each is compacted under its own run id (compacting a run again
replaces its rows), and its ``start_generation`` is the generations its source had (the run manifest's
``init_from.budget``), so the sittings draw as one curve.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

from mapper_pbt.analysis.experiment import generation_rows, merge_kept
from mapper_pbt.analysis.frames import markdown_table
from mapper_pbt.learning import policies

OUT = Path(__file__).resolve().parent  # this experiment's folder: its compact rows, figures and summary
COMPACT = OUT / "stage2_runs.parquet"
MAPPER_LABEL = "value_coef 0.001, the shipped run (53 generations)"  # its rows in stage2_init.parquet
BLOCK = 10  # generations per row of the summary


def compact(named: dict[str, Path] | list[tuple[str, Path]], compact_path: Path = COMPACT) -> pd.DataFrame:
    """Compact the runs (policy -> run directory, or (policy, run directory) pairs: a policy's several sittings
    in one call) into ``compact_path``, keeping the rows of every other run there."""
    frames = []
    for policy, run_dir in (named.items() if isinstance(named, dict) else named):
        rows = generation_rows(run_dir)
        if rows.empty:
            raise SystemExit(f"docs/experiments/stage2/analysis.py: {run_dir}: no completed generation (expected a "
                             "run directory)")
        rows.insert(0, "run", run_dir.name)
        rows.insert(0, "policy", policy)
        rows["start_generation"] = start_generation(run_dir, policy)
        frames.append(rows)
    frame = merge_kept(pd.concat(frames, ignore_index=True), compact_path, key="run", prepare=_earlier_columns)
    frame = frame.sort_values(["policy", "start_generation", "generation"], ignore_index=True)
    frame.to_parquet(compact_path, index=False)
    return frame


def start_generation(run_dir: Path, policy: str) -> int:
    """Generations of the policy's earlier sittings: what the run's source had cost when the run started from
    the shipped policy of the same name, else 0 (a stage 2 from a stage-1 policy starts at generation 0)."""
    source = policies.run_manifest(run_dir).get("init_from")
    if not source or source.get("kind") != "policy" or source.get("name") != policy:
        return 0
    return int((source.get("budget") or {}).get("generations") or 0)


def _earlier_columns(kept: pd.DataFrame) -> pd.DataFrame:
    if "start_generation" not in kept:
        kept["start_generation"] = 0  # rows compacted before sittings were: each a policy's only run
    return kept


def mapper_curve() -> pd.DataFrame:
    """`mapper`'s shipped stage-2 run, one row per generation, from stage2_init.parquet (per update there)."""
    table = OUT / "stage2_init.parquet"
    if not table.exists():
        return pd.DataFrame()
    rows = pd.read_parquet(table)
    rows = rows[rows.run == MAPPER_LABEL]
    return (rows.groupby("generation").agg(success=("success", "mean"), ret=("return_mean", "mean"))
            .reset_index().assign(policy="mapper"))


def _stage2_generation(frame: pd.DataFrame) -> pd.Series:
    """A row's generation counted from the start of the policy's stage 2 (over its sittings)."""
    return (frame.generation + frame.start_generation).astype("int64")


def blocks(frame: pd.DataFrame) -> pd.DataFrame:
    """Mean training success per block of BLOCK generations, a column per policy."""
    frame = frame.assign(block=_stage2_generation(frame) // BLOCK)
    table = frame.groupby(["block", "policy"]).success.mean().unstack("policy")
    table.index = [f"{b * BLOCK}-{b * BLOCK + BLOCK - 1}" for b in table.index]
    return table.rename_axis("generations").reset_index()


def redraw(frame: pd.DataFrame) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = pd.concat([mapper_curve(), frame], ignore_index=True).fillna({"start_generation": 0})  # mapper's 1st
    fig, ax = plt.subplots(figsize=(7, 4))
    for policy, g in curves.groupby("policy", sort=True):
        g = g.assign(x=_stage2_generation(g)).sort_values("x")
        ax.plot(g.x, g.success.rolling(3, min_periods=1).mean(), label=policy)
        for start in sorted(set(g.start_generation) - {0}):  # where a later sitting began
            ax.axvline(start, color=ax.lines[-1].get_color(), ls=":", lw=0.8)
    ax.set_xlabel("stage-2 generation (K = 50 episodes per member; mapper-code, the code's recipe: K = 100)")
    ax.set_ylabel("training success (3-generation mean)")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="center right")
    ax.set_title("stage 2 of the shipped policies, each from its own stage 1 (one seed)", fontsize=10)
    ax.text(0.99, 0.02, "dotted: a new sitting", transform=ax.transAxes, ha="right", fontsize=8)
    fig.tight_layout()
    fig.savefig(OUT / "stage2_runs.png", dpi=110)
    budget = (frame.groupby(["policy", "run"], sort=False)
              .agg(start_generation=("start_generation", "first"), generations=("generation", "size"),
                   agent_steps=("agent_steps", "max"), wall_min=("wall_time_s", "max"), cpu=("cpu", "last"))
              .assign(wall_min=lambda t: t.wall_min / 60).reset_index())
    text = ("<!-- written by docs/experiments/stage2/analysis.py --redraw -->\n"
            f"Training success per block of {BLOCK} generations:\n\n{markdown_table(blocks(curves))}\n\n"
            "Budgets (this table's runs; `mapper`'s first sitting: docs/experiments/stage2/README.md):\n\n"
            f"{markdown_table(budget)}\n")
    (OUT / "stage2_runs_summary.md").write_text(text)
    print(text)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="*", metavar="RUN_DIR=POLICY")
    parser.add_argument("--redraw", action="store_true")
    args = parser.parse_args(argv)
    named = []
    for item in args.runs:
        run, sep, policy = item.rpartition("=")
        if not sep or not run or not policy:
            parser.error(f"{item!r}: expected RUN_DIR=POLICY")
        named.append((policy, Path(run)))
    frame = compact(named) if named else _earlier_columns(pd.read_parquet(COMPACT))
    if args.redraw or not named:
        redraw(frame)
    return 0


if __name__ == "__main__":
    sys.exit(main())
