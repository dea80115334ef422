"""The figures the stage-2, drawn-layout and Fig. 3 pages quote (docs/experiments/{stage2,general,fig3}/README.md),
recomputed from the committed compact rows with the experiments' own scripts and found in the pages as written
(issue 25): a page that drifts from its rows, or rows compacted again that change a quoted figure, fail here
until the page is corrected."""

from __future__ import annotations

import json
import re

import pandas as pd
from pages import EXPERIMENTS, ROOT, packed_success, script


def _script(folder: str, name: str = "analysis"):
    return script(folder, name, prefix="pages_")


def _page(folder: str) -> str:
    """The page with its line breaks (and a table row's) folded into single spaces."""
    return " ".join((EXPERIMENTS / folder / "README.md").read_text().split())


def _row(page: str, label: str) -> list[str]:
    """The cells of the markdown table row that starts with ``label`` (the first one)."""
    text = (EXPERIMENTS / page / "README.md").read_text()
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.lstrip().startswith("|") and cells[0] == label:
            return cells[1:]
    raise AssertionError(f"no row {label!r} in docs/experiments/{page}/README.md")


# --- stage 2 -----------------------------------------------------------------------------------------------------

INIT = {"the defaults": "value_coef 0.5, lr 3e-4 (defaults)", "lower learning rate": "value_coef 0.5, lr 1e-4",
        "the authors' code's value weight": "value_coef 0.001 (authors' code), lr 3e-4"}
SHIPPED = "value_coef 0.001, the shipped run (53 generations)"


def _init_runs() -> dict[str, pd.DataFrame]:
    frame = pd.read_parquet(EXPERIMENTS / "stage2" / "stage2_init.parquet")
    return {run: g.sort_values("update").set_index("update") for run, g in frame.groupby("run")}


def test_the_value_weight_table_is_its_rows():
    runs = _init_runs()
    for label, run in INIT.items():
        rows = runs[run]
        success = rows.groupby("generation").success.first()
        cells = _row("stage2", label)
        assert cells[2] == f"{success[0]:.2f}", label
        assert cells[3].startswith(f"{success[1]:.2f}"), label
        assert cells[4].startswith(f"{rows.entropy[0]:.2f} -> {rows.entropy[27]:.2f}"), label
    defaults = runs[INIT["the defaults"]]
    later = defaults.groupby("generation").success.first()[2:]
    assert f"then {later.min():.2f}-{later.max():.2f} for {len(later)} more generations" in _row("stage2",
                                                                                               "the defaults")[3]
    assert f"({defaults.entropy[26]:.2f} at update 26)" in _row("stage2", "the defaults")[4]
    lower = runs[INIT["lower learning rate"]]
    assert f"down to {lower.entropy[51]:.2f} at update 51" in _row("stage2", "lower learning rate")[4]
    code = runs[INIT["the authors' code's value weight"]]
    one = code[code.generation == 1].entropy
    assert f"{one.min():.2f}-{one.max():.2f} in generation 1" in _row("stage2", "the authors' code's value weight")[4]

    page = _page("stage2")
    gen1 = defaults[defaults.generation == 1]
    assert (f"fell from {defaults.return_mean[0]:.2f} at update 0 to {defaults.return_mean[27]:.1f} at update 27 "
            f"(scaled rewards; {defaults.return_mean.min():.1f} at worst, in generation 1)") in page
    assert defaults.return_mean.idxmin() in set(gen1.index)
    assert (f"rose from {defaults.value_loss[0]:.1f} to {defaults.value_loss[27]:.1f} "
            f"({gen1.value_loss.min():.0f}-{gen1.value_loss.max():.0f} in generation 1)") in page


def test_the_shipped_first_sitting_is_its_rows():
    rows = _init_runs()[SHIPPED]
    success = rows.groupby("generation").success.first()
    later = success[success.index >= 16]
    page = _page("stage2")
    assert len(success) == 53 and success.index.max() == 52
    assert (f"rose from {success[0]:.2f} in generation 0 to {later.min():.2f}-{later.max():.2f} in every generation "
            f"from 16 on ({success[52]:.2f} in generation 52)") in page
    after, first = rows[rows.generation >= 1].entropy, rows[rows.generation == 0].entropy
    assert (f"between {after.min():.2f} and {after.max():.2f} from generation 1 on "
            f"({first.min():.2f}-{first.max():.2f} in generation 0)") in page


def _second_sitting() -> pd.DataFrame:
    frame = pd.read_parquet(EXPERIMENTS / "stage2" / "stage2_runs.parquet")
    rows = frame[frame.run == "mapper-s2-from-2663c83c"].sort_values("generation")
    return rows.assign(stage2_generation=rows.generation + rows.start_generation)


def test_the_second_sitting_blocks_are_its_rows():
    rows = _second_sitting()
    first = _init_runs()[SHIPPED].groupby("generation").success.first()
    assert int(rows.start_generation.iloc[0]) == 53 == len(first)
    cells = _row("stage2", "mapper [pick]")
    header = _row("stage2", "generations")
    assert header[0] == "50-52" and cells[0] == f"{first[50:].mean():.3f} (first sitting)"
    for label, value in zip(header[1:], cells[1:], strict=True):
        low, high = (int(x) for x in label.split("-"))
        block = rows[rows.stage2_generation.between(low, high)]
        assert value == f"{block.success.mean():.3f}", label
    assert rows.stage2_generation.max() == int(header[-1].split("-")[1])
    page = _page("stage2")
    head, tail = rows.head(10), rows.tail(10)
    assert (f"mean return rising from {head.ret.mean():.1f} to {tail.ret.mean():.1f} and the collision rate falling "
            f"from {head.collision_rate.mean():.3f} to {tail.collision_rate.mean():.3f} (its first and last 10 "
            "generations)") in page
    assert f"It ran {len(rows)} generations ({rows.agent_steps.max() / 1e6:.2f} M agent-steps)" in page


def test_the_ablations_stage2_table_is_its_rows():
    stage2 = _script("stage2")
    frame = stage2._earlier_columns(pd.read_parquet(stage2.COMPACT))
    curves = pd.concat([stage2.mapper_curve(), frame], ignore_index=True).fillna({"start_generation": 0})
    blocks = stage2.blocks(curves).set_index("generations")
    columns = ["mapper", "mapper-no-traj", "mapper-no-guid", "primal-star"]
    for label in ("0-9", "10-19", "20-29", "30-39", "40-49"):
        cells = _row("stage2", label)
        assert cells[:4] == [f"{blocks.loc[label, c]:.3f}" for c in columns], label
    # mapper's column is its first sitting (the 80-minute run): its 50-52, then PRIMAL*'s 50-79
    first = stage2.mapper_curve().set_index("generation").success
    cells = _row("stage2", "50-79")
    assert cells[0] == f"{first[50:].mean():.3f} (50-52)"
    assert cells[3] == " / ".join(f"{blocks.loc[b, 'primal-star']:.3f}" for b in ("50-59", "60-69", "70-79"))
    budget = _row("stage2", "budget")
    for cell, run in zip(budget[1:], ("mapper-no-traj-s2", "mapper-no-guid-s2", "primal-star-s2"), strict=True):
        rows = frame[frame.run == run]
        assert cell == (f"{len(rows)} gen., {rows.agent_steps.max() / 1e6:.2f} M, "
                        f"{rows.wall_time_s.max() / 60:.0f} min"), run
    assert budget[0].startswith(f"{len(first)} gen.")
    exported = _row("stage2", "exported")
    for cell, run in zip(exported[1:3], ("mapper-no-traj-s2", "mapper-no-guid-s2"), strict=True):
        assert cell.startswith(f"generation {frame[frame.run == run].generation.max()},"), run

    page = _page("stage2")
    primal = frame[frame.run == "primal-star-s2"].sort_values("generation")
    g0, last = primal.iloc[0], primal.iloc[-1]
    assert (f"Over the {len(primal)} generations (0 -> {last.generation}) the return rose from {g0.ret:.1f} to "
            f"{last.ret:.1f} and the collision rate fell from {g0.collision_rate:.3f} to {last.collision_rate:.3f} "
            f"while success fell {g0.success:.3f} -> {last.success:.3f}") in page
    retry = frame[frame.run == "primal-star-s2-cc"].sort_values("generation")
    assert _row("stage2", "success") == [f"{v:.3f}" for v in retry.success]
    assert _row("stage2", "return") == [f"{v:.1f}" for v in retry.ret]
    assert _row("stage2", "generation") == [str(g) for g in retry.generation]


def test_the_equal_budget_commands_close_the_gap_in_agent_steps():
    """The MORE_STEPS of each more-<policy> sitting is mapper's stage-2 agent-steps less the policy's, and the
    rates the page gives for them are the rows' (agent-steps per minute of the 15-minute sittings)."""
    from mapper_pbt.learning import policies

    frame = pd.read_parquet(EXPERIMENTS / "stage2" / "stage2_runs.parquet")
    steps = frame.groupby("run").agent_steps.max()
    manifest = json.loads((ROOT / "policies" / "mapper" / "manifest.json").read_text())
    sittings = [e["agent_steps"] for e in policies.lineage(manifest) if e["agent_steps"]]
    total = sum(sittings)
    page = _page("stage2")
    assert f"`mapper`'s stage 2 is now {total:,} agent-steps over its two sittings" in page
    assert (f"against {steps['mapper-no-traj-s2']:,} for w/o traj and {steps['mapper-no-guid-s2']:,} for "
            "w/o guid") in page
    for run, more in (("mapper-no-traj-s2", "more-no-traj"), ("mapper-no-guid-s2", "more-no-guid"),
                      ("primal-star-s2", "more-primal-star")):
        assert f"MORE_STEPS={total - steps[run]} bash docs/experiments/paper_policies/run.sh /work/runs/paper {more}" \
            in page
    minutes = frame.groupby("run").wall_time_s.max() / 60
    rate = {run: steps[run] / minutes[run] for run in ("mapper-no-traj-s2", "mapper-no-guid-s2")}
    assert (f"(about {(total - steps['mapper-no-traj-s2']) / rate['mapper-no-traj-s2']:.0f} and "
            f"{(total - steps['mapper-no-guid-s2']) / rate['mapper-no-guid-s2']:.0f} minutes at the ablations' "
            f"{rate['mapper-no-traj-s2'] / 1e3:.0f} k and {rate['mapper-no-guid-s2'] / 1e3:.0f} k agent-steps") in page
    primal = steps["primal-star-s2"] / minutes["primal-star-s2"]
    assert f"at its {primal / 1e3:.0f} k agent-steps per minute" in page
    assert f"(about {(total - steps['primal-star-s2']) / primal / 60:.1f} hours" in page


# --- drawn layouts -----------------------------------------------------------------------------------------------

def _general():
    general = _script("general")
    return general, pd.read_parquet(general.COMPACT)


def _block_lines(frame) -> dict[str, str]:
    """blocks_markdown's rows keyed by their generations cell."""
    return {line.split("|")[1].strip(): line for line in frame}


def test_the_drawn_layout_block_tables_are_the_scripts_blocks():
    general, table = _general()
    text = (EXPERIMENTS / "general" / "README.md").read_text()
    lines = {line.strip() for line in text.splitlines()}
    for run, quoted in (("g1-cm-s0", ["0-12", "52-64", "104-116", "169-181"]),
                        ("general-cm-s0", ["0-12", "13-25", "26-38", "39-51", "52-64", "65-77"])):
        rows = _block_lines(general.blocks_markdown(general.blocks(table, run)))
        for label in quoted:
            assert rows[label] in lines, (run, rows[label])


def test_the_drawn_layout_prose_is_its_rows():
    general, table = _general()
    page = _page("general")
    g1 = table[table.run == "g1-cm-s0"].drop_duplicates("generation")
    assert f"{g1.agent_steps.max() / 1e6:.2f} M agent-steps of updates, {len(g1)} generations" in page
    by25 = general.blocks(table, "g1-cm-s0", size=25)
    first, last = by25.iloc[0], by25.iloc[-1]
    assert (f"the return rose from {first.ret:.1f} to {last.ret:.1f}; success fell from {first['all']:.2f} to "
            f"{last['all']:.2f} and the entropy from {first.entropy:.2f} to {last.entropy:.2f}") in page

    cmc = table[table.run == "general-cmc-s0"].drop_duplicates("generation")
    cm = general.blocks(table, "general-cm-s0")
    cmc_blocks = general.blocks(table, "general-cmc-s0")
    assert f"success held at {cmc_blocks['all'].min():.2f}-{cmc_blocks['all'].max():.2f}" in page
    assert f"falling to {cm['all'].iloc[1]:.2f} by the same point (and to {cm['all'].iloc[-1]:.2f} by" in page
    assert (f"the blocks are within the spread of single generations ({cmc.success_all.min():.2f}-"
            f"{cmc.success_all.max():.2f})") in page
    assert f"after {len(cmc)} complete generations" in page
    assert f"({cmc.agent_steps.max() / 1e6:.2f} M agent-steps of updates)" in page or \
        f"{cmc.agent_steps.max() / 1e6:.2f} M agent-steps of updates" in page


def test_the_drawn_layout_pages_table1_and_generated_figures_are_the_packed_rows():
    page = _page("general")
    t1, gen, fig4 = packed_success("table1"), packed_success("generated"), packed_success("goal_range")
    order = ["20x20_a15_d10", "20x20_a35_d30", "20x20_a45_d30", "60x65hard_a70_d100", "60x65easy_a70_d100",
             "60x65hard_a130_d140", "60x65easy_a130_d140", "120x130_a150_d40"]
    for method in ("mapper-general", "mapper"):
        quoted = " / ".join(f"{t1.loc[s, method] + 1e-9:.3f}" for s in order)
        assert quoted in page, (method, quoted)
    general_fig4 = fig4["mapper-general"] + 1e-9  # as the report rounds: a mean of 0.6950 reads 0.695
    assert f"flat at {general_fig4.min():.3f}-{general_fig4.max():.3f}" in page
    mapper_fig4 = fig4["mapper"].sort_index() + 1e-9
    assert (f"falls from {mapper_fig4.iloc[0]:.3f} to {mapper_fig4.iloc[1:].min():.3f}-{mapper_fig4.iloc[1:].max():.3f}"
            in page)
    names = {"warehouse 41x57, 30 agents, 20 dynamic": "warehouse41x57_a30_d20",
             "warehouse 25x33, 15 / 10": "warehouse25x33_a15_d10", "warehouse 61x81, 60 / 40": "warehouse61x81_a60_d40",
             "random 37x29, 20 / 15": "random37x29_a20_d15", "random 50x50, 40 / 30": "random50x50_a40_d30",
             "rooms 31x31, 15 / 10": "rooms31x31_a15_d10", "rooms 49x49, 30 / 20": "rooms49x49_a30_d20",
             "maze 41x41, 20 / 10": "maze41x41_a20_d10"}
    header = _row("general", "setting")
    assert header[:3] == ["LRA*", "MAPPER [pick]", "MAPPER-general"]
    for label, setting in names.items():
        assert _row("general", label)[:3] == [f"{gen.loc[setting, m] + 1e-9:.3f}"
                                              for m in ("lra_star", "mapper", "mapper-general")], label


# --- Fig. 3 ------------------------------------------------------------------------------------------------------

FIG3 = {"MAPPER (fp32, Skylake)": "shared-evo", "MAPPER (bf16, Zen 4)": "shared-evo-bf16",
        "MAPPER w/o traj": "no-traj", "MAPPER w/o guid": "no-guid", "PRIMAL*": "primal-star"}


def _fig3_arms() -> dict[str, pd.DataFrame]:
    recipe = _script("recipe")
    table = recipe.summary_table(pd.read_parquet(recipe.COMPACT).query("status == 'completed'"))
    return {label: table[table.variant == arm].sort_values("seed") for label, arm in FIG3.items()}


def test_the_fig3_table_is_the_recipe_rows():
    for label, rows in _fig3_arms().items():
        assert list(rows.seed) == [0, 1, 2], label
        cells = _row("fig3", label)
        final = " / ".join(f"{v:.3f}" for v in rows.final_success)
        assert re.fullmatch(re.escape(final) + r" \((mean )?" + re.escape(f"{rows.final_success.mean():.3f}") + r"\)",
                            cells[0]), (label, cells[0])
        at1 = " / ".join(f"{v:.3f}" for v in rows["success_at_1.0M"])
        assert cells[1] == f"{at1} ({rows['success_at_1.0M'].mean():.3f})", (label, cells[1])
        to = " / ".join("-" if pd.isna(v) else f"{v / 1e6:.2f}" for v in rows["agent_steps_to_0.9"])
        assert cells[2] == f"{to} M", (label, cells[2])


def test_the_fig3_claims_are_the_recipe_rows():
    arms, page = _fig3_arms(), _page("fig3")
    means = {label: rows.final_success.mean() for label, rows in arms.items()}
    at1 = {label: rows["success_at_1.0M"].mean() for label, rows in arms.items()}
    spread = {label: rows["success_at_1.0M"].max() - rows["success_at_1.0M"].min() for label, rows in arms.items()}
    others = [k for k in arms if k != "PRIMAL*"]
    # "PRIMAL* is lowest on average", at 1.0 M and at the end, below each arm's mean at both points
    assert at1["PRIMAL*"] < min(at1[k] for k in others) and means["PRIMAL*"] < min(means[k] for k in others)
    assert (f"(0.435 against {min(at1[k] for k in others):.2f}-{max(at1[k] for k in others):.2f}) and at the end "
            f"({means['PRIMAL*']:.3f} against {min(means[k] for k in others):.2f}-{max(means[k] for k in others):.2f})"
            ) in page
    # w/o guid: the highest mean at 1.0 M and the narrowest band there, but not the fastest in every seed
    guid, mapper, traj = arms["MAPPER w/o guid"], arms["MAPPER (fp32, Skylake)"], arms["MAPPER w/o traj"]
    assert max(at1, key=at1.get) == "MAPPER w/o guid" and min(spread, key=spread.get) == "MAPPER w/o guid"
    s1 = {name: rows.set_index("seed")["success_at_1.0M"][1] for name, rows in
          (("guid", guid), ("mapper", mapper), ("traj", traj))}
    assert s1["guid"] < s1["mapper"] and s1["guid"] < s1["traj"]
    assert (f"its seed 1 ({s1['guid']:.3f} at 1.0 M) is behind MAPPER's seed 1 ({s1['mapper']:.3f}) and w/o traj's "
            f"seed 1 ({s1['traj']:.3f})") in page
    # the widest spread at 1.0 M is MAPPER fp32's
    assert max(spread, key=spread.get) == "MAPPER (fp32, Skylake)"

    def band(label):
        values = arms[label]["success_at_1.0M"]
        return f"{values.min():.2f}-{values.max():.2f}"

    assert (f"MAPPER fp32 has the widest spread at 1.0 M ({band('MAPPER (fp32, Skylake)')}; w/o traj "
            f"{band('MAPPER w/o traj')}, MAPPER bf16 {band('MAPPER (bf16, Zen 4)')})") in page
    assert sorted(spread, key=spread.get)[-2:] == ["MAPPER w/o traj", "MAPPER (fp32, Skylake)"]
    # MAPPER fp32's final mean is below every ablation seed
    ablation_seeds = pd.concat([traj.final_success, guid.final_success])
    assert means["MAPPER (fp32, Skylake)"] < ablation_seeds.min()
    assert (f"At the end MAPPER fp32's mean ({means['MAPPER (fp32, Skylake)']:.3f}) is below every ablation seed "
            f"(w/o traj {traj.final_success.min():.3f}-{traj.final_success.max():.3f}, w/o guid "
            f"{guid.final_success.min():.3f}-{guid.final_success.max():.3f})") in page


# --- the README's figures of the shipped mapper and mapper-general ----------------------------------------------

def test_the_readme_figures_of_mapper_are_the_packed_rows():
    readme = " ".join((ROOT / "README.md").read_text().split())
    t1, gen, fig4 = packed_success("table1"), packed_success("generated"), packed_success("goal_range")
    rows = pd.read_parquet(ROOT / "docs" / "results" / "table1" / "eval")
    greedy = rows[rows.acting == "greedy"].pivot_table(index="setting", columns="method", values="success_rate")
    hard = ["60x65hard_a70_d100", "60x65hard_a130_d140"]
    easy = [s for s in t1.index if s not in hard]
    mapper = t1["mapper"] + 1e-9
    assert (f"sampled: {mapper[easy].min():.2f}-{mapper[easy].max():.2f} on six of the eight settings, "
            f"{mapper[hard[0]]:.2f} and {mapper[hard[1]]:.2f} on the hard 60x65 map, where LRA* reaches "
            f"{t1.loc[hard[0], 'lra_star']:.2f} and {t1.loc[hard[1], 'lra_star']:.2f}") in readme
    g = greedy["mapper"] + 1e-9
    assert f"greedy, {g[easy].min():.2f}-{g[easy].max():.2f} and {g[hard[0]]:.2f} / {g[hard[1]]:.2f}" in readme
    others = greedy[["mapper-no-traj", "mapper-no-guid", "primal-star"]].max(axis=1)
    assert (greedy["mapper"] > others).all()  # "still above both ablations and PRIMAL* greedy on every row"
    sweep = fig4["mapper"].sort_index() + 1e-9
    assert (f"goal-range sweep {sweep.iloc[0]:.2f} at range 5 -> {sweep.iloc[1:].min():.2f}-"
            f"{sweep.iloc[1:].max():.2f} [pick]") in readme

    warehouse = gen.loc["warehouse41x57_a30_d20"] + 1e-9
    assert (f"obstacles {warehouse['mapper-general']:.3f} [pick] against LRA*'s {warehouse['lra_star']:.3f} and "
            f"`mapper`'s {warehouse['mapper']:.3f} [pick]") in readme
    eval_rows = pd.read_parquet(ROOT / "docs" / "results" / "generated" / "eval")
    eval_rows = eval_rows[eval_rows.setting == "warehouse41x57_a30_d20"]
    static = (eval_rows.collisions_static / eval_rows.num_agents).groupby(eval_rows.method).mean()
    assert static["mapper-general"] == 0 and f"(`mapper`: {static['mapper']:.1f} per agent per episode)" in readme
    general = t1["mapper-general"] + 1e-9
    assert (general >= t1["mapper"] - 1e-9).all()
    assert (f"0.73-1.00 against {mapper.min():.2f}-{mapper.max():.2f}; {general[hard[0]]:.2f} / "
            f"{general[hard[1]]:.2f} against {mapper[hard[0]]:.2f} / {mapper[hard[1]]:.2f} on the hard 60x65 map"
            ) in readme
    assert f"{general.min():.2f}-{general.max():.2f}" == "0.73-1.00"


def test_every_packed_learned_row_is_of_the_shipped_weights():
    """The packed rows of a learned method carry the digest of the weights shipped under its name today (issue 25:
    the `generated` rows of `mapper` were once of older weights, with no digest)."""
    import torch

    from mapper_pbt.learning.policy_io import weights_digest

    shipped = {}
    for suite in ("table1", "generated", "goal_range"):
        rows = pd.read_parquet(ROOT / "docs" / "results" / suite / "eval")
        for method, digests in rows[rows.method != "lra_star"].groupby("method").weights_digest:
            if method not in shipped:
                weights = torch.load(ROOT / "policies" / method / "weights.pt", weights_only=True)
                shipped[method] = weights_digest(weights)
            assert set(digests) == {shipped[method]}, (suite, method)


PICKED = re.compile(r"^(MAPPER|mapper)(-general)?( |$)")


def test_every_results_table_column_of_mapper_is_marked_as_resting_on_the_seed_pick():
    """docs/results/README.md: a table's column or row of `mapper` or `mapper-general` (whose weights are `mapper`'s
    first sitting) says [pick] (docs/deviations.md, Procedure); the paper's own MAPPER column does not."""
    text = (ROOT / "docs" / "results" / "README.md").read_text()
    unmarked = []
    for line in text.splitlines():
        if not line.startswith("|"):
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        header = cells[0] in ("setting", "goal range")
        for cell in (cells[1:] if header else cells[:1]):
            if PICKED.match(cell) and "w/o" not in cell and "[pick]" not in cell:
                unmarked.append(cell)
    assert unmarked == []


def test_the_policies_page_stage2_figures_are_the_rows():
    """policies/README.md, the ablations' and PRIMAL*'s table: generations, agent-steps, minutes and the training
    success of the first and last 10 generations of each stage 2, from stage2_runs.parquet."""
    frame = pd.read_parquet(EXPERIMENTS / "stage2" / "stage2_runs.parquet")
    text = (ROOT / "policies" / "README.md").read_text()
    cells = {}
    for line in text.splitlines():
        parts = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("| `") and len(parts) == 4:
            cells[parts[0].strip("`")] = parts[2]
    for policy, run, steps in (("mapper-no-traj", "mapper-no-traj-s2", "3.48 M agent-steps"),
                               ("mapper-no-guid", "mapper-no-guid-s2", "3.40 M"),
                               ("primal-star", "primal-star-s2", "1.53 M")):
        rows = frame[frame.run == run].sort_values("generation")
        assert f"{len(rows)} generations, {rows.agent_steps.max() / 1e6:.2f} M" in cells[policy] or \
            f"{len(rows)} generations, {steps}" in cells[policy]
        assert steps.startswith(f"{rows.agent_steps.max() / 1e6:.2f} M")
        assert f"{rows.wall_time_s.max() / 60:.0f} min" in cells[policy]
        assert f"{rows.success.head(10).mean():.2f} -> {rows.success.tail(10).mean():.2f}" in cells[policy], policy


def test_the_first_fine_tunes_per_generation_table_is_its_rows():
    """docs/experiments/general/README.md, 2026-12-15: success per complete generation and map family, and entropy,
    of general-s0 (lr 3e-4) and general-lr1e-4-s0, as general.parquet has them."""
    _, table = _general()
    text = (EXPERIMENTS / "general" / "README.md").read_text()
    start = text.index("| run | gen | all | 32_32 | warehouse | random | rooms | entropy |")
    lines = text[start:].split("\n\n", 1)[0].splitlines()[2:]
    quoted, run = [], None
    for line in lines:
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        run = {"lr 3e-4": "general-s0", "lr 1e-4": "general-lr1e-4-s0"}.get(cells[0], run)
        quoted.append((run, int(cells[1]), cells[2:]))
    expected = []
    for run in ("general-s0", "general-lr1e-4-s0"):
        own = table[table.run == run]
        success = own.pivot_table(index="generation", columns="family", values="success")
        overall = own.drop_duplicates("generation").set_index("generation")
        for g in sorted(overall.index):
            values = [overall.success_all[g], success.loc[g, "32_32"], success.loc[g, "generate:warehouse"],
                      success.loc[g, "generate:random"], success.loc[g, "generate:rooms"]]
            expected.append((run, g, values + [overall.entropy[g]]))
    assert [(r, g) for r, g, _ in quoted] == [(r, g) for r, g, _ in expected]
    for (run, g, cells), (_, _, values) in zip(quoted, expected, strict=True):
        # to the quoted decimals (a mean on the half, 0.7125, reads either way)
        for cell, value in zip(cells, values, strict=True):
            digits = len(cell.split(".")[1])
            assert abs(float(cell) - value) <= 0.5 * 10 ** -digits + 1e-9, (run, g, cell, value)


def test_the_stage2_figures_k_is_the_rows_episodes_per_generation():
    """stage2_runs.png's axis names K (episodes per member per generation; issue 25 found a K = 10 there once): each
    run's rows hold K episodes per member per generation, plus those finishing in the same rollout as the K-th."""
    source = (EXPERIMENTS / "stage2" / "analysis.py").read_text()
    label = re.search(r'set_xlabel\("stage-2 generation \(K = (\d+) episodes per member; mapper-code, the code\'s '
                      r'recipe: K = (\d+)\)"\)', source)
    assert label, "the axis label names K for the paper's presets and for mapper-code"
    paper_k, code_k = int(label[1]), int(label[2])
    frame = pd.read_parquet(EXPERIMENTS / "stage2" / "stage2_runs.parquet")
    members = {"primal-star": 1}  # A3C: one network; every other stage 2 ran 4 members
    for (policy, run), rows in frame.groupby(["policy", "run"]):
        k = code_k if policy == "mapper-code" else paper_k
        per_member = rows.episodes / members.get(policy.split(" ")[0], 4)
        assert (per_member >= k).all() and (per_member < 1.25 * k).all(), (run, per_member.min(), per_member.max())


def test_the_drawn_layout_answer_is_its_rows():
    """docs/experiments/general/README.md, 'The answer so far': each figure, from general.parquet and the recipe
    experiment's stage-1 rows."""
    general, table = _general()
    page = _page("general")
    by25 = general.blocks(table, "g1-cm-s0", size=25)
    cm, cmc = general.blocks(table, "general-cm-s0"), general.blocks(table, "general-cmc-s0")
    recipe = _script("recipe")
    stage1 = recipe.summary_table(pd.read_parquet(recipe.COMPACT).query("status == 'completed'"))
    paper = stage1[stage1.variant.isin(["shared-evo", "shared-evo-bf16"])].final_success
    assert len(paper) == 6
    cm_steps = table[table.run == "general-cm-s0"].agent_steps.max()
    cmc_steps = table[table.run == "general-cmc-s0"].agent_steps.max()
    assert (f"drawn layouts from scratch collapsed ({by25['all'].iloc[0]:.2f} -> {by25['all'].iloc[-1]:.2f}), while "
            f"the paper's 20_20 ended at {paper.min():.2f}-{paper.max():.2f} in all six seeds") in page
    assert (f"it got worse ({cm['all'].iloc[0]:.2f} -> {cm['all'].iloc[-1]:.2f} in {cm_steps / 1e6:.1f} M "
            f"agent-steps)") in page
    assert (f"it held ({cmc['all'].iloc[0]:.2f} -> {cmc['all'].iloc[1:].min():.2f}-{cmc['all'].max():.2f} in "
            f"{cmc_steps / 1e6:.2f} M)") in page
