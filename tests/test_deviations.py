"""docs/deviations.md lists every config field whose default is not the paper's value (issue 25): the paper's
values written out here from the paper (and, where it is silent, the authors' code) and compared with the
defaults, so a new default that departs from the paper without a row in the list fails."""

from pathlib import Path

from mapper_pbt.config import load_config

ROOT = Path(__file__).resolve().parents[1]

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
