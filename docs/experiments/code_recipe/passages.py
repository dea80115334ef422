"""Compact results and figure of the passage curriculum (docs/experiments/code_recipe/passages.sh; issue 24).

    python docs/experiments/code_recipe/passages.py RUNS_DIR [--validation EVAL_RUN] [--validation-crowd EVAL_RUN]
        # compact RUNS_DIR/<curriculum>-s<seed> runs (and the validation suites' eval rows) into this folder, then draw
    python docs/experiments/code_recipe/passages.py --redraw
        # passages.png and passages_summary.md from the compact rows

One row per (run, completed generation), as the recipe experiment's table
(mapper_pbt.analysis.experiment.generation_rows), plus the curriculum stage the generation trained in. The summary has
a row per run and stage: generations spent there, agent-steps at its end, training success and return over its first
and last 3 generations (so a stage in which success fell while the return rose, the reward-hacking pattern, shows),
collisions by kind and how often the alert fired. The validation table (jobs/eval/validation.yaml: seeds disjoint from
every reported suite) has the mean success and static collisions per setting and policy: what chose the policy to
ship; the crowd validation table (jobs/eval/validation_crowd.yaml) the same for crowds, for the crowd stage
(jobs/code_crowd.yaml, runs crowd-s<seed> and crowd-occ-s<seed>).
"""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

import pandas as pd

from mapper_pbt import results
from mapper_pbt.analysis.experiment import COLLISIONS, RUN_NAME, generation_rows, markdown, merge_kept
from mapper_pbt.analysis.pack import acting_key

OUT = Path(__file__).resolve().parent  # this experiment's folder: its compact rows, figures and summary
COMPACT = OUT / "passages.parquet"
VALIDATION = OUT / "passages_validation.parquet"
CROWD_VALIDATION = OUT / "crowd_validation.parquet"  # jobs/eval/validation_crowd.yaml's rows
LAYOUTS = OUT / "passages_layouts.parquet"
STAGES = ("open", "doors", "tight",  # jobs/code_passages.yaml, open to tight
          "wide-doors", "one-cell-doors",  # jobs/code_doors.yaml (runs passages-doors-s<seed>)
          "crowd")  # jobs/code_crowd.yaml (runs crowd-s<seed>, crowd-occ-s<seed>)
# the variants compacted: passages, passages-doors, doors-la1, crowd, crowd-occ (not code-s0 ...)
CURRICULA = ("passages", "doors", "crowd")
EDGE = 3  # generations averaged at a stage's start and end


def run_rows(run_dir: Path) -> pd.DataFrame:
    rows = generation_rows(run_dir)
    if rows.empty:
        return rows
    episodes = results.read(run_dir, "episodes")
    stage = episodes.groupby("generation").stage.last()
    rows.insert(1, "stage", rows.generation.map(stage))
    return rows


WIDTHS = ("door", "aisle", "corridor")  # a generator's parameters that set how wide its passages are


def layout(map_identity: str) -> str:
    """The kind of layout an episode's map is: a generator's kind and the width of its passages (``rooms door=1``;
    a pool may hold one kind at two widths), or the bundled map's name. The first curriculum's committed rows were
    compacted before the width was part of the label: there each stage's pool held one width of each kind."""
    kind, _, query = map_identity.partition("?")
    kind = kind.removeprefix("generate:")
    widths = [part for part in query.split("&") if part.split("=", 1)[0] in WIDTHS]
    return " ".join([kind, *widths])


def layout_rows(run_dir: Path) -> pd.DataFrame:
    """One row per completed generation and kind of layout (the pool entries of its stage): the episodes'
    mean own success, return, length and collisions by kind, so a stage's mean can be told apart by layout."""
    episodes = results.read(run_dir, "episodes")
    selection = results.read(run_dir, "selection")
    if episodes.empty or selection.empty:
        return pd.DataFrame()
    episodes = episodes[episodes.generation.isin(set(selection.generation))].copy()
    episodes["layout"] = episodes["map"].fillna("unknown").astype(str).map(layout)  # a row without a map: unknown
    return (episodes.groupby(["generation", "stage", "layout"])
            .agg(episodes=("episode", "size"), own_success=("own_success_rate", "mean"), ret=("return", "mean"),
                 steps=("steps", "mean"), **{kind: (kind, "mean") for kind in COLLISIONS})
            .reset_index())


def compact(runs_dir: Path, compact_path: Path = COMPACT, layouts_path: Path | None = None) -> pd.DataFrame:
    frames, layouts = [], []
    for run_dir in sorted(p for p in runs_dir.iterdir() if p.is_dir()):
        match = RUN_NAME.fullmatch(run_dir.name)
        if not match or not match["variant"].startswith(CURRICULA):
            continue
        rows = run_rows(run_dir)
        if rows.empty:
            continue
        for frame, rows_of in ((frames, rows), (layouts, layout_rows(run_dir))):
            rows_of.insert(0, "seed", int(match["seed"]))
            rows_of.insert(0, "run", run_dir.name)
            frame.append(rows_of)
    if not frames:
        raise SystemExit(f"docs/experiments/code_recipe/passages.py: {runs_dir}: no passages*-s<seed>, "
                         "doors*-s<seed> or crowd*-s<seed> run with a completed generation")
    frame = merge_kept(pd.concat(frames, ignore_index=True), compact_path)
    frame = frame.sort_values(["seed", "generation"], ignore_index=True)
    frame.to_parquet(compact_path, index=False)
    layouts_path = layouts_path or compact_path.with_name(compact_path.stem + "_layouts.parquet")
    by_layout = merge_kept(pd.concat(layouts, ignore_index=True), layouts_path)
    by_layout.sort_values(["seed", "generation", "layout"], ignore_index=True).to_parquet(layouts_path, index=False)
    return frame


def layout_summary(rows: pd.DataFrame) -> pd.DataFrame:
    """Per run, stage and layout: the last 3 generations of the stage, plain means of their rows."""
    out = []
    for (run, stage), g in rows.groupby(["run", "stage"], sort=False):
        last = sorted(g.generation.unique())[-EDGE:]
        tail = g[g.generation.isin(last)]
        for name, t in tail.groupby("layout"):
            out.append({"run": run, "stage": stage, "layout": name, "generations": f"{min(last)}-{max(last)}",
                        "episodes": int(t.episodes.sum()), "success": t.own_success.mean(), "return": t.ret.mean(),
                        "steps": t.steps.mean(),
                        **{f"{k.removeprefix('collisions_')}_per_episode": t[k].mean() for k in COLLISIONS}})
    table = pd.DataFrame(out)
    table["order"] = table.stage.map({s: i for i, s in enumerate(STAGES)})
    return table.sort_values(["run", "order", "layout"]).drop(columns="order")


def summary(frame: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for (run, stage), g in frame.groupby(["run", "stage"], sort=False):
        g = g.sort_values("generation")
        head, tail = g.head(EDGE), g.tail(EDGE)
        rows.append({"run": run, "stage": stage, "generations": f"{g.generation.min()}-{g.generation.max()}",
                     "agent_steps_end": int(g.agent_steps.iloc[-1]), "wall_min_end": g.wall_time_s.iloc[-1] / 60,
                     "success_first3": head.own_success.mean(), "success_last3": tail.own_success.mean(),
                     "return_first3": head.ret.mean(), "return_last3": tail.ret.mean(),
                     **{f"{k.removeprefix('collisions_')}_per_episode": g[k].mean() for k in COLLISIONS},
                     "alerts": int(g.alerts.sum())})
    table = pd.DataFrame(rows)
    table["order"] = table.stage.map({s: i for i, s in enumerate(STAGES)})
    return table.sort_values(["run", "order"]).drop(columns="order")


def compact_validation(eval_dir: Path, path: Path = VALIDATION) -> pd.DataFrame:
    rows = results.read(eval_dir, "eval")
    if rows.empty:
        raise SystemExit(f"docs/experiments/code_recipe/passages.py: {eval_dir}: no eval rows")
    keep = [c for c in ("setting", "method", "acting", "episode", "success_rate", "all_success", "steps",
                        "collisions_static", "collisions_agent", "collisions_dynamic", "weights_digest",
                        "acting_override")
            if c in rows]
    rows = rows[keep]
    if path.exists():  # sittings add up, as `report --pack` does: a method's new rows of a setting replace its old
        old = pd.read_parquet(path)
        replaced = set(zip(rows.method, acting_key(rows), rows.setting, strict=True))
        kept = [key not in replaced for key in zip(old.method, acting_key(old), old.setting, strict=True)]
        rows = pd.concat([old[kept], rows], ignore_index=True)
    rows = rows.sort_values(["setting", "method", "episode"], ignore_index=True)
    rows.to_parquet(path, index=False)
    return rows


def validation_table(rows: pd.DataFrame) -> pd.DataFrame:
    return (rows.groupby(["setting", "method"]).agg(episodes=("episode", "size"), success=("success_rate", "mean"),
                                                    static_per_episode=("collisions_static", "mean"))
            .reset_index())


def choice(rows: pd.DataFrame, candidates: list[str] | None = None) -> pd.DataFrame:
    """The trained policies ranked as the shipped one is chosen: by the lowest success over the validation
    settings (a policy that jams in one kind of passage loses to one that is fair everywhere), then the mean
    success, then the fewest static collisions per episode. LRA* and other planners are shown, not ranked."""
    return _ranked(validation_table(rows), rows, candidates)


def _ranked(table: pd.DataFrame, rows: pd.DataFrame, candidates: list[str] | None) -> pd.DataFrame:
    """:func:`choice`'s ranking of a per-setting ``table`` (``validation_table``'s columns); ``rows``: the eval rows
    it came from (their acting overrides)."""
    table = table[table.method.isin(candidates)] if candidates else table[table.method != "lra_star"]
    ranked = (table.groupby("method").agg(worst=("success", "min"), mean=("success", "mean"),
                                          static_per_episode=("static_per_episode", "mean"))
              .reset_index())
    ranked = ranked.sort_values(["worst", "mean", "static_per_episode", "method"],
                                ascending=[False, False, True, True], ignore_index=True)
    # A policy evaluated acting otherwise than it was trained (a labelled variant, such as mapper-general) is
    # ranked with the others and says so: the README names the best one and the best one trained as it acts.
    overrides = (rows.dropna(subset=["acting_override"]).groupby("method").acting_override.first()
                 if "acting_override" in rows else pd.Series(dtype=object))
    ranked["acting_override"] = ranked.method.map(overrides).astype(object).fillna("-")
    return ranked


def both_suites(passages: pd.DataFrame, crowds: pd.DataFrame) -> pd.DataFrame:
    """:func:`choice` over the settings of both validation suites (each suite's per-setting success, as its own
    table has them), for the policies with rows in both: a policy chosen after the crowd stage must hold the
    passages as well as the crowds."""
    methods = sorted((set(passages.method) & set(crowds.method)) - {"lra_star"})
    table = pd.concat([validation_table(passages), validation_table(crowds)], ignore_index=True)
    return _ranked(table, pd.concat([passages, crowds], ignore_index=True), methods)


def redraw(frame: pd.DataFrame) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    layouts = pd.read_parquet(LAYOUTS) if LAYOUTS.exists() else pd.DataFrame(columns=["run", "seed"])
    curricula = sorted({RUN_NAME.fullmatch(run)["variant"] for run in frame.run})  # passages, passages-doors
    fig, axes = plt.subplots(1, 1 + len(curricula), figsize=(6 * (1 + len(curricula)), 4.2), squeeze=False)
    axes = axes[0]
    colours = {}
    ax = axes[0]
    for run, g in frame.groupby("run"):
        g = g.sort_values("generation")
        (line,) = ax.plot(g.generation, g.own_success, marker=".", lw=1, label=run)
        colours[run] = line.get_color()
        for stage, s in g.groupby("stage", sort=False):  # where this run moved on to the next stage
            if s.generation.min() > g.generation.min():
                ax.axvline(s.generation.min() - 0.5, color=line.get_color(), ls="--", lw=0.8)
                ax.text(s.generation.min() - 0.4, ax.get_ylim()[0], stage, color=line.get_color(), fontsize=7,
                        va="bottom")
    ax.set_ylabel("training success (own agents), every episode")
    ax.set_title("every run by generation; dashed: the run moves on to the next stage", fontsize=9)
    for ax, curriculum in zip(axes[1:], curricula, strict=True):
        mine = layouts[layouts.run.map(lambda r: RUN_NAME.fullmatch(r)["variant"]) == curriculum]
        names = sorted(mine.layout.unique())
        styles = dict(zip(names, itertools.cycle(("-", "--", ":", "-.")), strict=False))
        for (run, name), g in mine.groupby(["run", "layout"]):
            g = g.sort_values("generation")
            ax.plot(g.generation, g.own_success, ls=styles[name], marker=".", lw=1, color=colours.get(run),
                    label=f"{run}: {name}")
        ax.legend(fontsize=6, ncol=2)
        ax.set_ylabel("training success by layout")
        ax.set_title(f"{curriculum}: the same episodes by layout", fontsize=9)
    for ax in axes:
        ax.set_xlabel("generation (K = 100 episodes per member)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("passage curricula from mapper-code, every seed\n(passages: jobs/code_passages.yaml; "
                 "passages-doors: jobs/code_doors.yaml; doors-la1: the same, the carrot one cell ahead; "
                 "crowd-occ: jobs/code_crowd.yaml from mapper-doors, the occupied-cell mask)", fontsize=10)
    fig.tight_layout()
    fig.savefig(OUT / "passages.png", dpi=110)
    text = "# Passage curriculum: every run, by stage\n\n" + markdown(summary(frame))
    if LAYOUTS.exists():
        text += ("\n# By layout: each stage's last 3 generations\n\n"
                 + markdown(layout_summary(pd.read_parquet(LAYOUTS))))
    if VALIDATION.exists():
        rows = pd.read_parquet(VALIDATION)
        text += ("\n# Validation suite (jobs/eval/validation.yaml), what chooses the policy the README names\n\n"
                 + markdown(validation_table(rows))
                 + "\n# The trained policies ranked (worst setting, then mean, then static collisions; acting_override:"
                 " how a variant acts otherwise than it was trained)\n\n"
                 + markdown(choice(rows)))
    if CROWD_VALIDATION.exists():
        rows = pd.read_parquet(CROWD_VALIDATION)
        text += ("\n# Crowd validation suite (jobs/eval/validation_crowd.yaml), what chooses after the crowd stage\n\n"
                 + markdown(validation_table(rows))
                 + "\n# The trained policies ranked on the crowds (worst setting, mean, static collisions)\n\n"
                 + markdown(choice(rows)))
    if VALIDATION.exists() and CROWD_VALIDATION.exists():
        text += ("\n# Ranked over both validation suites (the methods with rows in both; worst of the 7 settings, "
                 "then their mean): what chose mapper-crowd\n\n" + markdown(both_suites(pd.read_parquet(VALIDATION),
                                                                                  pd.read_parquet(CROWD_VALIDATION))))
    (OUT / "passages_summary.md").write_text(text)
    print(text)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs_dir", nargs="?", type=Path)
    parser.add_argument("--validation", type=Path, help="an eval run of jobs/eval/validation.yaml")
    parser.add_argument("--validation-crowd", type=Path, help="an eval run of jobs/eval/validation_crowd.yaml")
    parser.add_argument("--redraw", action="store_true")
    args = parser.parse_args()
    frame = compact(args.runs_dir) if args.runs_dir else pd.read_parquet(COMPACT)
    if args.validation:
        compact_validation(args.validation)
    if args.validation_crowd:
        compact_validation(args.validation_crowd, CROWD_VALIDATION)
    redraw(frame)


if __name__ == "__main__":
    main()
