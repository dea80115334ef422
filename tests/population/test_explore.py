"""evolution.explore (PBT's explore step): the pure rule against the rule written out by hand, the learner's
own hyperparameters (learning rate, entropy weight, the reward it learns from), members that take a winner's
state with perturbed hyperparameters (Adam copied or reset), the coordinator's rows, checkpoints and config."""

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from runs import scripted_report

from mapper_pbt import results
from mapper_pbt.config import ConfigError, load_config
from mapper_pbt.learning.learner import A2CLearner, LearnerError, RolloutBatch
from mapper_pbt.population.coordinator import Coordinator
from mapper_pbt.population.explore import ExploreError, explore
from mapper_pbt.population.local import LocalHandle
from mapper_pbt.population.member import Member
from mapper_pbt.seeds import explore_rng

BOUNDS = {"lr": (1e-5, 1e-3), "entropy_coef": (1e-4, 0.1), "collision_agent": (-5.0, -0.05)}
TINY = ["env.world.time_limit=16", "a2c.n_steps=8", "evolution.interval_episodes=2",
        "population.worlds_per_worker=2",
        'curriculum=[{name: tiny, world: {map: "20_20", num_agents: 2, num_dynamic: 2, goal_range: 5}}]']


def by_hand(values, parameters, bounds, factors, p, draws):
    """The rule of Ray Tune's PBT explore, one parameter at a time from three given draws each."""
    out = dict(values)
    for k, name in enumerate(parameters):
        u, f, v = draws[3 * k: 3 * k + 3]
        low, high = bounds[name]
        if u < p:
            out[name] = math.exp(math.log(low) + v * math.log(high / low)) if low > 0 else low + v * (high - low)
        else:
            out[name] = min(max(values[name] * factors[int(f * len(factors))], low), high)
    return out


@settings(max_examples=150, deadline=None)
@given(lr=st.floats(1e-5, 1e-3), ent=st.floats(1e-4, 0.1), pen=st.floats(-5.0, -0.05),
       p=st.floats(0.0, 1.0), seed=st.integers(0, 2**32 - 1))
def test_matches_the_rule_by_hand_and_stays_in_bounds(lr, ent, pen, p, seed):
    values = {"lr": lr, "entropy_coef": ent, "collision_agent": pen, "collision_static": -5.0}
    parameters = ("lr", "entropy_coef", "collision_agent")
    out, ops = explore(values, parameters, BOUNDS, (0.8, 1.2), p, np.random.default_rng(seed))
    expected = by_hand(values, parameters, BOUNDS, (0.8, 1.2), p, np.random.default_rng(seed).random(9))
    assert out.keys() == values.keys() and out["collision_static"] == -5.0  # not explored: unchanged
    for name in parameters:
        assert out[name] == pytest.approx(expected[name], rel=1e-12)
        low, high = BOUNDS[name]
        assert low <= out[name] <= high
    assert [op.name for op in ops] == list(parameters)
    for op in ops:
        assert op.before == values[op.name] and op.after == out[op.name]
        assert op.kind in ("resample", "perturb") and (op.kind == "resample") == math.isnan(op.factor)


def test_perturb_scales_a_penalty_and_clips_at_the_bounds():
    never = 0.0  # resample probability 0: always a factor
    out, ops = explore({"collision_agent": -0.25, "lr": 9e-4}, ("collision_agent", "lr"), BOUNDS, (1.2,),
                       never, np.random.default_rng(0))
    assert out["collision_agent"] == pytest.approx(-0.3)  # magnitude x 1.2
    assert out["lr"] == 1e-3  # 1.08e-3 clipped to the upper bound
    assert ops[0].describe() == "collision_agent -0.25 x 1.2 -> -0.3"


def test_the_draws_are_a_function_of_seed_generation_and_member():
    a = explore_rng(5, 3, 1).random(4)
    assert np.array_equal(a, explore_rng(5, 3, 1).random(4))
    assert not np.array_equal(a, explore_rng(5, 4, 1).random(4))
    assert not np.array_equal(a, explore_rng(5, 3, 2).random(4))


def test_bad_inputs_are_named():
    rng = np.random.default_rng(0)
    with pytest.raises(ExploreError, match="'gamma': no value"):
        explore({"lr": 1e-4}, ("gamma",), BOUNDS, (0.8,), 0.2, rng)
    with pytest.raises(ExploreError, match="'lr': no bounds"):
        explore({"lr": 1e-4}, ("lr",), {}, (0.8,), 0.2, rng)
    with pytest.raises(ExploreError, match="perturbation_factors"):
        explore({"lr": 1e-4}, ("lr",), BOUNDS, (0.0,), 0.2, rng)


# ------------------------------------------------------------------ the learner's own hyperparameters
def batch_with_collisions():
    rng = np.random.default_rng(0)
    T, B = 6, 3
    return RolloutBatch(
        images=rng.standard_normal((T, B, 3, 15, 15)).astype(np.float32),
        vectors=rng.standard_normal((T, B, 3)).astype(np.float32),
        actions=rng.integers(0, 9, (T, B)), rewards=np.full((T, B), -0.01, dtype=np.float32),
        dones=np.zeros((T, B), dtype=bool), active=np.ones((T, B), dtype=bool),
        bootstrap_images=np.zeros((B, 3, 15, 15), dtype=np.float32),
        bootstrap_vectors=np.zeros((B, 3), dtype=np.float32), bootstrap_active=np.zeros(B, dtype=bool),
        collisions=np.array([[0, 2, 0], [1, 0, 3], [0, 0, 0], [2, 2, 0], [0, 0, 1], [0, 3, 0]], dtype=np.int8))


def test_own_penalties_reshape_only_the_learners_reward():
    config = load_config(None, ["env.reward.preset=code", "a2c.reward_scale=1.0"])
    r = config.env.reward
    world = (r.collision_static, r.collision_agent, r.collision_dynamic)
    learner = A2CLearner(config.model, config.a2c, seed=0, world_penalties=world)
    batch = batch_with_collisions()
    base = learner.compute_returns(batch)
    learner.set_hyperparameters({"collision_agent": -1.0, "collision_dynamic": -0.5})
    shaped = learner.compute_returns(batch)
    # by hand: the reward of a step blocked by an agent is 0.75 lower (-1 instead of -0.25), by a dynamic
    # obstacle 0.25 lower; static collisions keep the world's -5. Returns are gamma-discounted sums (no bootstrap).
    offsets = {0: 0.0, 1: 0.0, 2: -0.75, 3: -0.25}
    extra = np.vectorize(offsets.get)(batch.collisions).astype(np.float64)
    gamma = config.a2c.gamma
    expected = np.zeros_like(extra)
    running = np.zeros(extra.shape[1])
    for t in reversed(range(extra.shape[0])):
        running = extra[t] + gamma * running
        expected[t] = running
    np.testing.assert_allclose(shaped - base, expected, rtol=1e-6, atol=1e-9)
    assert learner.reward_offsets.tolist() == pytest.approx([0.0, -0.75, -0.25])


def test_learning_rate_and_entropy_weight_reach_adam_and_the_loss():
    config = load_config(None, [])
    learner = A2CLearner(config.model, config.a2c, seed=0)
    learner.set_hyperparameters({"lr": 1e-5, "entropy_coef": 0.5})
    assert all(group["lr"] == 1e-5 for group in learner.optimizer.param_groups)
    batch = batch_with_collisions()
    loss, terms = learner.losses(batch)
    manual = terms["policy_loss"] + config.a2c.value_coef * terms["value_loss"] - 0.5 * terms["entropy"]
    assert float(loss.detach()) == pytest.approx(float(manual), rel=1e-5)
    learner.reset_optimizer()  # fresh moments keep the member's own learning rate
    assert all(group["lr"] == 1e-5 for group in learner.optimizer.param_groups)
    with pytest.raises(LearnerError, match="unknown"):
        learner.set_hyperparameters({"gamma": 0.9})
    with pytest.raises(LearnerError, match="'lr'\\] = nan"):
        learner.set_hyperparameters({"lr": float("nan")})


def test_episode_sum_entropy_weighs_each_trajectory_by_its_length():
    config = load_config(None, ["a2c.entropy_reduction=episode_sum", "a2c.entropy_coef=0.01"])
    learner = A2CLearner(config.model, config.a2c, seed=0)
    batch = batch_with_collisions()
    batch.active[3:, 0] = False  # trajectory 0 is 3 steps, the others 6: 3 trajectories, 15 samples
    loss, terms = learner.losses(batch)
    per_sample_mean = terms["entropy"]
    manual = (terms["policy_loss"] + config.a2c.value_coef * terms["value_loss"]
              - 0.01 * per_sample_mean * 15 / 3)
    assert float(loss.detach()) == pytest.approx(float(manual), rel=1e-5)


# ------------------------------------------------------------------ members and the coordinator
@pytest.mark.parametrize("reset", [False, True])
def test_a_replaced_member_takes_the_winners_weights_with_explored_hyperparameters(tmp_path, reset):
    config = load_config(None, [*TINY, "evolution.explore.enabled=true", f"evolution.reset_optimizer={reset}"])
    winner, loser = Member(0, config, tmp_path, "run", seed=1), Member(1, config, tmp_path, "run", seed=2)
    winner.run_generation(0, 0)
    loser.run_generation(0, 0)
    explored = {"lr": 2e-4, "entropy_coef": 0.02, "collision_static": -4.0, "collision_agent": -3.0,
                "collision_dynamic": -6.0 / 5}
    loser.set_state(winner.get_state(), None, explored)
    assert loser.learner.hyperparameters == explored
    assert all(group["lr"] == 2e-4 for group in loser.learner.optimizer.param_groups)
    adam = loser.learner.optimizer.state_dict()["state"]
    if reset:
        assert adam == {}
    else:  # the winner's moments came along, at the explored learning rate
        theirs = winner.learner.optimizer.state_dict()["state"]
        assert adam.keys() == theirs.keys() and adam
        assert all(torch.equal(adam[k]["exp_avg"], theirs[k]["exp_avg"]) for k in adam)
    # checkpointed: a restarted member comes back with them (and its reports say so)
    loser.save_checkpoint(0)
    again = Member(1, config, tmp_path, "run", seed=2)
    assert again.learner.hyperparameters == explored
    assert again.run_generation(1, 0).hyperparameters == explored


class Reporting:
    """A fake member that reports its hyperparameters and takes explored ones (test_coordinator's contract)."""

    def __init__(self, member_id, run_dir, value):
        self.member_id, self.run_dir, self.value = member_id, run_dir, value
        self.hp = {"lr": 3e-4, "entropy_coef": 0.01, "collision_static": -5.0, "collision_agent": -5.0,
                   "collision_dynamic": -5.0}
        self.received = None

    def run_generation(self, generation, stage_index, wall_time_s=0.0):
        return scripted_report(self.member_id, generation, stage_index, self.value, self.value, 0.0, 10, False,
                               hyperparameters=dict(self.hp))

    def get_state(self):
        return {"from": self.member_id, "hp": dict(self.hp)}

    def set_state(self, state, reset_optimizer=None, hyperparameters=None):
        self.received = (state["from"], hyperparameters)
        self.hp = dict(hyperparameters if hyperparameters is not None else state["hp"])

    def save_checkpoint(self, generation):
        from mapper_pbt.learning import checkpoint
        return str(checkpoint.save_member(self.run_dir, generation, self.member_id, {"hp": self.hp}))


def test_the_coordinator_explores_from_the_winners_values_and_records_them(tmp_path):
    config = load_config(None, ["population.size=4", "evolution.explore.enabled=true"])
    fakes = [Reporting(i, tmp_path, float(v)) for i, v in enumerate([1.0, 2.0, 3.0, 100.0])]
    fakes[3].hp["lr"] = 5e-4  # the winner's values are the ones perturbed
    coordinator = Coordinator(config, tmp_path, "run", 7, members={f.member_id: LocalHandle(f) for f in fakes})
    summary = coordinator.step()
    replaced = summary.replaced
    assert replaced, "seed chosen so that somebody is replaced"
    spec = config.evolution.explore
    rows = results.read(tmp_path, "selection").set_index("member_id")
    for fake in fakes:
        if fake.member_id not in replaced:
            assert fake.received is None and pd_isna(rows.loc[fake.member_id, "explore"])
            continue
        expected, ops = explore(fakes[3].hp, spec.parameters, spec.bounds,
                                spec.perturbation_factors, spec.resample_probability,
                                explore_rng(coordinator.explore_seed, 0, fake.member_id))
        assert fake.received == (3, expected)
        assert rows.loc[fake.member_id, "explore"] == "; ".join(op.describe() for op in ops)
    # the rows hold what each member trained with in generation 0 (before the explore step)
    assert rows.hp_lr.tolist() == [3e-4, 3e-4, 3e-4, 5e-4]
    assert (rows.hp_collision_agent == -5.0).all()


def pd_isna(value):
    return value is None or (isinstance(value, float) and math.isnan(value))


def test_config_refuses_what_explore_cannot_do():
    with pytest.raises(ConfigError, match="expected evolution.enabled true"):
        load_config(None, ["evolution.explore.enabled=true", "evolution.enabled=false"])
    with pytest.raises(ConfigError, match=r"a2c.lr = 0.01: outside evolution.explore.bounds.lr"):
        load_config(None, ["evolution.explore.enabled=true", "a2c.lr=0.01"])
    with pytest.raises(ConfigError, match=r"bounds.entropy_coef = \[0.1, 0.01\]"):
        load_config(None, ["evolution.explore.enabled=true", "evolution.explore.bounds={entropy_coef: [0.1, 0.01]}"])
    with pytest.raises(ConfigError, match="'gamma' unknown"):
        load_config(None, ["evolution.explore.bounds={gamma: [0.9, 0.99]}"])
    with pytest.raises(ConfigError, match="parameters"):
        load_config(None, ["evolution.explore.parameters=[gamma]"])
    # a penalty outside its bounds is refused only when it is explored
    load_config(None, ["evolution.explore.enabled=true", "env.reward.collision_agent=0",
                       "evolution.explore.parameters=[lr]"])
    config = load_config(None, ["evolution.explore.enabled=true", "evolution.explore.bounds={lr: [1e-6, 1e-2]}"])
    assert config.evolution.explore.bounds["lr"] == (1e-6, 1e-2)
    assert config.evolution.explore.bounds["entropy_coef"] == (1e-4, 0.1)  # the others keep their defaults
