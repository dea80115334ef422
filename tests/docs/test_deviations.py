"""docs/deviations.md lists every config field whose default is not the paper's value (issue 25): the paper's
values written out here from the paper (and, where it is silent, the authors' code) and compared with the
defaults, so a new default that departs from the paper without a row in the list fails."""

from pathlib import Path

from mapper_pbt.config import load_config

ROOT = Path(__file__).resolve().parents[2]

#: dotted config field -> the paper's value (Algorithm 1, Table II, "Training Details"); where the paper is
#: silent, the authors' code's (mapper-code-notes.md), marked "code".
PAPER = {
    "a2c.returns": "monte_carlo",          # Algorithm 1: one update per episode, no bootstrap
    "a2c.recipe": "paper",                 # plain A2C
    "a2c.gamma": 0.99,
    "a2c.lr": 3e-4,
    "a2c.entropy_coef": 0.01,              # code
    "a2c.value_coef": 0.001,               # code
    "a2c.entropy_reduction": "episode_sum",  # code
    "a2c.bf16": False,                     # fp32
    "a2c.infer_resting": True,             # code: every agent's forward
    "evolution.eta": 2.0,
    "evolution.interval_episodes": 50,
    "evolution.fitness": "return",
    "evolution.reset_optimizer": False,
    "population.interaction": "shared",    # the population is the agents of a world
    "env.world.non_cooperative_share": 0.5,
    "env.world.dynamic_patience": None,    # code: obstacles never give up a goal
    "env.world.corner_cutting": True,      # code: only the target cell is tested
    "env.world.goal_range": 7,             # stage 1
    "env.world.time_limit_factor": 4.0,    # code
    "env.observation.view_radius": 7,
    "env.observation.trail_order": "paper",
    "env.guidance.mode": "waypoints",
    "env.reward.move": -0.1, "env.reward.wait": -0.5, "env.reward.collision_static": -5.0,
    "env.reward.collision_agent": -5.0, "env.reward.collision_dynamic": -5.0, "env.reward.oscillation": -0.3,
    "env.reward.off_route_weight": 0.3, "env.reward.goal": 30.0,
    "model.activation": "linear",          # code (its missing nonlinearity, a bug the notes say to fix)
    "model.mask_blocked_moves": False,
    "model.mask_occupied_moves": False,
}


def default(field):
    node = load_config(None, [])
    for part in field.split("."):
        node = getattr(node, part)
    return node


def test_every_default_that_departs_from_the_paper_is_listed():
    text = (ROOT / "docs" / "deviations.md").read_text()
    departing = [field for field, value in PAPER.items() if default(field) != value]
    assert departing, "the defaults are not all the paper's: the list has rows to check"
    missing = [field for field in departing
               if f"`{field.removeprefix('env.')}" not in text and f"`{field}" not in text]
    assert missing == [], f"defaults that depart from the paper with no row in docs/deviations.md: {missing}"


# --- The measured effects quoted in docs/deviations.md, recomputed from the committed rows (issue 25) ---------

import json  # noqa: E402

import pandas as pd  # noqa: E402
from pages import EXPERIMENTS, packed_success, script  # noqa: E402


def _script(folder: str, name: str = "analysis"):
    return script(folder, name, prefix="dev_")


def _prose() -> str:
    return " ".join((ROOT / "docs" / "deviations.md").read_text().split())


def _stage1_arms() -> dict[str, pd.DataFrame]:
    recipe = _script("recipe")
    table = recipe.summary_table(pd.read_parquet(recipe.COMPACT).query("status == 'completed'"))
    return {v: g.sort_values("seed") for v, g in table.groupby("variant")}


def _seeds(values, digits=3, scale=1.0) -> str:
    return " / ".join(f"{v / scale:.{digits}f}" for v in values)


def mapper_stage2_sittings() -> dict[str, int]:
    """Agent-steps of each stage-2 sitting behind policies/mapper, from its manifest's lineage (the stage-1 run's
    record has no budget)."""
    from mapper_pbt.learning import policies

    manifest = json.loads((ROOT / "policies" / "mapper" / "manifest.json").read_text())
    return {entry["run_id"]: entry["agent_steps"] for entry in policies.lineage(manifest) if entry["agent_steps"]}


def test_the_stage1_figures_of_the_deviations_are_the_recipe_rows():
    prose, arms = _prose(), _stage1_arms()
    final = {arm: _seeds(arms[arm].final_success) for arm in arms}
    for arm in ("code", "shared-evo", "shared-paper", "self-evo", "shared-evo-bf16", "code-mask", "algorithm1",
                "algorithm1-paper"):
        assert final[arm] in prose, (arm, final[arm])
    assert f"final success {final['shared-paper']} in 2 seeds" in prose
    assert len(arms["shared-paper"]) == 2
    assert (f"with the mask 0.9 at {_seeds(arms['code-mask']['agent_steps_to_0.9'], 2, 1e6)} M agent-steps and final "
            f"{final['code-mask']}, without it {_seeds(arms['code']['agent_steps_to_0.9'], 2, 1e6)} M and "
            f"{final['code']}") in prose
    # mapper's stage 1 is self-evo seed 1: the best of the self-evo seeds, picked after the runs
    selfevo = arms["self-evo"]
    assert selfevo.loc[selfevo.final_success.idxmax(), "seed"] == 1
    assert f"(final success {final['self-evo']} in seeds 0 / 1 / 2)" in prose
    # the ablations and PRIMAL*: seed 0, not picked
    seed0 = [arms[a].set_index("seed").final_success[0] for a in ("no-traj", "no-guid", "primal-star")]
    assert f"(final {seed0[0]:.3f}, {seed0[1]:.3f}, {seed0[2]:.3f})" in prose


def test_the_stage2_figures_of_the_deviations_are_the_stage2_rows():
    prose = _prose()
    init = pd.read_parquet(EXPERIMENTS / "stage2" / "stage2_init.parquet")
    defaults = init[init.run == "value_coef 0.5, lr 3e-4 (defaults)"].sort_values("update")
    code = init[init.run == "value_coef 0.001 (authors' code), lr 3e-4"]
    success = defaults.groupby("generation").success.first()
    entropy = defaults.set_index("update").entropy
    assert (f"success {success[0]:.2f} -> {success[1]:.2f} in one generation, entropy {entropy[0]:.2f} -> "
            f"{entropy[26]:.2f} in 27 updates") in prose
    kept = code.groupby("generation").success.first()
    assert f"0.001 kept it ({kept[0]:.2f} -> {kept[1]:.2f};" in prose

    runs = pd.read_parquet(EXPERIMENTS / "stage2" / "stage2_runs.parquet")
    steps = runs.groupby("run").agent_steps.max()
    sittings = mapper_stage2_sittings()
    first, second = sittings["mapper-s2"], sittings["mapper-s2-from-2663c83c"]
    assert second == steps["mapper-s2-from-2663c83c"]  # the manifest's record is the compact rows' count
    assert (f"`mapper` {first + second:,} agent-steps over two sittings ({first:,} + {second:,})") in prose
    assert (f"w/o traj {steps['mapper-no-traj-s2']:,}, w/o guid {steps['mapper-no-guid-s2']:,}, PRIMAL* "
            f"{steps['primal-star-s2']:,}") in prose
    assert set(runs.precision) == {"fp32"}  # "Every stage 2 in stage2_runs.parquet trained in fp32"
    primal = runs[runs.run == "primal-star-s2"].sort_values("generation")
    assert (f"training success {primal.success.iloc[0]:.3f} -> {primal.success.iloc[-1]:.3f} over {len(primal)} "
            "generations") in prose


def test_the_world_and_acting_figures_of_the_deviations_are_their_rows():
    prose = _prose()
    patience = pd.read_parquet(EXPERIMENTS / "recipe" / "patience.parquet")
    table = patience.groupby(["setting", "patience"]).agg(success=("success_rate", "mean"),
                                                          stuck=("stuck_share", "mean")).unstack("patience")
    drop = table[("success", "10")] - table[("success", "never")]
    worst = drop.idxmax()
    assert f"up to {100 * table[('stuck', 'never')].max():.0f} % of the obstacles jam for good" in prose
    assert (f"drops by up to {drop.max():.3f} (60x65 hard, 70 agents: {table.loc[worst, ('success', '10')]:.3f} -> "
            f"{table.loc[worst, ('success', 'never')]:.3f}") in prose and worst == "60x65hard_a70_d100"

    t1, gen = packed_success("table1"), packed_success("generated")
    for setting, agents in (("60x65hard_a70_d100", 70), ("60x65hard_a130_d140", 130)):
        assert (f"{t1.loc[setting, 'mapper-general']:.3f} against {t1.loc[setting, 'mapper']:.3f} ({agents}"
                in prose)
    warehouse = gen.loc["warehouse41x57_a30_d20"]
    assert f"41x57 {warehouse['mapper-general']:.3f} against {warehouse['mapper']:.3f}" in prose
    probe = pd.read_parquet(EXPERIMENTS / "general" / "acting_probe.parquet")
    probe = probe.query("kind == 'warehouse' and not masked")
    probe = probe.groupby("guidance").success.mean()
    assert f"{probe['waypoints5']:.3f} -> {probe['carrot3']:.3f} (warehouse, carrot 3 cells ahead, no mask" in prose


def test_the_acting_probe_figures_of_the_deviations_are_the_validation_rows():
    """The occupied-cell mask's and the carrot lookahead's rows quote the validation suite's acting probes."""
    prose = _prose()
    passages = script("code_recipe", "passages")
    ranked = passages.choice(pd.read_parquet(passages.VALIDATION)).set_index("method")

    def pair(method):
        return f"{ranked.loc[method, 'worst']:.3f} / {ranked.loc[method, 'mean']:.3f}"

    probe = "mapper-code [acting: {}]".format
    assert (f"worst / mean setting {pair(probe('model.mask_occupied_moves=true'))} against "
            f"{pair('mapper-code')} as trained") in prose
    assert (f"worst / mean setting {pair(probe('guidance.carrot_lookahead=1'))} against {pair('mapper-code')} at 3"
            in prose)
    assert f"`2`: {pair(probe('guidance.carrot_lookahead=2'))}" in prose
    table = passages.validation_table(pd.read_parquet(passages.VALIDATION)).set_index(["method", "setting"]).success
    maze = "val_maze31_corridor1_a12_d6"
    assert (f"the one-cell maze {table[probe('guidance.carrot_lookahead=1'), maze]:.3f} against "
            f"{table['mapper-code', maze]:.3f}") in prose
    assert f"validation {pair('mapper-doors')}" in prose
    crowds = passages.choice(pd.read_parquet(passages.CROWD_VALIDATION)).set_index("method")
    masked = "mapper-doors [acting: model.mask_occupied_moves=true]"
    crowd_pair = lambda m: f"{crowds.loc[m, 'worst']:.3f} / {crowds.loc[m, 'mean']:.3f}"  # noqa: E731
    assert (f"acting with it: passages suite {pair(masked)} against {pair('mapper-doors')} as trained, crowd suite "
            f"{crowd_pair(masked)} against {crowd_pair('mapper-doors')}") in prose
    assert f"(`mapper-crowd`, the crowd stage): {pair('crowd-occ-s1')} and {crowd_pair('crowd-occ-s1')}" in prose
    gen = packed_success("generated")
    within = {m: int(((gen[m] - gen["lra_star"]).round(3) >= -0.05).sum()) for m in ("mapper-doors", "mapper-code")}
    assert (f"within 0.05 of LRA* on {within['mapper-doors']} of {len(gen)} settings, `mapper-code` on "
            f"{within['mapper-code']}") in prose
