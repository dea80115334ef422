"""docs/results.md is redrawn by one command (`make results`) from the compact eval rows committed in
docs/results/: run here as the Makefile runs it, with paths relative to the repository root."""

from __future__ import annotations

import os
from pathlib import Path

import pandas as pd
import pytest

from mapper_pbt import report, results

ROOT = Path(__file__).resolve().parents[2]
PACKED = ROOT / "docs" / "results"


def test_the_committed_results_hold_table1_rows_of_the_shipped_policy_and_lra_star():
    rows = results.read(PACKED / "table1", "eval")
    assert {"lra_star", "mapper"} <= set(rows.method)
    assert set(rows[rows.method == "mapper"].acting) == {"sampled", "greedy"}
    assert (rows.status == "ok").all()


@pytest.mark.notebook
def test_make_results_with_relative_paths_draws_table1(tmp_path, monkeypatch):
    """The notebooks run in their own working directory: a relative docs/results must still reach them
    (it did not: the table notebook found no rows and drew nothing)."""
    monkeypatch.chdir(ROOT)
    out = tmp_path / "out"
    _, jobs = report.make_report(os.path.relpath(PACKED, ROOT), out, markdown=tmp_path / "results.md", quiet=True)
    assert [j.status for j in jobs] == ["ok"] * len(jobs)
    assert (out / "table1.png").is_file() and (out / "table1_details.csv").is_file()
    assert "table1.png" in (tmp_path / "results.md").read_text()


def _tables(section: str) -> list[list[list[str]]]:
    """The markdown tables of ``section``: each a list of rows of cells (header first, the rule left out)."""
    tables, current = [], []
    for line in [*section.splitlines(), ""]:
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if not set("".join(cells)) <= set("- "):
                current.append(cells)
        elif current:
            tables.append(current)
            current = []
    return tables


def _section(heading: str) -> str:
    """docs/results/README.md from ``heading`` to the next section."""
    page = (PACKED / "README.md").read_text()
    start = page.index(heading)
    end = page.find("\n## ", start + 1)
    return page[start:end if end > 0 else None]


def _checked_means(section: str, columns: dict, policy: str) -> dict:
    """Every cell of the section's Table I, generated and Fig. 4 tables recomputed from the packed rows (each
    column ``columns[name]`` = (method, acting); a '<policy> - LRA*' column is the difference of the two means);
    returns the means by (suite, setting, column)."""
    suites = ("table1", "generated", "goal_range")
    tables = _tables(section)
    assert len(tables) == len(suites)
    means = {}
    for suite, table in zip(suites, tables, strict=True):
        rows = results.read(PACKED / suite, "eval")
        assert (rows.status == "ok").all()
        settings = [row[0] for row in table[1:]]
        assert sorted(settings) == sorted(set(rows.setting)), suite  # every setting of the suite, once
        for cells in table[1:]:
            for name, text in zip(table[0][1:], cells[1:], strict=True):
                name = name.replace(" [pick]", "")  # the mark of a number resting on mapper's stage-1 seed pick
                if name == f"{policy} - LRA*":
                    expected = means[suite, cells[0], policy] - means[suite, cells[0], "LRA*"]
                    assert abs(float(text) - expected) <= 0.001 + 1e-9, (suite, cells[0], name)
                    continue
                method, acting = columns[name]
                mine = rows[(rows.setting == cells[0]) & (rows.method == method)
                            & ((rows.acting == acting) if acting else rows.acting.isna())]
                assert len(mine) == (100 if suite != "generated" else 50), (suite, cells[0], name)
                means[suite, cells[0], name] = float(mine.success_rate.mean())
                # (to the third decimal; a mean on the half rounds either way with the summation order)
                assert abs(float(text) - means[suite, cells[0], name]) <= 0.0005 + 1e-9, (suite, cells[0], name, text)
    return means


def test_the_mapper_code_section_says_what_the_packed_rows_say():
    """docs/results/README.md, the 2026-12-24 section: every cell of its three tables and the figures its prose
    quotes, recomputed from the packed rows."""
    section = _section("## `table1/`, `generated/` and `goal_range/` (2026-12-24)")
    columns = {"LRA*": ("lra_star", None), "mapper-code sampled": ("mapper-code", "sampled"),
               "mapper-code greedy": ("mapper-code", "greedy"), "mapper-code": ("mapper-code", "sampled"),
               "mapper-general sampled (variant)": ("mapper-general", "sampled"),
               "mapper-general (variant)": ("mapper-general", "sampled"), "mapper sampled": ("mapper", "sampled"),
               "mapper": ("mapper", "sampled")}
    means = _checked_means(section, columns, "mapper-code")
    hard = ["60x65hard_a70_d100", "60x65hard_a130_d140"]
    gaps = [means["table1", s, "LRA*"] - means["table1", s, "mapper-code sampled"] for s in hard]
    assert f"{gaps[0]:.3f} and {gaps[1]:.3f} below LRA*" in section
    rows = results.read(PACKED / "table1", "eval")
    code = rows[(rows.method == "mapper-code") & (rows.acting == "sampled") & rows.setting.isin(hard)]
    assert (code.collisions_static == 0).all() and not code.all_success.any()  # "0 static", "all-success 0"
    per_agent = code.groupby("setting", sort=False)[["collisions_agent", "collisions_dynamic"]].mean()
    per_agent = per_agent.div(code.groupby("setting", sort=False).num_agents.first(), axis=0).loc[hard]
    agent, dynamic = per_agent.collisions_agent.tolist(), per_agent.collisions_dynamic.tolist()
    assert f"{agent[0]:.1f} and {agent[1]:.1f} blocked moves into other agents per agent" in section
    assert f"{dynamic[0]:.1f} and {dynamic[1]:.1f} into dynamic obstacles" in section
    gen = {s: means["generated", s, "mapper-general (variant)"] - means["generated", s, "mapper-code"]
           for s in set(results.read(PACKED / "generated", "eval").setting)}
    assert f"(by {min(gen.values()):.3f}-{max(gen.values()):.3f})" in section


def test_every_packed_row_of_a_learned_policy_carries_its_weights_digest_and_one_per_method():
    """Issue 24: every eval row carries the weights' digest; a method's packed rows of a suite are of one set of
    weights (report --pack warns otherwise); a variant's rows say how it acted otherwise than trained."""
    for suite in ("table1", "generated", "goal_range"):
        rows = results.read(PACKED / suite, "eval")
        learned = rows[rows.method != "lra_star"]
        assert learned.weights_digest.notna().all(), (suite, sorted(set(learned[learned.weights_digest.isna()].method)))
        assert (learned.groupby("method").weights_digest.nunique() == 1).all(), suite
        general = rows[rows.method == "mapper-general"]
        assert len(general) and (general.acting_override == "guidance.mode=carrot, model.mask_blocked_moves=true").all()


def _hard_map_bumps(method: str) -> tuple[pd.DataFrame, pd.DataFrame]:
    """A policy's sampled Table I rows on the hard 60x65 map (70 then 130 agents) and, per setting, its blocked moves
    into other agents and into dynamic obstacles per agent per episode."""
    hard = ["60x65hard_a70_d100", "60x65hard_a130_d140"]
    rows = results.read(PACKED / "table1", "eval")
    mine = rows[(rows.method == method) & (rows.acting == "sampled") & rows.setting.isin(hard)]
    per_agent = mine.groupby("setting")[["collisions_agent", "collisions_dynamic"]].mean()
    return mine, per_agent.div(mine.groupby("setting").num_agents.first(), axis=0).loc[hard]


def test_the_mapper_doors_section_says_what_the_packed_rows_say():
    """docs/results/README.md, the 2026-12-25 section: every cell of its tables, its gaps to LRA* and the targets it
    says are met or missed, recomputed from the packed rows."""
    section = _section("## `table1/`, `generated/` and `goal_range/` (2026-12-25)")
    folded = " ".join(section.split())
    columns = {"LRA*": ("lra_star", None), "mapper-doors sampled": ("mapper-doors", "sampled"),
               "mapper-doors greedy": ("mapper-doors", "greedy"), "mapper-doors": ("mapper-doors", "sampled"),
               "mapper-code sampled": ("mapper-code", "sampled"), "mapper-code": ("mapper-code", "sampled"),
               "mapper-general (variant)": ("mapper-general", "sampled"),
               "mapper-general sampled (variant)": ("mapper-general", "sampled")}
    means = _checked_means(section, columns, "mapper-doors")
    t1 = {s: means["table1", s, "mapper-doors sampled"] for s in set(results.read(PACKED / "table1", "eval").setting)}
    below = sorted(s for s, v in t1.items() if v < 0.95)
    assert f"met on {8 - len(below)} of 8" in folded
    hard = ["60x65hard_a70_d100", "60x65hard_a130_d140"]
    gaps = [means["table1", s, "LRA*"] - means["table1", s, "mapper-doors sampled"] for s in hard]
    assert f"{gaps[0]:.3f} and {gaps[1]:.3f} below LRA*" in folded
    gen = {s: means["generated", s, "mapper-doors"] - means["generated", s, "LRA*"]
           for s in set(results.read(PACKED / "generated", "eval").setting)}
    within = [s for s, g in gen.items() if g >= -0.05]
    assert f"met on {len(within)} of 8" in folded
    missed = sorted(g for s, g in gen.items() if g < -0.05)
    assert f"by {-missed[-1]:.3f} and {-missed[0]:.3f}" in folded
    rows = results.read(PACKED / "generated", "eval")
    assert (rows[rows.method == "mapper-doors"].collisions_static == 0).all()  # "0 static-obstacle collisions"
    doors, per_agent = _hard_map_bumps("mapper-doors")
    assert (f"{per_agent.collisions_agent.iloc[0]:.1f} and {per_agent.collisions_agent.iloc[1]:.1f} blocked moves "
            "into other agents per agent") in folded
    assert f"all-success in {int(doors.groupby('setting').all_success.sum().loc[hard[0]])} of 100" in folded


def test_the_mapper_crowd_section_says_what_the_packed_rows_say():
    """docs/results/README.md, the sixth sitting's section: every cell of its tables, its gaps to LRA*, greedy against
    sampled and the targets it says are met or missed, recomputed from the packed rows."""
    section = _section("## `table1/`, `generated/` and `goal_range/` (2026-12-25, sixth sitting)")
    folded = " ".join(section.split())
    columns = {"LRA*": ("lra_star", None), "mapper-crowd sampled": ("mapper-crowd", "sampled"),
               "mapper-crowd greedy": ("mapper-crowd", "greedy"), "mapper-crowd": ("mapper-crowd", "sampled"),
               "mapper-doors sampled": ("mapper-doors", "sampled"), "mapper-doors": ("mapper-doors", "sampled"),
               "mapper-code sampled": ("mapper-code", "sampled")}
    means = _checked_means(section, columns, "mapper-crowd")
    settings = set(results.read(PACKED / "table1", "eval").setting)
    t1 = {s: means["table1", s, "mapper-crowd sampled"] for s in settings}
    doors = {s: means["table1", s, "mapper-doors sampled"] for s in settings}
    met = (sum(v >= 0.95 for v in t1.values()), sum(v >= 0.95 for v in doors.values()))
    assert f"met on {met[0]} of 8** (`mapper-doors` {met[1]})" in folded
    hard = ["60x65hard_a70_d100", "60x65hard_a130_d140"]
    for acting in ("sampled", "greedy"):
        gaps = [means["table1", s, "LRA*"] - means["table1", s, f"mapper-crowd {acting}"] for s in hard]
        assert f"{gaps[0]:.3f} and {gaps[1]:.3f} below" in folded, acting
    crowded = ["20x20_a35_d30", "20x20_a45_d30", *hard]
    lift = [means["table1", s, "mapper-crowd greedy"] - means["table1", s, "mapper-crowd sampled"] for s in crowded]
    assert f"{min(lift):.3f} to {max(lift):.3f} above the sampled rows there" in folded
    big = "120x130_a150_d40"
    assert (f"{means['table1', big, 'mapper-crowd sampled'] - means['table1', big, 'mapper-crowd greedy']:.3f} below "
            "on the 120x130 map") in folded
    crowd, per_agent = _hard_map_bumps("mapper-crowd")
    assert (f"{per_agent.collisions_agent.iloc[0]:.1f} and {per_agent.collisions_agent.iloc[1]:.1f} blocked moves "
            "into other agents per agent") in folded
    assert (f"{per_agent.collisions_dynamic.iloc[0]:.1f} and {per_agent.collisions_dynamic.iloc[1]:.1f} into dynamic "
            "obstacles") in folded
    assert (crowd.collisions_static == 0).all()
    wins = crowd.groupby("setting").all_success.sum().loc[hard].tolist()
    assert f"all-success in {wins[0]} of 100 episodes with 70 agents" in folded and wins[1] == 0
    gen = {s: means["generated", s, "mapper-crowd"] - means["generated", s, "LRA*"]
           for s in set(results.read(PACKED / "generated", "eval").setting)}
    gen_doors = {s: means["generated", s, "mapper-doors"] - means["generated", s, "LRA*"] for s in gen}
    assert (f"met on {sum(g >= -0.05 for g in gen.values())} of 8**, rooms included (`mapper-doors`: "
            f"{sum(g >= -0.05 for g in gen_doors.values())} of 8)") in folded
    worst = sorted(gen, key=gen.get)[:3]
    assert {s.split("x")[0].rstrip("0123456789") for s in worst} == {"rooms", "maze"}
    for s in worst:
        assert f"{-gen[s]:.3f}" in folded
    generated = results.read(PACKED / "generated", "eval")
    assert (generated[generated.method == "mapper-crowd"].collisions_static == 0).all()
    fig4 = [means["goal_range", s, "mapper-crowd"] for s in set(results.read(PACKED / "goal_range", "eval").setting)]
    assert f"{min(fig4):.3f}-{max(fig4):.3f} at every goal range" in folded
