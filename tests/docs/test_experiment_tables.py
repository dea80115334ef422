"""The experiments' compact tables (docs/experiments/<name>/*.py): runs compacted later join the rows already there
(a run directory measured on another machine, since removed, keeps its rows), a run compacted again replaces its
own, and the pages' figures are those of the committed rows."""

from __future__ import annotations

import json

import pandas as pd
import pytest
from pages import EXPERIMENTS, ROOT, script
from runs import synthetic_run

from mapper_pbt.analysis.experiment import precision


def _analysis(folder: str, name: str = "analysis"):
    """docs/experiments/<folder>/<name>.py, an experiment's script (not a package module), loaded as a module."""
    return script(folder, name)


def _experiments():
    return _analysis("recipe")


def test_compact_keeps_other_runs_rows_and_replaces_a_runs_own(tmp_path):
    experiments = _experiments()
    table = tmp_path / "out" / "recipe.parquet"
    first, second = tmp_path / "first", tmp_path / "second"
    synthetic_run(first / "shared-evo-s0", "shared-evo-s0", "jobs/stage1.yaml", generations=3)
    synthetic_run(second / "self-evo-s1", "self-evo-s1", "jobs/stage1.yaml", generations=2)

    experiments.compact(first, table)
    # A table written before the cpu and precision columns existed: its rows are the earlier machine's.
    old = pd.read_parquet(table).drop(columns=["cpu", "precision"])
    old.to_parquet(table, index=False)
    frame = experiments.compact(second, table)
    assert sorted(frame.groupby("run").generation.count().items()) == [("self-evo-s1", 2), ("shared-evo-s0", 3)]
    assert set(frame[frame.run == "shared-evo-s0"].cpu) == {experiments.EARLIER_CPU}
    assert set(frame[frame.run == "self-evo-s1"].cpu) == {"unknown"}  # synthetic runs record no machine
    # The earlier machine had no native bf16; a2c.bf16's default 'auto' on a machine not recorded is unknown.
    assert set(frame[frame.run == "shared-evo-s0"].precision) == {"fp32"}
    assert set(frame[frame.run == "self-evo-s1"].precision) == {"unknown"}

    # The same run, further along, compacted again: its rows are replaced, not doubled.
    synthetic_run(tmp_path / "again" / "self-evo-s1", "self-evo-s1", "jobs/stage1.yaml", generations=4)
    frame = experiments.compact(tmp_path / "again", table)
    assert sorted(frame.groupby("run").generation.count().items()) == [("self-evo-s1", 4), ("shared-evo-s0", 3)]
    assert pd.read_parquet(table).equals(frame)


@pytest.mark.parametrize(("asked", "native", "expected"), [
    (False, [True], "fp32"), (True, [True], "bf16"), ("auto", [True], "bf16"), ("auto", [False], "fp32"),
    (True, [False], "fp32"), (True, [None], "bf16"), ("auto", [None], "unknown"), ("auto", [True, False], "mixed")])
def test_precision_is_what_the_learner_ran_in(asked, native, expected):
    sessions = [{"machine": {"cpu_model": "x", "cpu_count": 2, **({} if n is None else {"bf16_native": n})}}
                for n in native]
    manifest = pd.DataFrame([{"config_json": json.dumps({"a2c": {"bf16": asked}}),
                              "budget_json": json.dumps({"sessions": sessions})}])
    assert precision(manifest) == expected


def test_the_drawn_layout_table_keeps_other_runs_rows_and_replaces_a_runs_own(tmp_path):
    general = _analysis("general")
    table = tmp_path / "general.parquet"
    synthetic_run(tmp_path / "a" / "general-s0", "general-s0", "jobs/stage1.yaml", generations=3)
    synthetic_run(tmp_path / "b" / "general-cm-s0", "general-cm-s0", "jobs/stage1.yaml", generations=2)
    general.compact(tmp_path / "a", compact_path=table)
    frame = general.compact(tmp_path / "b", compact_path=table)
    assert frame.drop_duplicates(["run", "generation"]).groupby("run").size().to_dict() == {
        "general-s0": 3, "general-cm-s0": 2}
    synthetic_run(tmp_path / "c" / "general-cm-s0", "general-cm-s0", "jobs/stage1.yaml", generations=4)
    frame = general.compact(tmp_path / "c", compact_path=table)
    assert frame.drop_duplicates(["run", "generation"]).groupby("run").size().to_dict() == {
        "general-s0": 3, "general-cm-s0": 4}


def test_the_drawn_layout_blocks_are_the_means_a_reader_would_compute():
    # An oracle by hand: two families, two generations in a block of two, one generation in the next block.
    general = _analysis("general")
    rows = [  # generation, family, success, ret, episodes, success_all, agent_steps, entropy
        (0, "32_32", 1.0, -10.0, 1, 0.5, 100, 1.0), (0, "generate:rooms", 0.0, -40.0, 3, 0.5, 100, 1.0),
        (1, "32_32", 0.8, -20.0, 2, 0.7, 250, 0.8), (1, "generate:rooms", 0.6, -30.0, 2, 0.7, 250, 0.8),
        (2, "32_32", 0.9, -5.0, 4, 0.9, 400, 0.5)]
    table = pd.DataFrame(rows, columns=["generation", "family", "success", "ret", "episodes", "success_all",
                                        "agent_steps", "entropy"]).assign(run="r")
    frame = general.blocks(table, "r", size=2)
    assert frame["first"].tolist() == [0, 2] and frame["last"].tolist() == [1, 2]
    assert frame.agent_steps.tolist() == [250, 400]
    assert frame["all"].tolist() == pytest.approx([0.6, 0.9])
    assert frame["32_32"].tolist() == pytest.approx([0.9, 0.9])
    assert frame["rooms"].iloc[0] == pytest.approx(0.3) and pd.isna(frame["rooms"].iloc[1])
    assert frame.ret.tolist() == pytest.approx([(-10 - 120 - 40 - 60) / 8, -5.0])  # a mean over episodes
    assert frame.entropy.tolist() == pytest.approx([0.9, 0.5])
    lines = general.blocks_markdown(frame)
    assert lines[0].startswith("| generations | agent-steps (end) | all | 32_32 | rooms |")
    assert lines[2] == "| 0-1 | 0.00 M | 0.600 | 0.900 | 0.300 | -28.8 | 0.90 |"
    assert lines[3].endswith("| 0.900 | - | -5.0 | 0.50 |")


def test_the_stage2_table_keeps_other_policies_rows_and_its_blocks_are_plain_means(tmp_path, capsys):
    stage2 = _analysis("stage2")
    table = tmp_path / "stage2_runs.parquet"
    synthetic_run(tmp_path / "a-s2", "a-s2", "jobs/stage2.yaml", generations=3)
    synthetic_run(tmp_path / "b-s2", "b-s2", "jobs/stage2.yaml", generations=12)
    stage2.compact({"mapper-no-traj": tmp_path / "a-s2"}, compact_path=table)
    frame = stage2.compact({"primal-star": tmp_path / "b-s2"}, compact_path=table)
    assert frame.groupby("policy").generation.count().to_dict() == {"mapper-no-traj": 3, "primal-star": 12}
    # The blocks: each policy's mean success over generations 0-9 and 10-11, as a reader would compute them.
    blocks = stage2.blocks(frame).set_index("generations")
    b = frame[frame.policy == "primal-star"]
    assert blocks.loc["0-9", "primal-star"] == b[b.generation < 10].success.mean()
    assert blocks.loc["10-19", "primal-star"] == b[b.generation >= 10].success.mean()
    assert pd.isna(blocks.loc["10-19", "mapper-no-traj"])
    # A second sitting of primal-star (a run --init-from the shipped primal-star, whose budget had 12
    # generations) adds its rows after the first's; a stage 2 from a stage-1 policy starts at 0.
    synthetic_run(tmp_path / "b-more", "b-more", "jobs/stage2.yaml", generations=4, seed=1,
                  init_from={"kind": "policy", "name": "primal-star", "budget": {"generations": 12}})
    frame = stage2.compact([("primal-star", tmp_path / "b-s2"), ("primal-star", tmp_path / "b-more")],
                           compact_path=table)  # both sittings in one call: neither hides the other
    starts = frame.groupby("run").start_generation.unique().map(list).to_dict()
    assert starts == {"a-s2": [0], "b-s2": [0], "b-more": [12]}
    more = frame[frame.run == "b-more"]
    assert stage2.blocks(frame).set_index("generations").loc["10-19", "primal-star"] == pd.concat(
        [b[b.generation >= 10].success, more.success]).mean()  # generations 10-11, then 12-15 of the next sitting
    assert stage2.start_generation(tmp_path / "b-more", "mapper") == 0  # another policy's weights: no sitting
    with pytest.raises(SystemExit):  # argparse: exit 2, the message on stderr
        stage2.main([str(tmp_path / "a-s2")])
    assert "'" + str(tmp_path / "a-s2") + "': expected RUN_DIR=POLICY" in capsys.readouterr().err


def test_the_code_recipe_page_says_what_its_rows_say():
    """docs/experiments/code_recipe/README.md's claims, checked against the committed compact rows (every completed
    seed of each arm), so that a new seed that contradicts one fails here until the page is corrected."""
    experiments = _experiments()
    table = experiments.summary_table(pd.read_parquet(experiments.COMPACT).query("status == 'completed'"))
    arms = {v: g for v, g in table.groupby("variant")}
    code, mask, paper = arms["code"], arms["code-mask"], arms["shared-evo"]
    page = (EXPERIMENTS / "code_recipe" / "README.md").read_text()
    prose = " ".join(page.split())

    def span(values, digits=3, scale=1.0):
        return f"{min(values) / scale:.{digits}f}-{max(values) / scale:.{digits}f}"

    assert len(code) == len(mask) == len(paper) == 3  # "3 seeds of each code arm and of the paper's recipe"
    assert (code.final_success >= 0.9).all()  # "the code's recipe learns stage 1 in every seed"
    assert "(final success " + ", ".join(f"{v:.3f}" for v in sorted(code.final_success)) + ")" in prose
    both = code.merge(mask, on="seed", suffixes=("_code", "_mask"))
    ratio = both["agent_steps_to_0.9_mask"] / both["agent_steps_to_0.9_code"]
    assert (f"reaches 0.9 in {span(mask['agent_steps_to_0.9'], 2, 1e6)} M agent-steps, against "
            f"{span(code['agent_steps_to_0.9'], 2, 1e6)} M without it** ({100 * ratio.min():.0f} to "
            f"{100 * ratio.max():.0f} % of the same seed's)") in prose
    assert f"ends higher ({span(mask.final_success)} against {span(code.final_success)})" in prose
    assert mask.final_success.min() > code.final_success.max()
    assert (mask.final_collisions_static == 0).all()  # "no static collision at all"
    assert f"without it {span(code.final_collisions_static, 1)} per episode" in prose
    # "it reaches 0.9 earlier than every seed of the paper's recipe" (a seed that never did counts as later)
    reached = paper["agent_steps_to_0.9"].dropna().sort_values()
    assert mask["agent_steps_to_0.9"].max() < reached.min()
    assert f"paper's recipe ({reached.iloc[0] / 1e6:.2f} M and {reached.iloc[1] / 1e6:.2f} M; its" in prose
    never = paper[paper["agent_steps_to_0.9"].isna()]
    assert len(never) == 1
    assert f"seed {int(never.seed.iloc[0])} never did, ending at {never.final_success.iloc[0]:.3f}" in prose
    assert (code.alerts == 0).all() and (mask.alerts == 0).all()  # "no reward-hacking alert fired"
    success, explored = arms["code-mask-success"].set_index("seed"), arms["code-mask-explore"].set_index("seed")
    assert sorted(success.index) == sorted(explored.index) == [0, 1]  # "seeds 0 and 1"
    rows = pd.read_parquet(experiments.COMPACT)
    s0, s1 = success.loc[0], success.loc[1]
    assert (f"0.9 at {s0['agent_steps_to_0.9'] / 1e6:.2f} M and {s1['agent_steps_to_0.9'] / 1e6:.2f} M agent-steps, "
            f"final success {s0.final_success:.3f} and {s1.final_success:.3f}, no alert") in prose
    assert success.alerts.sum() == 0
    assert (f"inside the masked recipe's range ({span(mask['agent_steps_to_0.9'], 2, 1e6)} M, "
            f"{span(mask.final_success)})") in prose
    assert mask["agent_steps_to_0.9"].min() <= success["agent_steps_to_0.9"].min()
    assert success["agent_steps_to_0.9"].max() <= mask["agent_steps_to_0.9"].max()
    assert mask.final_success.min() <= success.final_success.min() <= success.final_success.max() <= \
        mask.final_success.max()
    # the runs with the fix no longer tie every member: seed 1 is not the return-fitness run of its seed
    tied, plain = (rows[rows.run == run].ret.reset_index(drop=True) for run in ("code-mask-success-s1", "code-mask-s1"))
    assert not tied.equals(plain)
    e0, e1 = explored.loc[0], explored.loc[1]
    assert (f"seed 0 reached 0.9 at {e0['agent_steps_to_0.9'] / 1e6:.2f} M agent-steps, final success "
            f"{e0.final_success:.3f}, and the slow reward-hacking rule fired {int(e0.alerts)} times") in prose
    curve = rows[rows.run == "code-mask-explore-s1"].set_index("generation")
    peak = curve.loc[60:65]
    assert (f"rose to {peak.own_success.min():.2f}-{peak.own_success.max():.2f} over generations 60-65 "
            f"({peak.agent_steps.min() / 1e6:.2f}-{peak.agent_steps.max() / 1e6:.2f} M agent-steps), then fell to "
            f"{curve.own_success[66]:.3f} at generation 66 and 0.000 from 67 to the end, final success "
            f"{e1.final_success:.3f}") in prose
    assert curve.loc[:65].own_success.max() == peak.own_success.max() and (curve.loc[67:].own_success == 0).all()
    explored = e0  # the hyperparameter claims below are seed 0's
    # The explore arm's alerts and last generation's hyperparameters (explore.py's compact rows).
    alerts = pd.read_parquet(EXPERIMENTS / "code_recipe" / "explore_alerts.parquet").query(
        "run == 'code-mask-explore-s0'")
    assert len(alerts) == explored.alerts
    assert (f"(generations {alerts.generation.min()}-{alerts.generation.max()}, success down "
            f"{-alerts.success_change.max():.3f}-{-alerts.success_change.min():.3f} over the window)") in prose
    collapse = pd.read_parquet(EXPERIMENTS / "code_recipe" / "explore_alerts.parquet").query(
        "run == 'code-mask-explore-s1'")
    assert len(collapse) == e1.alerts == 1
    one = collapse.iloc[0]
    assert (f"fired once, at generation {one.generation} (success down {-one.success_change:.3f} over "
            f"{one.window} generations while the return rose {one.return_change:.3f})") in prose
    every = pd.read_parquet(EXPERIMENTS / "code_recipe" / "explore_hyperparameters.parquet")
    s1 = every[every.run == "code-mask-explore-s1"].set_index(["generation", "member_id"])
    assert f"learning rate to {s1.loc[(63, 1), 'hp_lr']:.1e} (3.6 times" in prose
    assert round(s1.loc[(63, 1), "hp_lr"] / 3e-4, 1) == 3.6
    assert (s1.xs(65, level="generation").source_member_id == 1).all()  # "the other three took its weights at 65"
    assert s1.xs(67, level="generation").fitness.nunique() == 1  # "the same return in every later generation"
    hp = pd.read_parquet(EXPERIMENTS / "code_recipe" / "explore_hyperparameters.parquet").query(
        "run == 'code-mask-explore-s0'")
    last, first = hp[hp.generation == hp.generation.max()], hp[hp.generation == 0]
    assert (first.hp_collision_agent == -0.25).all() and (first.hp_collision_dynamic == -0.25).all()
    agent, dynamic = last.hp_collision_agent, last.hp_collision_dynamic
    assert (f"penalties for agent collisions were {agent.min():.1f} to {agent.max():.1f} and for dynamic obstacles "
            f"{dynamic.min():.1f} to {dynamic.max():.1f} (the code's -0.25)") in prose
    assert (f"entropy weights {last.hp_entropy_coef.min():.4f}-{last.hp_entropy_coef.max():.1f} and learning rates "
            f"{last.hp_lr.min():.1e} to {last.hp_lr.max():.1e}") in prose


def test_the_fewer_networks_arm_is_quoted_from_its_rows():
    """code-mask-m2 (2 members for 4 agents) against code-mask (one network per agent), as the page quotes it."""
    experiments = _experiments()
    table = experiments.summary_table(pd.read_parquet(experiments.COMPACT).query("status == 'completed'"))
    m2, mask = (table[table.variant == v].sort_values("seed") for v in ("code-mask-m2", "code-mask"))
    prose = " ".join((EXPERIMENTS / "code_recipe" / "README.md").read_text().split())
    assert m2.seed.tolist() == [0, 1] and len(mask) == 3
    steps = m2["agent_steps_to_0.9"].astype(int).tolist()
    assert f"It reached 0.9 at {steps[0]:,} and {steps[1]:,} agent-steps" in prose
    reached = mask["agent_steps_to_0.9"].astype(int)
    assert f"(`code-mask`, one network per agent: {reached.min():,}-{reached.max():,})" in prose
    assert max(steps) < reached.min()  # "sooner per agent-step"
    finals = m2.final_success.tolist()
    assert (f"ended at {finals[0]:.3f} and {finals[1]:.3f} (`code-mask`: {mask.final_success.min():.3f}-"
            f"{mask.final_success.max():.3f})") in prose
    assert (m2.final_collisions_static == 0).all()


def test_the_code_recipe_probe_table_is_its_rows():
    """The probe table of docs/experiments/code_recipe/README.md: mapper-code's 4 episodes (code_probe.parquet) and the
    packed Table I rows of the same episodes."""
    from mapper_pbt import results

    probe = pd.read_parquet(EXPERIMENTS / "code_recipe" / "code_probe.parquet")
    packed = results.read(ROOT / "docs" / "results" / "table1", "eval")
    # The probe measured mapper-code mid-way (stage-2 generation 7); the packed mapper-code rows are of the
    # weights shipped since (another digest), so the probe's own rows stand for it here.
    assert set(probe.weights_digest).isdisjoint(set(packed[packed.method == "mapper-code"].weights_digest))
    packed = packed[(packed.episode < 4) & ((packed.acting == "sampled") | packed.acting.isna())
                    & (packed.method != "mapper-code")]
    expected = {("20x20_a45_d30", "mapper-code"): 0.961, ("60x65hard_a70_d100", "mapper-code"): 0.850,
                ("20x20_a45_d30", "mapper"): 0.911, ("60x65hard_a70_d100", "mapper"): 0.507,
                ("20x20_a45_d30", "mapper-general"): 0.933, ("60x65hard_a70_d100", "mapper-general"): 0.846,
                ("20x20_a45_d30", "lra_star"): 1.000, ("60x65hard_a70_d100", "lra_star"): 0.982}
    rows = pd.concat([probe, packed[packed.setting.isin(set(probe.setting))]])
    assert sorted(probe.episode.unique()) == [0, 1, 2, 3]
    for (setting, method), value in expected.items():
        got = rows[(rows.setting == setting) & (rows.method == method)].success_rate
        assert len(got) == 4 and round(float(got.mean()), 3) == value, (setting, method, got.tolist())
    assert (probe.collisions_static == 0).all()


def _passages():
    return _analysis("code_recipe", "passages")


def test_the_passage_table_has_each_runs_stages_and_its_summary_is_plain_means(tmp_path):
    """docs/experiments/code_recipe/passages.py: only curriculum runs (passages*, doors*) are compacted, each
    generation carries its stage, and a stage's summary row is the plain mean of its first and last 3 generations,
    in curriculum order."""
    passages = _passages()
    runs = tmp_path / "runs"
    synthetic_run(runs / "passages-s0", "passages-s0", "jobs/code_passages.yaml", generations=7)
    synthetic_run(runs / "code-s0", "code-s0", "jobs/code_stage1.yaml", generations=2)  # not a passage run
    frame = passages.compact(runs, tmp_path / "passages.parquet")
    assert set(frame.run) == {"passages-s0"} and frame.generation.tolist() == list(range(7))
    assert set(frame.stage) == {"stage1"}  # what the synthetic run's episodes say
    frame["stage"] = ["open"] * 2 + ["tight"] * 2 + ["doors"] * 3  # as a curriculum would have moved on
    frame["own_success"] = [0.1, 0.5, 0.2, 0.9, 0.3, 0.6, 0.8]  # synthetic runs write no own_success_rate
    table = passages.summary(frame)
    assert table.stage.tolist() == ["open", "doors", "tight"]
    doors = table[table.stage == "doors"].iloc[0]
    assert doors.generations == "4-6"
    assert doors.success_first3 == pytest.approx(frame.own_success[4:7].mean())
    tight = table[table.stage == "tight"].iloc[0]
    assert tight.return_last3 == pytest.approx(frame.ret[2:4].mean())
    assert tight.agent_steps_end == frame.agent_steps[3]
    layouts = pd.read_parquet(tmp_path / "passages_layouts.parquet")  # written beside it, by layout
    assert layouts.groupby("generation").episodes.sum().tolist() == frame.episodes.tolist()
    assert passages.layout("generate:rooms?height=20..40&door=1&seed=7") == "rooms door=1"
    assert passages.layout("generate:maze?height=21..41&corridor=2&loops=0.3&seed=7") == "maze corridor=2"
    assert passages.layout("32_32") == "32_32"


def test_the_second_curriculums_runs_are_compacted_beside_the_first(tmp_path):
    """passages-doors-s<seed> (jobs/code_doors.yaml through passages.sh with NAME=passages-doors), doors-la1-s<seed>
    and the crowd stage's crowd*-s<seed> land in the same compact rows as passages-s<seed>, told apart by run, and
    their stages sort after the first curriculum's; another experiment's run in the folder is left out."""
    passages = _passages()
    runs = tmp_path / "runs"
    synthetic_run(runs / "passages-s0", "passages-s0", "jobs/code_passages.yaml", generations=2)
    synthetic_run(runs / "passages-doors-s1", "passages-doors-s1", "jobs/code_doors.yaml", generations=3)
    synthetic_run(runs / "doors-la1-s0", "doors-la1-s0", "jobs/code_doors.yaml", generations=1)
    synthetic_run(runs / "crowd-occ-s1", "crowd-occ-s1", "jobs/code_crowd.yaml", generations=1)
    synthetic_run(runs / "code-s0", "code-s0", "jobs/code_stage1.yaml", generations=1)  # not a curriculum's run
    frame = passages.compact(runs, tmp_path / "passages.parquet")
    assert frame.groupby("run").generation.count().to_dict() == {"passages-doors-s1": 3, "passages-s0": 2,
                                                                 "doors-la1-s0": 1, "crowd-occ-s1": 1}
    assert passages.STAGES[-1] == "crowd"  # the crowd stage sorts after the doors curriculum's
    frame = frame[~frame.run.isin(["doors-la1-s0", "crowd-occ-s1"])].reset_index(drop=True)
    assert frame.groupby("run").seed.first().to_dict() == {"passages-doors-s1": 1, "passages-s0": 0}
    frame["stage"] = ["open", "doors", "wide-doors", "wide-doors", "one-cell-doors"]
    frame["own_success"] = 0.5
    table = passages.summary(frame)
    assert table[table.run == "passages-doors-s1"].stage.tolist() == ["wide-doors", "one-cell-doors"]


def test_the_second_doors_curriculums_figures_are_its_rows():
    """The second doors curriculum's section of docs/experiments/code_recipe/README.md, recomputed from the compact
    rows (passages.parquet, passages_layouts.parquet, passages_validation.parquet)."""
    passages = _passages()
    prose = " ".join((EXPERIMENTS / "code_recipe" / "README.md").read_text().split())
    frame = pd.read_parquet(passages.COMPACT)
    frame = frame[frame.run.str.startswith("passages-doors")]
    table = passages.summary(frame).set_index("run")
    assert set(table.stage) == {"wide-doors"}  # "Neither run left the first stage"
    s0, s1 = table.loc["passages-doors-s0"], table.loc["passages-doors-s1"]
    assert s0.generations == s1.generations == "0-19"
    assert (f"({s0.agent_steps_end / 1e6:.2f} M and {s1.agent_steps_end / 1e6:.2f} M agent-steps)") in prose
    per = frame.groupby("run").own_success.agg(["min", "max"])
    assert (f"{per.loc['passages-doors-s0', 'min']:.3f}-{per.loc['passages-doors-s0', 'max']:.3f} (seed 0) and "
            f"{per.loc['passages-doors-s1', 'min']:.3f}-{per.loc['passages-doors-s1', 'max']:.3f} (seed 1)") in prose
    assert (f"{s0.success_first3:.3f} -> {s0.success_last3:.3f} and {s1.success_first3:.3f} -> "
            f"{s1.success_last3:.3f}") in prose
    assert table.alerts.sum() == 0 and table.static_per_episode.sum() == 0
    layouts = pd.read_parquet(passages.LAYOUTS)
    layouts = layouts[layouts.run.str.startswith("passages-doors")]

    def edges(run, name):
        g = layouts[(layouts.run == run) & (layouts.layout == name)].sort_values("generation")
        return f"{g.own_success.head(3).mean():.3f} -> {g.own_success.tail(3).mean():.3f}"

    for name, words in (("rooms door=1", "one-cell doors succeeded"), ("rooms door=2", "two-cell rooms went"),
                        ("32_32", "32x32 map")):
        assert (f"{words} {edges('passages-doors-s0', name)} " + ("(seed 0) and " if name == "rooms door=1" else "and ")
                + edges("passages-doors-s1", name)) in prose, name
    tail = passages.layout_summary(layouts).set_index(["run", "layout"])
    agent = [tail.loc[(r, "rooms door=1"), "agent_per_episode"] for r in ("passages-doors-s0", "passages-doors-s1")]
    dynamic = [tail.loc[(r, "rooms door=1"), "dynamic_per_episode"] for r in ("passages-doors-s0", "passages-doors-s1")]
    assert (f"{agent[0]:.0f} and {agent[1]:.0f} blocked moves into another agent and {dynamic[0]:.0f} and "
            f"{dynamic[1]:.0f} into a dynamic obstacle") in prose
    ranked = passages.choice(pd.read_parquet(passages.VALIDATION)).set_index("method")
    for method in ("passages-doors-s0", "passages-doors-s1", "mapper-code"):
        assert f"{ranked.loc[method, 'worst']:.3f}" in prose and f"{ranked.loc[method, 'mean']:.3f}" in prose
    assert (f"`passages-doors-s0` {ranked.loc['passages-doors-s0', 'worst']:.3f} worst / "
            f"{ranked.loc['passages-doors-s0', 'mean']:.3f} mean") in prose
    order = list(ranked.index)
    assert order.index("passages-doors-s0") < order.index("mapper-code") < order.index("passages-doors-s1")


def test_mapper_codes_second_stage2_sitting_is_quoted_from_its_rows():
    """'The second sitting (2026-12-25)' of docs/experiments/code_recipe/README.md: its budget and block means from
    stage2_runs.parquet, its validation figures from passages_validation.parquet, and the kept weights' manifest."""

    prose = " ".join((EXPERIMENTS / "code_recipe" / "README.md").read_text().split())
    runs = pd.read_parquet(EXPERIMENTS / "stage2" / "stage2_runs.parquet").query("policy == 'mapper-code'")
    first, second = (runs[runs.run == r] for r in ("code-mask-stage2", "mapper-code-s2-from-5c9a2b5a"))
    assert (second.start_generation == len(first)).all()
    minutes = second.wall_time_s.max() / 60
    assert (f"It ran {len(second)} generations and {second.agent_steps.max() / 1e6:.2f} M agent-steps in "
            f"{minutes:.0f} minutes") in prose
    total_min = first.wall_time_s.max() / 60 + minutes
    assert (f"stage 2 in all: {total_min:.0f} minutes, {len(first) + len(second)} generations, "
            f"{(first.agent_steps.max() + second.agent_steps.max()) / 1e6:.2f} M agent-steps") in prose
    blocks = second.assign(block=(second.generation + second.start_generation) // 10).groupby("block").success.mean()
    span = f" (generations {len(first)}-{len(first) + len(second) - 1})"
    assert ", ".join(f"{v:.3f}" for v in blocks) + span in prose
    assert second.collisions_static.sum() == 0 and second.alerts.sum() == 0
    passages = _passages()
    rows = pd.read_parquet(passages.VALIDATION)
    ranked = passages.choice(rows).set_index("method")
    new, old = ranked.loc["mapper-code-2h"], ranked.loc["mapper-code"]
    assert (f"{new.worst:.3f} / {new['mean']:.3f} against {old.worst:.3f} / {old['mean']:.3f}") in prose
    paired = (rows[rows.method == "mapper-code-2h"].set_index(["setting", "episode"]).success_rate
              - rows[rows.method == "mapper-code"].set_index(["setting", "episode"]).success_rate)
    assert len(paired) == 80 and paired.notna().all()
    assert f"episode by episode {paired.mean():.3f} (standard error {paired.std() / len(paired) ** 0.5:.3f})" in prose
    kept = json.loads((ROOT / "policies" / "stage2" / "mapper-code-2h" / "manifest.json").read_text())
    assert kept["source"]["run_id"] == "mapper-code-s2-from-5c9a2b5a" and kept["config"]["run"]["seed"] == 2
    assert kept["weights_sha256"] != json.loads((ROOT / "policies" / "mapper-code" / "manifest.json").read_text())[
        "weights_sha256"]


def test_the_layout_summary_is_the_plain_mean_of_each_stages_last_generations():
    passages = _passages()
    rows = pd.DataFrame({"run": "passages-s0", "seed": 0, "generation": [0, 0, 1, 1, 2, 2, 3, 3, 4, 4],
                         "stage": ["open"] * 2 + ["doors"] * 8,
                         "layout": ["rooms", "maze"] * 5, "episodes": 10,
                         "own_success": [0.9, 0.8, 0.1, 0.7, 0.2, 0.8, 0.3, 0.9, 0.4, 0.6], "ret": 1.0,
                         "steps": 100.0, "collisions_static": 0.0, "collisions_agent": 2.0,
                         "collisions_dynamic": 1.0})
    table = passages.layout_summary(rows).set_index(["stage", "layout"])
    assert table.loc[("doors", "rooms"), "generations"] == "2-4"  # the last 3 of generations 1-4
    assert table.loc[("doors", "rooms"), "success"] == pytest.approx((0.2 + 0.3 + 0.4) / 3)
    assert table.loc[("doors", "maze"), "episodes"] == 30
    assert table.loc[("open", "maze"), "success"] == pytest.approx(0.8)


def test_the_shipped_passage_policy_is_the_one_fair_on_every_validation_setting():
    """passages.choice (docs/experiments/code_recipe/passages.py) ranks by the worst setting first: a policy best
    on average but jammed on one kind of passage loses; LRA* (a planner, the reference) is never ranked."""
    passages = _passages()
    rows = []
    success = {"a": {"maze": 0.99, "rooms": 0.60}, "b": {"maze": 0.85, "rooms": 0.80},
               "c": {"maze": 0.80, "rooms": 0.85}, "lra_star": {"maze": 1.0, "rooms": 1.0}}
    for method, settings in success.items():
        for setting, value in settings.items():
            for episode in range(2):
                rows.append({"setting": setting, "method": method, "episode": episode, "success_rate": value,
                             "collisions_static": 1.0 if method == "c" else 0.0})
    ranked = passages.choice(pd.DataFrame(rows))
    assert ranked.method.tolist() == ["b", "c", "a"]  # b and c tie on the worst (0.80) and the mean: c collides
    assert ranked.worst.tolist() == pytest.approx([0.80, 0.80, 0.60])


def test_validation_sittings_add_up_and_a_method_evaluated_again_replaces_its_own_rows(tmp_path):
    """passages.compact_validation (docs/experiments/code_recipe/passages.py) keeps the rows of methods another eval
    run measured and replaces a method's (with its acting) in each setting it is evaluated in again, as
    `report --pack` does."""
    from mapper_pbt.results.tables import ResultWriter

    passages = _passages()

    def run(name, rows):
        with ResultWriter(tmp_path / name, name, "eval") as writer:
            writer.append("eval", [{"method": m, "acting": a, "suite": "validation", "setting": "maze",
                                    "map": "20_20", "num_agents": 4, "num_dynamic": 2, "seed": 100 + e,
                                    "episode": e, "success_rate": v, "all_success": v == 1.0,
                                    "collision_rate": 0.0, "collisions_static": 0, "collisions_agent": 0,
                                    "collisions_dynamic": 0, "makespan": 30, "sum_of_costs": 90.0,
                                    "extra_time_ratio": 0.1, "step_time_ms": 1.0, "status": "ok", "error": None}
                                   for m, a, e, v in rows])
        return tmp_path / name

    packed = tmp_path / "validation.parquet"
    passages.compact_validation(run("a", [("code", "sampled", 0, 0.5), ("code", "sampled", 1, 0.5),
                                          ("lra_star", None, 0, 1.0), ("lra_star", None, 1, 1.0)]), packed)
    rows = passages.compact_validation(run("b", [("general", "sampled", 0, 0.75), ("code", "sampled", 0, 0.25),
                                                 ("code", "greedy", 0, 0.0)]), packed)
    assert sorted(zip(rows.method, rows.acting.fillna("-"), rows.episode, rows.success_rate, strict=True)) == [
        ("code", "greedy", 0, 0.0), ("code", "sampled", 0, 0.25), ("general", "sampled", 0, 0.75),
        ("lra_star", "-", 0, 1.0), ("lra_star", "-", 1, 1.0)]
    assert pd.read_parquet(packed).equals(rows)


def test_the_passage_section_says_what_its_rows_say():
    """docs/experiments/code_recipe/README.md, 'The passage curriculum': every figure it quotes, recomputed from the
    committed compact rows (passages*.parquet) and found in the page as written."""
    passages = _passages()
    page = (EXPERIMENTS / "code_recipe" / "README.md").read_text()
    section = page[page.index("### The passage curriculum"):]

    def quoted(value: float, digits: int = 3) -> str:
        text = f"{value:.{digits}f}"
        assert text in section, (text, value)
        return text

    frame = pd.read_parquet(passages.COMPACT)
    table = passages.summary(frame).set_index(["run", "stage"])
    assert "tight" not in set(frame.stage)  # "neither run reached the tight stage"
    assert [table.loc[k, "generations"] for k in (("passages-s0", "open"), ("passages-s0", "doors"),
                                                  ("passages-s1", "open"), ("passages-s1", "doors"))] == \
        ["0-6", "7-14", "0-1", "2-12"]
    assert quoted(table.loc[("passages-s0", "doors"), "agent_steps_end"] / 1e6, 2) == "6.44"
    assert quoted(table.loc[("passages-s1", "doors"), "agent_steps_end"] / 1e6, 2) == "5.32"
    quoted(table.loc[("passages-s0", "open"), "success_first3"])
    quoted(table.loc[("passages-s0", "open"), "success_last3"])
    for run in ("passages-s0", "passages-s1"):
        doors = table.loc[(run, "doors")]
        assert doors.success_last3 < doors.success_first3 and doors.return_last3 < doors.return_first3
        quoted(doors.success_first3), quoted(doors.success_last3)
        quoted(doors.return_first3, 1), quoted(doors.return_last3, 1)
    assert (table.alerts == 0).all() and (table.static_per_episode == 0).all()

    layouts = passages.layout_summary(pd.read_parquet(passages.LAYOUTS)).set_index(["run", "stage", "layout"])
    for run in ("passages-s0", "passages-s1"):
        for name in ("rooms", "maze", "warehouse"):
            quoted(layouts.loc[(run, "doors", name), "success"])
    rooms = layouts.xs(("doors", "rooms"), level=("stage", "layout"))
    maze = layouts.xs(("doors", "maze"), level=("stage", "layout"))
    assert f"{rooms.agent_per_episode.min():.0f}-{rooms.agent_per_episode.max():.0f}" in section
    assert f"{rooms.dynamic_per_episode.min():.0f}-{rooms.dynamic_per_episode.max():.0f}" in section
    assert f"{maze.agent_per_episode.min():.0f}-{maze.agent_per_episode.max():.0f}" in section
    assert f"{maze.dynamic_per_episode.min():.0f}-{maze.dynamic_per_episode.max():.0f}" in section

    rows = pd.read_parquet(passages.VALIDATION)
    ranked = passages.choice(rows, ["mapper-code", "passages-s0", "passages-s1"])  # the section's question
    assert ranked.method.tolist() == ["mapper-code", "passages-s1", "passages-s0"]  # "mapper-code stays"
    for row in ranked.itertuples():
        quoted(row.worst), quoted(row.mean)
    per_setting = passages.validation_table(rows).pivot(index="setting", columns="method", values="success")
    assert (per_setting[["passages-s0", "passages-s1"]].max(axis=1) < per_setting["mapper-code"]).all()
    for method in ("lra_star", "mapper-code", "passages-s0", "passages-s1"):
        for setting in per_setting.index:
            if method.startswith("passages") and not setting.startswith("val_random"):
                continue
            quoted(per_setting.loc[setting, method])


def test_the_policy_the_readme_names_for_a_new_site_is_the_validation_suites_first():
    """README, 'Which policy to take to a new site': the policy named first is the top of analysis/passages.choice
    over the committed validation rows, and every figure quoted is that ranking's."""
    passages = _passages()
    readme = (ROOT / "README.md").read_text()
    section = readme[readme.index("### Which policy to take to a new site"):readme.index("## Benchmarks")]
    every = passages.choice(pd.read_parquet(passages.VALIDATION)).set_index("method")
    shipped = [m for m in every.index if (ROOT / "policies" / m / "manifest.json").exists()]  # runs are not named
    ranked = every.loc[shipped]
    assert section.split("\n\n", 1)[1].startswith(f"**`{ranked.index[0]}`**")
    folded = " ".join(section.split())
    for run in ("crowd-occ-s0", "passages-doors-s0"):  # runs quoted beside the shipped ones are said to be runs
        assert f"`{run}`, ranks {every.loc[run, 'worst']:.3f} / {every.loc[run, 'mean']:.3f}" in folded
    assert every.loc["crowd-occ-s0", "worst"] > ranked.loc[ranked.index[0], "worst"]  # "above mapper-crowd there"
    both = passages.both_suites(pd.read_parquet(passages.VALIDATION), pd.read_parquet(passages.CROWD_VALIDATION))
    both = both.set_index("method")
    assert both.loc["crowd-occ-s0", "worst"] < both.loc[ranked.index[0], "worst"]  # "below it over both suites"
    crowds = passages.choice(pd.read_parquet(passages.CROWD_VALIDATION)).set_index("method")
    shipped_crowds = crowds.loc[[m for m in crowds.index if m in ranked.index]]
    assert shipped_crowds.index[0] == ranked.index[0]  # "and first on the crowd validation suite"
    for method in (ranked.index[0], "mapper-doors"):
        assert f"{crowds.loc[method, 'worst']:.3f} / {crowds.loc[method, 'mean']:.3f}" in folded
    for method in ("mapper-doors", "mapper-general", "mapper-code", "mapper"):
        assert f"{ranked.loc[method, 'worst']:.3f}" in section and f"{ranked.loc[method, 'mean']:.3f}" in section
    first = ranked.index[0]
    if ranked.loc[first, "acting_override"] == "-":
        assert f"**`{first}`**, today." in section and "It is trained the way it acts" in folded
    else:
        assert "It is a labelled variant" in folded
    trained_as_it_acts = ranked[ranked.acting_override == "-"].index[0]
    assert f"The best policy trained the way it acts is **`{trained_as_it_acts}`**" in folded
    second = ranked.index[1]
    if ranked.loc[second, "acting_override"] != "-":
        assert f"`{second}`, second, is a labelled variant" in folded
    probe = "mapper-code [acting: guidance.carrot_lookahead=1]"
    assert f"{every.loc[probe, 'worst']:.3f} / {every.loc[probe, 'mean']:.3f}" in section
    lra = passages.validation_table(pd.read_parquet(passages.VALIDATION)).set_index(["method", "setting"]).success
    assert f"({lra['lra_star', 'val_rooms35_door1_a16_d10']:.3f} there)" in section


def test_algorithm1_as_written_is_quoted_from_its_rows():
    """docs/experiments/recipe/README.md, section 1c (issue 25): Algorithm 1 with this project's loss and with the
    paper's plain loss too, beside today's recipe: every figure of its table and its bullets from the compact
    rows, and what the bullets say of them."""
    experiments = _experiments()
    table = experiments.summary_table(pd.read_parquet(experiments.COMPACT).query("status == 'completed'"))
    prose = (EXPERIMENTS / "recipe" / "README.md").read_text()
    flat = " ".join(prose.split())

    def seeds(values, fmt="{:.3f}"):
        return " / ".join("-" if v is None or v != v else fmt.format(v) for v in values)

    arm = {v: table[table.variant == v].sort_values("seed") for v in ("algorithm1", "algorithm1-paper", "shared-evo")}
    ours, plain, today = arm["algorithm1"], arm["algorithm1-paper"], arm["shared-evo"]
    today = today[today.precision == "fp32"]
    assert ours.seed.tolist() == plain.seed.tolist() == today.seed.tolist() == [0, 1, 2]
    for label, g in (("Algorithm 1, this project's loss (`algorithm1`)", ours),
                     ("Algorithm 1, its plain loss too (`algorithm1-paper`)", plain),
                     ("today's recipe (`shared-evo`, fp32)", today)):
        to9 = [None if v != v or v is None else int(v) for v in g["agent_steps_to_0.9"]]
        assert (f"| {label} | {seeds(g.final_success)} | {seeds(g['success_at_1.0M'])} | "
                f"{seeds(to9, '{:,}')} |") in prose, label
    assert f"(final success {seeds(ours.final_success)}), slower than today's recipe" in flat
    assert (ours["success_at_1.0M"].to_numpy() < today["success_at_1.0M"].to_numpy()).all()  # "in every seed"
    assert sum(v == v and v is not None for v in ours["agent_steps_to_0.9"]) == 1  # "one seed of three"
    assert (ours.alerts > 0).sum() == 2  # "fired in two of its runs"
    assert f"collapses in all three seeds** (final success {seeds(plain.final_success)}" in flat
    assert (plain.final_success < 0.01).all()
    assert (f"the collision rate {plain.final_collision_rate.min():.3f}-{plain.final_collision_rate.max():.3f}"
            in flat)
    assert f"the alert fired {', '.join(str(int(v)) for v in plain.alerts)} times" in flat


def test_the_acting_probe_table_and_its_claims_are_the_validation_rows():
    """docs/experiments/code_recipe/README.md, 'Acting probes': the table's every cell and the figures and orderings
    the bullets state, recomputed from passages_validation.parquet."""
    passages = _passages()
    text = (EXPERIMENTS / "code_recipe" / "README.md").read_text()
    section = text[text.index("### Acting probes"):]
    prose = " ".join(section.split())
    rows = pd.read_parquet(passages.VALIDATION)
    table = passages.validation_table(rows).pivot(index="method", columns="setting", values="success")
    ranked = passages.choice(rows).set_index("method")
    settings = ["val_maze31_corridor1_a12_d6", "val_rooms35_door1_a16_d10", "val_warehouse33x45_aisle1_a20_d10",
                "val_random32_a40_d30"]
    probe = "mapper-code [acting: {}]".format
    arms = {"as trained": "mapper-code", "`guidance.carrot_lookahead=1`": probe("guidance.carrot_lookahead=1"),
            "`guidance.carrot_lookahead=2`": probe("guidance.carrot_lookahead=2"),
            "`model.mask_occupied_moves=true`": probe("model.mask_occupied_moves=true"),
            "LRA* (the reference)": "lra_star"}
    for label, method in arms.items():
        cells = [f"{table.loc[method, s]:.3f}" for s in settings]
        tail = f"{ranked.loc[method, 'worst']:.3f} / {ranked.loc[method, 'mean']:.3f}" if method != "lra_star" else "-"
        assert f"| {label} | " + " | ".join(cells) + f" | {tail} |" in section, label
    one, three, two = table.loc[arms["`guidance.carrot_lookahead=1`"]], table.loc["mapper-code"], \
        table.loc[arms["`guidance.carrot_lookahead=2`"]]
    lra, occupied = table.loc["lra_star"], table.loc[arms["`model.mask_occupied_moves=true`"]]
    assert (one > three).all()  # "lifts every setting"
    assert ((lra - one).round(3) <= 0.02).sum() == 3 and one[settings[0]] > lra[settings[0]]  # "no more than 0.02
    # below LRA* on three settings of four (above it on the maze)"
    assert f"rooms stay {lra[settings[1]] - one[settings[1]]:.3f} below" in prose
    assert ranked.loc[arms["`guidance.carrot_lookahead=1`"], "worst"] > ranked.loc["mapper-general", "worst"]
    general = ranked.loc["mapper-general"]
    assert f"`mapper-general` ({general.worst:.3f} / {general['mean']:.3f})" in prose
    for s in (settings[2], settings[3]):  # two ahead: between the two on the warehouse and the crowd
        assert three[s] < two[s] < one[s]
    assert two[settings[0]] <= three[settings[0]]
    assert all(abs(occupied[s] - three[s]) <= 0.01 for s in (settings[0], settings[2], settings[3]))
    assert f"rooms {three[settings[1]]:.3f} -> {occupied[settings[1]]:.3f}" in prose


def test_the_doors_curriculum_with_the_nearer_carrot_is_quoted_from_its_rows():
    """docs/experiments/code_recipe/README.md, the doors-la1 section: stages, budgets, success by stage and layout and
    the validation ranking, recomputed from the compact rows; the shipped mapper-doors is doors-la1-s1's weights."""
    passages = _passages()
    text = (EXPERIMENTS / "code_recipe" / "README.md").read_text()
    prose = " ".join(text[text.index("### The doors curriculum trained with the carrot"):].split())
    frame = pd.read_parquet(passages.COMPACT)
    frame = frame[frame.run.str.startswith("doors-la1")]
    table = passages.summary(frame).set_index(["run", "stage"])
    s0, s1 = table.loc[("doors-la1-s0", "one-cell-doors")], table.loc[("doors-la1-s1", "one-cell-doors")]
    assert table.loc[("doors-la1-s0", "wide-doors")].generations == "0-2"  # "seed 0 after generation 2"
    assert table.loc[("doors-la1-s1", "wide-doors")].generations == "0-1"
    assert s0.generations == "3-19" and s1.generations == "2-18"  # "17 generations ... each"
    assert f"{s0.agent_steps_end / 1e6:.2f} M and {s1.agent_steps_end / 1e6:.2f} M agent-steps" in prose
    assert (f"{s0.success_first3:.3f} -> {s0.success_last3:.3f} (seed 0) and {s1.success_first3:.3f} -> "
            f"{s1.success_last3:.3f} (seed 1)") in prose
    assert table.alerts.sum() == 0 and table.static_per_episode.sum() == 0
    assert set(frame.precision) == {"bf16"}
    layouts = pd.read_parquet(passages.LAYOUTS)

    def edges(run, name):
        g = layouts[(layouts.run == run) & (layouts.layout == name)].sort_values("generation")
        return f"{g.own_success.head(3).mean():.3f} -> {g.own_success.tail(3).mean():.3f}"

    assert (f"{edges('doors-la1-s0', 'rooms door=1')} (seed 0) and {edges('doors-la1-s1', 'rooms door=1')} "
            "(seed 1)") in prose
    for name in ("32_32", "maze corridor=2"):
        assert f"{edges('doors-la1-s0', name)} and {edges('doors-la1-s1', name)}" in prose
    rows = pd.read_parquet(passages.VALIDATION)
    ranked = passages.choice(rows).set_index("method")
    for method in ("doors-la1-s1", "doors-la1-s0", "mapper-code [acting: guidance.carrot_lookahead=1]", "mapper-code"):
        assert f"{ranked.loc[method, 'worst']:.3f} / {ranked.loc[method, 'mean']:.3f}" in prose, method
    # "ranks first of everything on the suite": of everything validated until then (the crowd stage came after it)
    later = rows.method.str.startswith("crowd") | rows.method.isin(
        ["mapper-doors [acting: model.mask_occupied_moves=true]", "mapper-crowd"])
    assert passages.choice(rows[~later]).method.iloc[0] == "doors-la1-s1"
    rooms = passages.validation_table(rows).set_index(["method", "setting"]).success
    gap = rooms["lra_star", "val_rooms35_door1_a16_d10"] - rooms["doors-la1-s1", "val_rooms35_door1_a16_d10"]
    assert f"still {gap:.3f} below LRA*" in prose
    digest = rows[rows.method == "doors-la1-s1"].weights_digest.unique()
    manifest = json.loads((ROOT / "policies" / "mapper-doors" / "manifest.json").read_text())
    assert len(digest) == 1 and manifest["source"]["run_id"] == "doors-la1-s1"
    from mapper_pbt.learning.policy_io import load_checkpoint, weights_digest

    assert weights_digest(load_checkpoint("mapper-doors").weights) == digest[0]
    assert manifest["trained_acting"]["guidance.carrot_lookahead"] == 1 and manifest["acting_override"] is None
    shipped, run = (rows[rows.method == m].sort_values(["setting", "episode"])
                    for m in ("mapper-doors", "doors-la1-s1"))
    assert shipped.success_rate.tolist() == run.success_rate.tolist()  # the shipped name plays the run's episodes


def test_the_crowd_stage_is_quoted_from_its_rows():
    """docs/experiments/code_recipe/README.md, 'The crowd stage': budgets, success by generation and layout, the
    validation table over both suites and its claims, recomputed from the compact rows; the shipped mapper-crowd is
    crowd-occ-s1's weights, trained with the occupied-cell mask, and the two unmasked runs left no rows."""
    passages = _passages()
    text = (EXPERIMENTS / "code_recipe" / "README.md").read_text()
    section = text[text.index("### The crowd stage"):]
    prose = " ".join(section.split())
    frame = pd.read_parquet(passages.COMPACT)
    plain = frame[frame.run.isin(["crowd-s0", "crowd-s1"])].sort_values(["run", "generation"])
    assert plain.groupby("run").size().tolist() == [3, 3]  # the stage as written, run again after update_chunk
    by_gen = [" -> ".join(f"{v:.3f}" for v in plain[plain.run == run].own_success) for run in ("crowd-s0", "crowd-s1")]
    assert f"{by_gen[0]} and {by_gen[1]} without" in prose
    assert f"3 generations each, {plain.groupby('run').wall_time_s.last().max() / 60:.0f} minutes" in prose
    crowd = frame[frame.run.str.startswith("crowd-occ")].sort_values(["run", "generation"])
    steps = crowd.groupby("run").agg(generations=("generation", "size"), end=("agent_steps", "last"))
    assert steps.generations.tolist() == [3, 3]
    assert f"({steps.end.iloc[0] / 1e6:.2f} M and {steps.end.iloc[1] / 1e6:.2f} M agent-steps" in prose
    by_gen = [" -> ".join(f"{v:.3f}" for v in crowd[crowd.run == run].own_success) for run in steps.index]
    assert f"{by_gen[0]} (seed 0) and {by_gen[1]} (seed 1)" in prose
    assert crowd.alerts.sum() == 0 and crowd.collisions_static.sum() == 0 and set(crowd.precision) == {"fp32"}
    layouts = pd.read_parquet(passages.LAYOUTS)
    tail = passages.layout_summary(layouts[layouts.run.str.startswith("crowd-occ")]).set_index(["run", "layout"])
    pair = "{:.3f} and {:.3f}".format
    assert pair(*(tail.loc[(r, "rooms door=1..2"), "success"] for r in steps.index)) in prose
    assert f"32x32 {pair(*(tail.loc[(r, '32_32'), 'success'] for r in steps.index))}" in prose
    valid, crowds = pd.read_parquet(passages.VALIDATION), pd.read_parquet(passages.CROWD_VALIDATION)
    ranked = {name: passages.choice(rows, sorted(set(rows.method) - {"lra_star"})).set_index("method")
              for name, rows in (("passages", valid), ("crowds", crowds))}
    both = passages.both_suites(valid, crowds).set_index("method")
    masked = "mapper-doors [acting: model.mask_occupied_moves=true]"
    labels = {"`crowd-occ-s0`": "crowd-occ-s0", "`crowd-occ-s1`": "crowd-occ-s1",
              "`mapper-doors` acting with the occupied-cell mask (not trained with it)": masked,
              "`mapper-doors` as trained": "mapper-doors", "`mapper-code` as trained": "mapper-code",
              **{f"`{run}` (the stage without the mask)": run for run in ("crowd-s0", "crowd-s1")}}
    cell = lambda t, m: f"{t.loc[m, 'worst']:.3f} / {t.loc[m, 'mean']:.3f}"  # noqa: E731
    for label, method in labels.items():
        assert (f"| {label} | {cell(ranked['passages'], method)} | {cell(ranked['crowds'], method)} | "
                f"{cell(both, method)} |") in section, label
    lra = {name: passages.validation_table(rows).query("method == 'lra_star'").success
           for name, rows in (("passages", valid), ("crowds", crowds))}
    assert (f"| LRA* (the reference) | {lra['passages'].min():.3f} / {lra['passages'].mean():.3f} | "
            f"{lra['crowds'].min():.3f} / {lra['crowds'].mean():.3f} | - |") in section
    gaps = []
    for name in ("passages", "crowds"):  # "both masked runs rank above mapper-doors on both suites"
        for run in ("crowd-occ-s0", "crowd-occ-s1"):
            assert ranked[name].loc[run, "worst"] > ranked[name].loc["mapper-doors", "worst"]
            assert ranked[name].loc[run, "mean"] > ranked[name].loc["mapper-doors", "mean"]
            gaps += [abs(ranked[name].loc[run, c] - ranked[name].loc[masked, c]) for c in ("worst", "mean")]
    assert f"worst and mean within {max(gaps) + 0.0005:.3f} of both runs'" in prose  # rounded up
    assert ranked["passages"].loc["crowd-occ-s1", "worst"] < ranked["passages"].loc[masked, "worst"]
    success = pd.concat([valid, crowds]).groupby(["method", "setting"]).success_rate.mean()
    rooms, open22 = "val_rooms35_door1_a16_d10", "val_crowd_open22_a45_d30"
    assert (f"{success['mapper-doors', rooms]:.3f} -> {success['crowd-occ-s0', rooms]:.3f} and "
            f"{success['crowd-occ-s1', rooms]:.3f}") in prose
    assert (f"{success['mapper-doors', open22]:.3f} -> {success['crowd-occ-s0', open22]:.3f} and "
            f"{success['crowd-occ-s1', open22]:.3f}; `mapper-code` {success['mapper-code', open22]:.3f}, LRA* "
            f"{success['lra_star', open22]:.3f}") in prose
    assert f"({success[masked, rooms]:.3f} on the rooms, {success[masked, open22]:.3f} on the open crowd" in prose
    bumps = crowds.groupby("method").collisions_agent.mean()
    assert (f"`crowd-s0` and `crowd-s1` score {cell(ranked['crowds'], 'crowd-s0')} and "
            f"{cell(ranked['crowds'], 'crowd-s1')} there, `mapper-doors`'s {cell(ranked['crowds'], 'mapper-doors')}, "
            f"with {bumps['crowd-s0']:,.0f} and {bumps['crowd-s1']:,.0f} agent collisions") in prose
    assert (f"from {bumps['mapper-doors']:,.0f} (`mapper-doors`) to {bumps['crowd-occ-s0']:,.0f} and "
            f"{bumps['crowd-occ-s1']:,.0f}") in prose
    assert both.index[0] == "crowd-occ-s1"  # the rule chose seed 1 ...
    assert ranked["passages"].index[0] == "crowd-occ-s0"  # ... "seed 0 ranks first on the passages suite alone"
    assert f"({cell(both, 'crowd-occ-s1')} against {cell(both, 'crowd-occ-s0')}:" in prose
    manifest = json.loads((ROOT / "policies" / "mapper-crowd" / "manifest.json").read_text())
    assert manifest["source"]["run_id"] == "crowd-occ-s1" and manifest["acting_override"] is None
    assert manifest["trained_acting"]["model.mask_occupied_moves"] is True
    assert manifest["trained_acting"]["guidance.carrot_lookahead"] == 1
    from mapper_pbt.learning.policy_io import load_checkpoint, weights_digest

    digest = valid[valid.method == "crowd-occ-s1"].weights_digest.unique()
    assert len(digest) == 1 and weights_digest(load_checkpoint("mapper-crowd").weights) == digest[0]
    assert crowds[crowds.method == "crowd-occ-s1"].weights_digest.unique().tolist() == [digest[0]]
    for rows in (valid, crowds):  # "validated again under its name ...: the run's rows, episode for episode"
        shipped, run = (rows[rows.method == m].sort_values(["setting", "episode"])
                        for m in ("mapper-crowd", "crowd-occ-s1"))
        assert len(shipped) and shipped.success_rate.tolist() == run.success_rate.tolist()
    left = passages.validation_table(crowds).set_index(["method", "setting"]).success
    assert (f"the large rooms ({left['crowd-occ-s1', 'val_crowd_rooms_a100_d100']:.3f}, LRA* "
            f"{left['lra_star', 'val_crowd_rooms_a100_d100']:.3f}) and the warehouse "
            f"({left['crowd-occ-s1', 'val_crowd_warehouse45x61_a100_d100']:.3f}, LRA* "
            f"{left['lra_star', 'val_crowd_warehouse45x61_a100_d100']:.3f})") in prose
