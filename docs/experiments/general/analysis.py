"""Compact results and figure of the drawn-layout training runs (issue 12, docs/experiments/general/README.md).

    python docs/experiments/general/analysis.py RUNS_DIR [RUN ...]
        # compact RUNS_DIR/RUN (default: every run) into general.parquet (the rows of runs not named here are kept)
    python docs/experiments/general/analysis.py --redraw
        # general.png, general_arms.png and general_summary.md (this folder) from it

One row per (run, complete generation, map family): the mean success rate, static-obstacle collisions per agent and
return of the generation's episodes on that family (the family is a map's identity up to its `?`: `32_32`,
`generate:warehouse`, ...), with the run's cumulative agent-steps and wall time at the generation's end.
Reads the runs through mapper_pbt.results (the schemas' owner).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from mapper_pbt import results
from mapper_pbt.analysis.experiment import merge_kept

OUT = Path(__file__).resolve().parent  # this experiment's folder: its compact rows, figures and summary
EXPERIMENTS = OUT.parent
COMPACT = OUT / "general.parquet"


def compact_run(run_dir: Path) -> pd.DataFrame:
    episodes = results.read(run_dir, "episodes")
    updates = results.read(run_dir, "updates")
    complete = set(results.read(run_dir, "selection").generation)  # a stopped run's last one may be partial
    episodes = episodes[episodes.generation.isin(complete)]
    updates = updates[updates.generation.isin(complete)]
    if episodes.empty:
        return pd.DataFrame()
    maps = episodes["map"].astype(object).where(episodes["map"].notna(), "unknown").astype(str)
    episodes = episodes.assign(family=maps.str.split("?").str[0],
                               static_per_agent=episodes.collisions_static / episodes.num_agents)
    rows = (episodes.groupby(["generation", "family"])
            .agg(success=("success_rate", "mean"), static_per_agent=("static_per_agent", "mean"),
                 ret=("return", "mean"), episodes=("episode", "size")).reset_index())
    totals = (episodes.groupby("generation")
              .agg(success_all=("success_rate", "mean"), wall_time_s=("wall_time_s", "max")).reset_index())
    steps = updates.groupby("generation").samples.sum().cumsum().rename("agent_steps").reset_index()
    entropy = updates.groupby("generation").entropy.mean().rename("entropy").reset_index()
    rows = rows.merge(totals, on="generation").merge(steps, on="generation", how="left")
    rows = rows.merge(entropy, on="generation", how="left")
    return rows.assign(run=run_dir.name)


def compact(runs_dir: Path, names: list[str] | None = None, compact_path: Path = COMPACT) -> pd.DataFrame:
    """Compact the runs ``names`` under ``runs_dir`` (default: every run there) into ``compact_path``; the rows of
    runs compacted before and not named here (another machine, a directory since removed) are kept, and a run
    compacted again replaces its own rows."""
    names = names or sorted(p.name for p in runs_dir.iterdir() if (p / "episodes").is_dir())
    frames = [compact_run(runs_dir / name) for name in names]
    table = merge_kept(pd.concat([f for f in frames if not f.empty], ignore_index=True), compact_path)
    compact_path.parent.mkdir(parents=True, exist_ok=True)
    table.to_parquet(compact_path, index=False)
    return table


#: Issue 12's question, "after the paper's curriculum or instead of it", in two panels (general_arms.png). Left,
#: stage 1 at the paper's budget: the paper's 20_20 (the recipe experiment's runs, recipe.parquet) against drawn
#: layouts from scratch (jobs/general_stage1.yaml). Right, the drawn-layout stage after the curriculum
#: (jobs/general.yaml --init-from mapper, carrot guidance, masked moves): the paper's collision penalty, and the
#: authors' code's -0.25 for agents and dynamic obstacles.
STAGE1_PAPER = "shared-evo"            # recipe.parquet's variant: jobs/stage1.yaml, the paper presets' scheme
STAGE1_DRAWN = {"drawn layouts, carrot + mask": "g1-cm-s0"}
AFTER = {"collision -5 (paper)": "general-cm-s0", "agent/dynamic collision -0.25 (code)": "general-cmc-s0"}


def blocks(table: pd.DataFrame, run: str, size: int = 13) -> pd.DataFrame:
    """``run``'s generations in consecutive blocks of ``size``: the mean over the block's generations of the
    success on all episodes and per map family, the return and the entropy, and the agent-steps at its end."""
    own = table[table.run == run]
    if own.empty:
        return pd.DataFrame()
    own = own.assign(block=own.generation // size, weighted_ret=own.ret * own.episodes)
    per_family = own.pivot_table(index="block", columns="family", values="success", aggfunc="mean")
    per_family.columns = [c.removeprefix("generate:") for c in per_family.columns]
    overall = own.drop_duplicates("generation")
    summary = overall.groupby("block").agg(first=("generation", "min"), last=("generation", "max"),
                                           agent_steps=("agent_steps", "max"), all=("success_all", "mean"))
    by_block = own.groupby("block")
    ret = by_block.weighted_ret.sum() / by_block.episodes.sum()
    entropy = overall.groupby("block").entropy.mean()
    return summary.join(per_family).assign(ret=ret, entropy=entropy).reset_index(drop=True)


def blocks_markdown(frame: pd.DataFrame) -> list[str]:
    families = [c for c in frame.columns if c not in ("first", "last", "agent_steps", "all", "ret", "entropy")]
    lines = ["| generations | agent-steps (end) | all | " + " | ".join(families) + " | return | entropy |",
             "| --- | --- | --- | " + " | ".join("---" for _ in families) + " | --- | --- |"]
    for row in frame.to_dict("records"):
        cells = " | ".join(f"{row[f]:.3f}" if pd.notna(row[f]) else "-" for f in families)
        lines.append(f"| {row['first']}-{row['last']} | {row['agent_steps'] / 1e6:.2f} M | {row['all']:.3f} | "
                     f"{cells} | {row['ret']:.1f} | {row['entropy']:.2f} |")
    return lines


def redraw() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    table = pd.read_parquet(COMPACT)
    runs = list(dict.fromkeys(table.run))
    fig, axes = plt.subplots(1, len(runs), figsize=(5.5 * len(runs), 4), sharey=True, squeeze=False)
    for ax, run in zip(axes[0], runs, strict=True):
        own = table[table.run == run]
        for family, rows in own.groupby("family"):
            ax.plot(rows.agent_steps / 1e6, rows.success, marker=".", label=family)
        overall = own.drop_duplicates("generation")
        ax.plot(overall.agent_steps / 1e6, overall.success_all, color="black", lw=2, label="all episodes")
        ax.set_title(run)
        ax.set_xlabel("agent-steps (millions)")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("training success rate")
    axes[0][-1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(OUT / "general.png", dpi=110)
    lines = ["| run | generations | agent-steps | first gen success | last gen success | entropy first / last |",
             "| --- | --- | --- | --- | --- | --- |"]
    for run in runs:
        overall = table[table.run == run].drop_duplicates("generation").sort_values("generation")
        first, last = overall.iloc[0], overall.iloc[-1]
        lines.append(f"| {run} | {len(overall)} | {last.agent_steps:,.0f} | {first.success_all:.3f} | "
                     f"{last.success_all:.3f} | {first.entropy:.2f} / {last.entropy:.2f} |")
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4))
    recipe = EXPERIMENTS / "recipe" / "recipe.parquet"
    if recipe.exists():
        paper = pd.read_parquet(recipe)
        for run, rows in paper[paper.variant == STAGE1_PAPER].groupby("run"):
            left.plot(rows.agent_steps / 1e6, rows.success.rolling(5, min_periods=1).mean(), color="tab:blue",
                      alpha=0.6, label=f"20_20 (paper): {run}")
    for label, run in {**STAGE1_DRAWN, **AFTER}.items():
        if run not in runs:
            continue
        overall = table[table.run == run].drop_duplicates("generation").sort_values("generation")
        ax = left if label in STAGE1_DRAWN else right
        ax.plot(overall.agent_steps / 1e6, overall.success_all.rolling(5, min_periods=1).mean(), lw=2,
                label=f"{label}: {run}")
    left.set_title("stage 1 from scratch, 1.5 M agent-steps")
    right.set_title("drawn-layout stage after the curriculum (init: mapper)")
    for ax in (left, right):
        ax.set_xlabel("agent-steps (millions)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    left.set_ylabel("training success (5-generation mean)")
    fig.tight_layout()
    fig.savefig(OUT / "general_arms.png", dpi=110)
    for run in runs:
        lines += ["", f"### {run}: blocks of 13 generations", "", *blocks_markdown(blocks(table, run))]
    (OUT / "general_summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs_dir", nargs="?", type=Path)
    parser.add_argument("runs", nargs="*")
    parser.add_argument("--redraw", action="store_true")
    args = parser.parse_args()
    if args.runs_dir is not None:
        table = compact(args.runs_dir, args.runs)
        print(f"{COMPACT}: {len(table)} rows, {table.run.nunique()} runs")
    if args.redraw or args.runs_dir is None:
        redraw()


if __name__ == "__main__":
    main()
