"""n-step returns (fast vs oracle), batched inference, and the A2C learner."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from mapper_pbt.config import A2CConfig, ModelConfig
from mapper_pbt.learning.learner import A2CLearner, LearnerError, Policy, RolloutBatch, bf16_supported
from mapper_pbt.learning.returns import ReturnsError, nstep_returns, nstep_returns_reference
from mapper_pbt.results.tables import validate_rows

MODEL = ModelConfig()
# The learner's arithmetic is checked in fp32 (bf16=False): a2c.bf16's default 'auto' would take bf16 on a CPU
# that has it, and the bf16 path has its own tests below.
SHAPE = (3, 15, 15)


def make_batch(rng: np.random.Generator, horizon: int = 6, batch: int = 5, done_p: float = 0.1,
               inactive_p: float = 0.0, shape: tuple[int, int, int] = SHAPE) -> RolloutBatch:
    active = rng.random((horizon, batch)) >= inactive_p
    return RolloutBatch(
        images=rng.standard_normal((horizon, batch, *shape)).astype(np.float32),
        vectors=rng.standard_normal((horizon, batch, 3)).astype(np.float32),
        actions=rng.integers(0, 9, (horizon, batch)).astype(np.int64),
        rewards=rng.standard_normal((horizon, batch)).astype(np.float32),
        dones=rng.random((horizon, batch)) < done_p,
        active=active,
        bootstrap_images=rng.standard_normal((batch, *shape)).astype(np.float32),
        bootstrap_vectors=rng.standard_normal((batch, 3)).astype(np.float32),
        bootstrap_active=np.ones(batch, dtype=bool),
    )


def clone(batch: RolloutBatch) -> RolloutBatch:
    return RolloutBatch(**{k: None if v is None else v.copy() for k, v in vars(batch).items()})


def weights_equal(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


# ---------------------------------------------------------------- returns


def test_nstep_returns_by_hand():
    rewards = np.array([[1.0, 1.0], [2.0, 0.0], [3.0, 5.0]])
    dones = np.array([[False, False], [True, False], [False, False]])
    bootstrap = np.array([10.0, -1.0])
    g = 0.5
    expected = np.array([
        [1 + g * 2, 1 + g * 0 + g * g * 5 + g**3 * -1],
        [2, 0 + g * 5 + g * g * -1],
        [3 + g * 10, 5 + g * -1],
    ])
    np.testing.assert_allclose(nstep_returns(rewards, dones, bootstrap, g), expected)
    np.testing.assert_allclose(nstep_returns_reference(rewards, dones, bootstrap, g), expected)


@settings(max_examples=60, deadline=None)
@given(horizon=st.integers(1, 12), batch=st.integers(1, 6), gamma=st.floats(0.0, 1.0),
       seed=st.integers(0, 2**32 - 1), done_p=st.floats(0.0, 1.0))
def test_nstep_returns_match_the_slow_oracle(horizon, batch, gamma, seed, done_p):
    rng = np.random.default_rng(seed)
    rewards = rng.normal(size=(horizon, batch)) * 10
    dones = rng.random((horizon, batch)) < done_p
    bootstrap = rng.normal(size=batch) * 10
    np.testing.assert_allclose(nstep_returns(rewards, dones, bootstrap, gamma),
                               nstep_returns_reference(rewards, dones, bootstrap, gamma),
                               rtol=1e-12, atol=1e-9)


def test_nstep_returns_reject_mismatched_shapes():
    with pytest.raises(ReturnsError, match="dones"):
        nstep_returns(np.zeros((3, 2)), np.zeros((3, 1), bool), np.zeros(2), 0.9)
    with pytest.raises(ReturnsError, match="bootstrap_values"):
        nstep_returns(np.zeros((3, 2)), np.zeros((3, 2), bool), np.zeros(3), 0.9)


# ---------------------------------------------------------------- policy


def test_sampling_is_reproducible_from_the_numpy_rng_alone():
    policy = Policy(MODEL, SHAPE)
    obs = make_batch(np.random.default_rng(0), horizon=1, batch=40)
    images, vectors = obs.images[0], obs.vectors[0]
    torch.manual_seed(1)
    first, values_a = policy.act(images, vectors, np.random.default_rng(7))
    torch.manual_seed(2)  # torch's global RNG must play no part
    second, values_b = policy.act(images, vectors, np.random.default_rng(7))
    third, _ = policy.act(images, vectors, np.random.default_rng(8))
    assert first.dtype == np.int64 and values_a.dtype == np.float32 and first.shape == (40,)
    np.testing.assert_array_equal(first, second)
    np.testing.assert_array_equal(values_a, values_b)
    assert not np.array_equal(first, third)


def test_sampling_consumes_one_draw_per_agent_and_greedy_none():
    policy = Policy(MODEL, SHAPE)
    obs = make_batch(np.random.default_rng(0), horizon=1, batch=7)
    rng, twin = np.random.default_rng(3), np.random.default_rng(3)
    policy.act(obs.images[0], obs.vectors[0], rng)
    twin.random(7)
    assert rng.random() == twin.random()
    actions, _ = policy.act(obs.images[0], obs.vectors[0], rng, greedy=True)
    assert rng.bit_generator.state == twin.bit_generator.state
    probs, _ = policy.probabilities(obs.images[0], obs.vectors[0])
    np.testing.assert_array_equal(actions, probs.argmax(1))


def test_sampled_frequencies_follow_the_softmax():
    policy = Policy(MODEL, (3, 3, 3))  # the smallest view: sampling does not depend on it, and it is fast
    with torch.no_grad():  # a strongly non-uniform policy: logits = bias of the last layer
        policy.model.policy_head[-1].weight.zero_()
        policy.model.policy_head[-1].bias.copy_(torch.log(torch.tensor([8, 4, 2, 1, 1, 1, 1, 0.5, 0.5])))
    n = 20_000
    images = np.zeros((n, 3, 3, 3), np.float32)
    actions, _ = policy.act(images, np.zeros((n, 3), np.float32), np.random.default_rng(0))
    expected = np.array([8, 4, 2, 1, 1, 1, 1, 0.5, 0.5]) / 19
    frequencies = np.bincount(actions, minlength=9) / n
    # 4 standard errors of a binomial share
    assert np.all(np.abs(frequencies - expected) < 4 * np.sqrt(expected * (1 - expected) / n))


def test_zero_probability_actions_are_never_sampled():
    policy = Policy(MODEL, SHAPE)
    with torch.no_grad():
        policy.model.policy_head[-1].weight.zero_()
        policy.model.policy_head[-1].bias.copy_(torch.tensor([-1e4, 0, -1e4, 0] + [-1e4] * 5))
    actions, _ = policy.act(np.zeros((500, *SHAPE), np.float32), np.zeros((500, 3), np.float32),
                            np.random.default_rng(0))
    assert set(np.unique(actions)) == {1, 3}


def test_weights_move_between_policy_and_learner_as_numpy_copies():
    learner = A2CLearner(MODEL, A2CConfig(bf16=False, channels_last=True), SHAPE, seed=0)
    policy = Policy(MODEL, SHAPE, seed=1, channels_last=False)
    obs = make_batch(np.random.default_rng(0), horizon=1, batch=6)
    before = policy.probabilities(obs.images[0], obs.vectors[0])[0]
    weights = learner.get_weights()
    assert all(isinstance(v, np.ndarray) and v.flags.c_contiguous for v in weights.values())
    policy.set_weights(weights)
    after = policy.probabilities(obs.images[0], obs.vectors[0])[0]
    expected = learner.policy.probabilities(obs.images[0], obs.vectors[0])[0]
    assert not np.allclose(before, after)
    np.testing.assert_allclose(after, expected, rtol=1e-5, atol=1e-6)
    # A copy, not a view: editing the dict does not touch the network.
    key = next(iter(weights))
    weights[key][...] = 0
    assert not np.all(learner.get_weights()[key] == 0)


def test_set_weights_names_missing_and_wrong_shaped_keys():
    policy = Policy(MODEL, SHAPE)
    weights = policy.get_weights()
    key = next(iter(weights))
    with pytest.raises(LearnerError, match="missing keys"):
        policy.set_weights({k: v for k, v in weights.items() if k != key})
    with pytest.raises(LearnerError, match="expected shape"):
        policy.set_weights({**weights, key: np.zeros(3, np.float32)})


def test_initial_weights_depend_on_the_seed_only_and_leave_torch_rng_alone():
    torch.manual_seed(123)
    expected_next = torch.rand(1)
    torch.manual_seed(123)
    a = A2CLearner(MODEL, A2CConfig(bf16=False), SHAPE, seed=5)
    assert torch.rand(1) == expected_next
    b = A2CLearner(MODEL, A2CConfig(bf16=False), SHAPE, seed=5)
    c = A2CLearner(MODEL, A2CConfig(bf16=False), SHAPE, seed=6)
    assert weights_equal(a.get_weights(), b.get_weights())
    assert not weights_equal(a.get_weights(), c.get_weights())


# ---------------------------------------------------------------- learner


def test_update_reports_the_contract_keys():
    learner = A2CLearner(MODEL, A2CConfig(bf16=False), SHAPE, seed=0)
    batch = make_batch(np.random.default_rng(0), inactive_p=0.3)
    stats = learner.update(batch)
    for key in ("policy_loss", "value_loss", "entropy", "grad_norm", "samples", "samples_per_s"):
        assert key in stats and np.isfinite(stats[key])
    assert stats["samples"] == int(batch.active.sum())
    assert 0 < stats["entropy"] <= np.log(9) + 1e-6
    assert stats["skipped"] is False and learner.updates == 1
    # the stats go into the updates table as they are
    rows = validate_rows("updates", [{**stats, "run_id": "r", "generation": 0, "member_id": 0, "update": 0}])
    assert rows[0]["samples"] == stats["samples"]


@pytest.mark.parametrize("coefficients", [dict(value_coef=0.0, entropy_coef=0.0), {}])
def test_a_large_advantage_on_one_action_raises_its_probability(coefficients):
    """One observation, every action taken equally often, return 10 for action 3 and 0 otherwise: one
    step must raise pi(3 | o) more than any other action's probability. With the value and entropy
    terms off this is the policy gradient alone; with the defaults the policy term still dominates."""
    rng = np.random.default_rng(1)
    batch = make_batch(rng, horizon=2, batch=18, done_p=1.0)  # every step its own episode: R = r
    batch.images[:] = batch.images[0, 0]
    batch.vectors[:] = batch.vectors[0, 0]
    batch.actions[:] = np.arange(36).reshape(2, 18) % 9
    batch.rewards[:] = np.where(batch.actions == 3, 10.0, 0.0)
    learner = A2CLearner(MODEL, A2CConfig(bf16=False, **coefficients), SHAPE, seed=0)
    before = learner.policy.probabilities(batch.images[0, :1], batch.vectors[0, :1])[0][0]
    learner.update(batch)
    after = learner.policy.probabilities(batch.images[0, :1], batch.vectors[0, :1])[0][0]
    change = after - before
    assert change[3] > 0 and np.argmax(change) == 3


def test_inactive_samples_change_nothing():
    rng = np.random.default_rng(2)
    batch = make_batch(rng, horizon=8, batch=6, done_p=0.0)
    # Agent 1 reaches its goal at step 3 and sits there; agent 4 is never ours; agent 5 stops being
    # active at step 6 without a done flag (a producer's slip), which must not leak either.
    batch.dones[3, 1] = True
    batch.active[4:, 1] = False
    batch.active[:, 4] = False
    batch.active[6:, 5] = False
    batch.bootstrap_active[[1, 4, 5]] = False
    other = clone(batch)
    inactive = ~other.active
    other.rewards[inactive] = 1e6
    other.actions[inactive] = (other.actions[inactive] + 1) % 9
    other.images[inactive] = 5.0
    other.vectors[inactive] = -5.0
    other.bootstrap_images[[1, 4, 5]] = 7.0
    first = A2CLearner(MODEL, A2CConfig(bf16=False), SHAPE, seed=0)
    second = A2CLearner(MODEL, A2CConfig(bf16=False), SHAPE, seed=0)
    np.testing.assert_array_equal(first.compute_returns(batch)[batch.active],
                                  second.compute_returns(other)[batch.active])
    stats_a, stats_b = first.update(batch), second.update(other)
    for key in ("policy_loss", "value_loss", "entropy", "grad_norm"):
        assert stats_a[key] == stats_b[key]
    assert weights_equal(first.get_weights(), second.get_weights())
    # ...whereas changing an active reward does change the update.
    third = A2CLearner(MODEL, A2CConfig(bf16=False), SHAPE, seed=0)
    changed = clone(batch)
    changed.rewards[0, 0] += 1.0
    assert third.update(changed)["value_loss"] != stats_a["value_loss"]


def test_returns_use_the_bootstrap_value_only_where_active():
    batch = make_batch(np.random.default_rng(3), horizon=3, batch=4, done_p=0.0)
    batch.bootstrap_active[:] = [True, False, True, False]
    learner = A2CLearner(MODEL, A2CConfig(bf16=False, gamma=0.9, reward_scale=1.0), SHAPE, seed=0)
    returns = learner.compute_returns(batch)
    _, values = learner.policy.probabilities(batch.bootstrap_images, batch.bootstrap_vectors)
    bootstrap = np.where(batch.bootstrap_active, values, 0.0)
    # atol: the learner's bootstrap forward runs on a different batch size (other conv kernels)
    np.testing.assert_allclose(returns, nstep_returns(batch.rewards, batch.dones, bootstrap, 0.9), atol=1e-5)
    np.testing.assert_allclose(returns[2, 1], batch.rewards[2, 1], rtol=1e-6)


def test_returns_do_not_flow_across_an_inactive_gap():
    """A return flows from t + 1 into t only when step t + 1 is active, so a slot that comes back after
    an inactive stretch (without a done flag) does not pass later rewards back to its earlier steps."""
    batch = make_batch(np.random.default_rng(11), horizon=6, batch=2, done_p=0.0)
    batch.active[3:5, 0] = False
    batch.rewards[5, 0] = 100.0
    learner = A2CLearner(MODEL, A2CConfig(bf16=False, gamma=0.9, reward_scale=1.0), SHAPE, seed=0)
    returns = learner.compute_returns(batch)
    assert returns[2, 0] == pytest.approx(batch.rewards[2, 0])
    assert returns[1, 0] == pytest.approx(batch.rewards[1, 0] + 0.9 * batch.rewards[2, 0])
    assert returns[2, 1] != pytest.approx(batch.rewards[2, 1])  # the active agent still bootstraps


def test_a_batch_without_active_samples_is_skipped():
    learner = A2CLearner(MODEL, A2CConfig(bf16=False), SHAPE, seed=0)
    batch = make_batch(np.random.default_rng(4))
    batch.active[:] = False
    before = learner.get_weights()
    stats = learner.update(batch)
    assert stats["skipped"] is True and stats["samples"] == 0
    assert weights_equal(before, learner.get_weights()) and learner.updates == 0


def test_gradients_are_clipped_to_max_grad_norm():
    learner = A2CLearner(MODEL, A2CConfig(bf16=False, max_grad_norm=1e-3), SHAPE, seed=0)
    batch = make_batch(np.random.default_rng(5))
    batch.rewards *= 100
    stats = learner.update(batch)
    clipped = torch.nn.utils.get_total_norm([p.grad for p in learner.model.parameters()])
    assert stats["grad_norm"] > 1e-3
    assert float(clipped) <= 1e-3 * 1.01


def test_malformed_batches_name_the_field():
    learner = A2CLearner(MODEL, A2CConfig(bf16=False), SHAPE, seed=0)
    batch = make_batch(np.random.default_rng(6))
    bad = clone(batch)
    bad.rewards = bad.rewards.astype(np.float64)
    with pytest.raises(LearnerError, match="rewards.*float32"):
        learner.update(bad)
    bad = clone(batch)
    bad.actions[0, 0] = 9
    with pytest.raises(LearnerError, match="actions"):
        learner.update(bad)
    bad = clone(batch)
    bad.bootstrap_active = bad.bootstrap_active[:-1]
    with pytest.raises(LearnerError, match="bootstrap_active"):
        learner.update(bad)


def test_state_dict_round_trip_continues_identically_and_reset_clears_adam():
    rng = np.random.default_rng(7)
    batches = [make_batch(rng) for _ in range(3)]
    source = A2CLearner(MODEL, A2CConfig(bf16=False), SHAPE, seed=0)
    source.update(batches[0])
    target = A2CLearner(MODEL, A2CConfig(bf16=False), SHAPE, seed=1)
    target.load_state_dict(source.state_dict())
    assert weights_equal(source.get_weights(), target.get_weights()) and target.updates == 1
    for batch in batches[1:]:
        assert source.update(batch)["policy_loss"] == target.update(batch)["policy_loss"]
    assert weights_equal(source.get_weights(), target.get_weights())
    target.reset_optimizer()
    assert len(target.optimizer.state) == 0
    with pytest.raises(LearnerError):
        target.load_state_dict({"model": {}})


@pytest.mark.skipif(not bf16_supported(), reason="this CPU has no native bf16")
def test_bf16_autocast_is_close_to_fp32():
    """Tolerance: bf16 keeps 8 mantissa bits (~0.4 % per rounding); through 10 layers we accept 5 % on
    the losses, 10 % on the gradient norm, and a cosine similarity of at least 0.99 between gradients."""
    batch = make_batch(np.random.default_rng(8), horizon=8, batch=16)
    learners = {bf16: A2CLearner(MODEL, A2CConfig(bf16=bf16), SHAPE, seed=0) for bf16 in (False, True)}
    assert learners[True].bf16 and not learners[False].bf16
    terms, grads = {}, {}
    for bf16, learner in learners.items():
        loss, terms[bf16] = learner.losses(batch)
        learner.model.zero_grad()
        loss.backward()
        grads[bf16] = torch.cat([p.grad.flatten() for p in learner.model.parameters()])
    for key in ("policy_loss", "value_loss", "entropy"):
        torch.testing.assert_close(terms[True][key], terms[False][key], rtol=0.05, atol=1e-3)
    cosine = torch.nn.functional.cosine_similarity(grads[True], grads[False], dim=0)
    assert cosine > 0.99
    assert abs(grads[True].norm() / grads[False].norm() - 1) < 0.1


@pytest.mark.parametrize("native", [False, True])
def test_bf16_true_and_auto_follow_the_cpu_and_only_true_reports_a_fallback(monkeypatch, native):
    """'auto' and true take bf16 exactly where it is native; where it is not, both train in fp32 and only an
    explicit true is flagged (the member prints a warning for it). false never takes bf16."""
    import mapper_pbt.learning.learner as learner_module

    monkeypatch.setattr(learner_module, "bf16_supported", lambda: native)
    for asked, fallback in ((True, not native), ("auto", False), (False, False)):
        learner = A2CLearner(MODEL, A2CConfig(bf16=asked), SHAPE, seed=0)
        assert learner.bf16 is (native and asked is not False), asked
        assert learner.policy.bf16 is learner.bf16, asked
        assert learner.bf16_fallback is fallback, asked
    if not native:  # fp32 after a fallback still trains
        assert np.isfinite(learner.update(make_batch(np.random.default_rng(9)))["policy_loss"])


def test_bf16_accepts_true_false_and_auto_only():
    assert A2CConfig(bf16="auto").bf16 == "auto"
    with pytest.raises(ValueError, match="bf16"):
        A2CConfig(bf16="fast")


@pytest.mark.parametrize("bf16", [False, True])
def test_learns_a_contextless_bandit(bf16):
    """Reward 1 for action 3 from any observation, 0 otherwise: the policy must come to prefer it.
    (A 7 x 7 view for speed; 6 of 6 seeds reach > 0.99 in 120 updates, the bound is 0.9.)"""
    if bf16 and not bf16_supported():
        pytest.skip("this CPU has no native bf16")
    rng = np.random.default_rng(10)
    shape = (3, 7, 7)
    learner = A2CLearner(MODEL, A2CConfig(lr=3e-3, bf16=bf16, reward_scale=1.0), shape, seed=0)
    horizon, width = 4, 32
    for _ in range(120):
        batch = make_batch(rng, horizon=horizon, batch=width, done_p=1.0, shape=shape)
        flat_images = batch.images.reshape(-1, *shape)
        actions, _ = learner.policy.act(flat_images, batch.vectors.reshape(-1, 3), rng)
        batch.actions = actions.reshape(horizon, width)
        batch.rewards = (batch.actions == 3).astype(np.float32)
        learner.update(batch)
    test = make_batch(rng, horizon=1, batch=64, shape=shape)
    probs, values = learner.policy.probabilities(test.images[0], test.vectors[0])
    assert probs[:, 3].mean() > 0.9
    assert values.mean() > 0.5  # the critic has learned the reward is positive (it is still noisy)


def test_reward_scale_scales_the_value_targets_only():
    batch = make_batch(np.random.default_rng(4), horizon=4, batch=3, done_p=1.0)
    plain = A2CLearner(MODEL, A2CConfig(bf16=False, reward_scale=1.0), SHAPE, seed=0).compute_returns(batch)
    scaled = A2CLearner(MODEL, A2CConfig(bf16=False, reward_scale=0.1), SHAPE, seed=0).compute_returns(batch)
    np.testing.assert_allclose(scaled, 0.1 * plain, rtol=1e-6)  # all episodes end in the batch: no bootstrap


def test_normalised_advantages_are_standardised_over_the_active_samples():
    import torch

    batch = make_batch(np.random.default_rng(8), horizon=4, batch=6, done_p=0.5)
    learner = A2CLearner(MODEL, A2CConfig(bf16=False, normalize_advantage=True, channels_last=False), SHAPE, seed=0)
    _, terms = learner.losses(batch)
    flat = np.flatnonzero(batch.active.reshape(-1))
    target = learner.compute_returns(batch).reshape(-1)[flat]
    images = batch.images.reshape(-1, *SHAPE)[flat]
    probs, values = learner.policy.probabilities(images, batch.vectors.reshape(-1, 3)[flat])
    advantage = torch.tensor(target - values)
    advantage = ((advantage - advantage.mean()) / (advantage.std() + 1e-8)).numpy()
    chosen = np.log(probs[np.arange(len(flat)), batch.actions.reshape(-1)[flat]])
    assert float(terms["policy_loss"]) == pytest.approx(-(chosen * advantage).mean(), abs=1e-4)


def test_act_on_rows_gives_those_rows_the_full_calls_actions_and_takes_the_same_draws():
    policy = Policy(ModelConfig(), seed=3)
    data = np.random.default_rng(0)
    images = data.uniform(-1, 1, (7, 3, 15, 15)).astype(np.float32)
    vectors = data.uniform(-1, 1, (7, 3)).astype(np.float32)
    rows = np.array([True, False, True, True, False, False, True])
    for greedy in (False, True):
        full_rng, rows_rng = np.random.default_rng(5), np.random.default_rng(5)
        full, full_values = policy.act(images, vectors, full_rng, greedy=greedy)
        some, some_values = policy.act(images, vectors, rows_rng, greedy=greedy, rows=rows)
        np.testing.assert_array_equal(some[rows], full[rows])
        np.testing.assert_allclose(some_values[rows], full_values[rows], rtol=1e-5, atol=1e-6)
        assert (some[~rows] == 0).all() and (some_values[~rows] == 0).all()
        assert full_rng.random() == rows_rng.random()
    none, _ = policy.act(images, vectors, np.random.default_rng(5), rows=np.zeros(7, dtype=bool))
    assert (none == 0).all()
    with pytest.raises(LearnerError, match=r"rows: expected a bool mask of shape \(7,\)"):
        policy.act(images, vectors, np.random.default_rng(5), rows=np.ones(6, dtype=bool))


def test_critic_warmup_trains_the_value_head_alone_then_everything():
    rng = np.random.default_rng(3)
    batches = [make_batch(rng) for _ in range(3)]
    learner = A2CLearner(MODEL, A2CConfig(bf16=False, critic_warmup_updates=2), SHAPE, seed=0)
    plain = A2CLearner(MODEL, A2CConfig(bf16=False), SHAPE, seed=0)
    start = learner.get_weights()
    critic = {name for name in start if name.startswith("value_head.")}
    assert critic and critic != set(start)
    for batch in batches[:2]:
        assert learner.critic_warmup
        stats = learner.update(clone(batch))
        assert not stats["skipped"]
        now = learner.get_weights()
        assert all(np.array_equal(now[k], start[k]) for k in start if k not in critic)  # the policy is untouched
    assert any(not np.array_equal(now[k], start[k]) for k in critic)  # ... and the critic moved
    # The warm-up's loss is the squared error alone: its gradient on the critic is that of (R - V)^2.
    loss, terms = plain.losses(clone(batches[0]), critic_only=True)
    assert float(loss.detach()) == pytest.approx(float(terms["value_loss"]))
    assert not learner.critic_warmup
    learner.update(clone(batches[2]))
    after = learner.get_weights()
    assert any(not np.array_equal(after[k], now[k]) for k in after if k not in critic)  # then all of it learns
    # The count travels with the learner's state: a resumed learner does not warm up again.
    resumed = A2CLearner(MODEL, A2CConfig(bf16=False, critic_warmup_updates=2), SHAPE, seed=1)
    resumed.load_state_dict(learner.state_dict())
    assert not resumed.critic_warmup


def test_masked_moves_are_never_sampled_and_the_update_stays_finite():
    from mapper_pbt.learning.model import MASKED_LOGIT

    rng = np.random.default_rng(5)
    learner = A2CLearner(ModelConfig(mask_blocked_moves=True), A2CConfig(bf16=False), SHAPE, seed=0)
    batch = make_batch(rng, horizon=4, batch=64)
    images = batch.images.reshape(-1, *SHAPE)
    images[:, 0, 6:9, 6:9] = np.where(rng.random((len(images), 3, 3)) < 0.4, -1.0, 1.0)
    images[:, 0, 7, 7] = 0.5  # the agent itself
    logits, _ = learner.policy._forward(images, batch.vectors.reshape(-1, 3))
    blocked = logits == MASKED_LOGIT
    assert blocked.any() and not blocked[:, 0].any()
    for _ in range(20):
        actions, _ = learner.policy.act(images, batch.vectors.reshape(-1, 3), rng)
        assert not blocked[np.arange(len(actions)), actions].any()
    batch.actions[:] = learner.policy.act(images, batch.vectors.reshape(-1, 3), rng)[0].reshape(batch.actions.shape)
    stats = learner.update(batch)
    assert not stats["skipped"] and np.isfinite([stats["policy_loss"], stats["entropy"]]).all()


def _random_batch(rng: np.random.Generator, horizon: int, size: int, collisions: bool = True) -> RolloutBatch:
    batch = RolloutBatch.zeros(horizon, size, (3, 5, 5), 3)
    for name in RolloutBatch.TIME_FIELDS + RolloutBatch.BOOTSTRAP_FIELDS:
        array = getattr(batch, name)
        array[...] = rng.integers(0, 2, array.shape).astype(array.dtype) if array.dtype == bool else \
            rng.integers(0, 9, array.shape).astype(array.dtype)
    batch.collisions[...] = rng.integers(0, 4, batch.collisions.shape)
    if not collisions:
        batch.collisions = None
    return batch


def test_a_batch_pads_joins_cuts_and_copies_field_by_field_as_its_arrays_would():
    """RolloutBatch's own operations against numpy on each field, written out: padding appends inactive, done
    steps; joining puts agents side by side (bootstrap along their only axis); cutting keeps the first steps;
    a copy owns its arrays; nbytes counts every array, collision codes included."""
    rng = np.random.default_rng(0)
    a, b = _random_batch(rng, 3, 2), _random_batch(rng, 5, 4)
    joined = RolloutBatch.concat([a, b])
    assert joined.horizon == 5 and joined.batch_size == 6
    np.testing.assert_array_equal(joined.images[:3, :2], a.images)
    assert not joined.active[3:, :2].any() and joined.dones[3:, :2].all() and (joined.rewards[3:, :2] == 0).all()
    assert (joined.collisions[3:, :2] == 0).all()
    np.testing.assert_array_equal(joined.actions[:, 2:], b.actions)
    np.testing.assert_array_equal(joined.bootstrap_vectors, np.concatenate([a.bootstrap_vectors, b.bootstrap_vectors]))
    joined.validate((3, 5, 5), 9)
    assert RolloutBatch.concat([a]) is a and a.padded(3) is a
    assert RolloutBatch.concat([a, _random_batch(rng, 3, 1, collisions=False)]).collisions is None
    cut = b.truncated(2)
    np.testing.assert_array_equal(cut.rewards, b.rewards[:2])
    assert cut.collisions.shape == (2, 4) and cut.bootstrap_images is b.bootstrap_images
    copy = b.copy()
    assert all(not np.shares_memory(getattr(copy, n), getattr(b, n))
               for n in RolloutBatch.TIME_FIELDS + RolloutBatch.BOOTSTRAP_FIELDS + ("collisions",))
    fields = [getattr(b, n) for n in RolloutBatch.TIME_FIELDS + RolloutBatch.BOOTSTRAP_FIELDS]
    assert b.nbytes == sum(x.nbytes for x in fields) + b.collisions.nbytes


@pytest.mark.parametrize("a2c", [
    dict(),                                                                   # the stable recipe, n-step
    dict(recipe="paper", returns="monte_carlo", value_coef=0.001, entropy_reduction="episode_sum"),  # the code's
    dict(critic_warmup_updates=1),                                            # the value head alone
])
def test_an_update_in_chunks_is_the_one_pass_update(a2c):
    """a2c.update_chunk: a batch of 300 active samples in chunks of 64 moves the weights as one pass over it does
    (the gradients add up; the advantages are standardised over the whole batch), and reports the same terms; a
    batch no larger than the chunk takes the one-pass path itself, bit for bit."""
    rng = np.random.default_rng(11)
    batch = make_batch(rng, horizon=12, batch=30, done_p=0.15, inactive_p=0.15)
    assert int(batch.active.sum()) > 4 * 64
    one = A2CLearner(MODEL, A2CConfig(bf16=False, **a2c), SHAPE, seed=0)
    chunked = A2CLearner(MODEL, A2CConfig(bf16=False, update_chunk=64, **a2c), SHAPE, seed=0)
    for _ in range(2):  # the second update starts from Adam moments the first left
        expected, got = one.update(clone(batch)), chunked.update(clone(batch))
        for name in ("policy_loss", "value_loss", "entropy", "return_mean", "value_mean", "grad_norm"):
            assert got[name] == pytest.approx(expected[name], rel=1e-4, abs=1e-6), name
        assert got["samples"] == expected["samples"]
        a, b = one.get_weights(), chunked.get_weights()
        for name in a:
            np.testing.assert_allclose(b[name], a[name], rtol=1e-4, atol=1e-6, err_msg=name)
    small = make_batch(rng, horizon=4, batch=10)  # 40 samples: under the chunk, the one-pass path
    one = A2CLearner(MODEL, A2CConfig(bf16=False, **a2c), SHAPE, seed=0)
    chunked = A2CLearner(MODEL, A2CConfig(bf16=False, update_chunk=64, **a2c), SHAPE, seed=0)
    assert one.update(clone(small)) | {"samples_per_s": 0, "update_s": 0} \
        == chunked.update(clone(small)) | {"samples_per_s": 0, "update_s": 0}
    assert weights_equal(one.get_weights(), chunked.get_weights())


def test_update_chunk_refuses_a_chunk_too_small_to_be_meant():
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match="update_chunk"):
        A2CConfig(update_chunk=8)
