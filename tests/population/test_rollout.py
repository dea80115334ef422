"""RolloutWorker: batch shapes, the active / done masks against an independent oracle, mixed interaction."""

import numpy as np
import pytest

from mapper_pbt.config import load_config
from mapper_pbt.learning.learner import RolloutBatch
from mapper_pbt.population.rollout import LocalRollouts, RolloutError, RolloutWorker, opponent_count


def tiny_config(*overrides):
    return load_config(None, ["env.world.time_limit=16",
                              'curriculum=[{name: tiny, world: {map: "20_20", num_agents: 2, num_dynamic: 2, '
                              'goal_range: 5}}]', *overrides])


def worker(config, num_worlds=2, seed=0, **kwargs):
    return RolloutWorker(config.stage_env(0), num_worlds, seed, config.model, config.a2c, **kwargs)


def test_batch_shapes_and_dtypes():
    config = tiny_config()
    batch, _ = worker(config).sample(8)
    assert isinstance(batch, RolloutBatch)
    assert batch.images.shape == (8, 4, 3, 15, 15) and batch.images.dtype == np.float32
    assert batch.vectors.shape == (8, 4, 3)
    assert batch.actions.shape == batch.rewards.shape == batch.dones.shape == batch.active.shape == (8, 4)
    assert batch.bootstrap_images.shape == (4, 3, 15, 15) and batch.bootstrap_active.shape == (4,)
    batch.validate((3, 15, 15), 9)
    assert (batch.actions >= 0).all() and (batch.actions <= 8).all()


def test_first_observation_matches_world():
    config = tiny_config()
    w = worker(config)
    w.world.reset()
    w._started = True
    images = w.world.images.copy()
    batch, _ = w.sample(1)
    np.testing.assert_array_equal(batch.images[0], images)


def test_done_agents_are_inactive_until_their_world_resets():
    # Short goal range and a long horizon: agents arrive, rest on their goal, and episodes end and reset.
    config = load_config(None, ["env.world.time_limit=30",
                                'curriculum=[{name: tiny, world: {map: "20_20", num_agents: 2, num_dynamic: 0, '
                                'goal_range: 2}}]'])
    w = worker(config, num_worlds=3, seed=4)
    agents = w.world.num_agents
    resting = np.zeros(w.batch_size, dtype=bool)  # the oracle: reached the goal earlier in this episode
    inactive_seen = episodes_seen = 0
    for _ in range(6):
        batch, episodes = w.sample(20)
        episodes_seen += len(episodes)
        for t in range(batch.horizon):
            np.testing.assert_array_equal(batch.active[t], ~resting, err_msg=f"step {t}")
            inactive_seen += int((~batch.active[t]).sum())
            # A resting agent never gets done again (no return flows through it).
            assert not (batch.dones[t] & resting).any()
            finished = (resting | batch.dones[t]).reshape(-1, agents).all(axis=1)
            resting = (resting | (batch.dones[t] & batch.active[t])).reshape(-1, agents)
            resting[finished] = False  # that world's episode ended: it reset, every agent acts again
            resting = resting.reshape(-1)
        np.testing.assert_array_equal(batch.bootstrap_active, ~resting)
    assert inactive_seen > 0 and episodes_seen > 0, "the test needs arrivals and episode ends to mean anything"


def test_episode_rows_and_reproducibility():
    config = tiny_config()
    a, b = worker(config, seed=3), worker(config, seed=3)
    rows_a, rows_b = [], []
    for _ in range(2):
        batch_a, new_a = a.sample(8)
        batch_b, new_b = b.sample(8)
        rows_a += new_a
        rows_b += new_b
        np.testing.assert_array_equal(batch_a.actions, batch_b.actions)
        np.testing.assert_array_equal(batch_a.rewards, batch_b.rewards)
    # Each world's first episode ends by step 16 (the time limit); one ending early may start a second.
    assert rows_a == rows_b and len(rows_a) >= 2
    for key in ("return", "success_rate", "all_success", "collision_rate", "steps", "reached_goal"):
        assert key in rows_a[0]
    c = worker(config, seed=4)
    c.sample(8)
    assert not np.array_equal(c.sample(8)[0].actions, batch_a.actions)


def test_state_restores_rng_and_episode_counters():
    config = tiny_config()
    w = worker(config, seed=1)
    w.sample(20)
    state = w.get_state()
    assert state["episode_index"] == [1, 1]
    other = worker(config, seed=99)
    other.set_state(state)
    assert other.world.episode_index.tolist() == [1, 1]
    assert other.rng.random() == w.rng.random()
    with pytest.raises(RolloutError, match="episode_index"):
        other.set_state({**state, "episode_index": [0, 0, 0]})


def test_mixed_interaction_leaves_opponents_out_of_the_batch_and_drives_them_by_the_snapshot():
    config = load_config(None, ["env.world.time_limit=100",
                                'curriculum=[{name: tiny, world: {map: "20_20", num_agents: 4, num_dynamic: 0, '
                                'goal_range: 5}}]'])
    assert opponent_count(4, 0.5) == 2 and opponent_count(1, 0.5) == 0 and opponent_count(4, 0.0) == 0
    w = worker(config, num_worlds=2, mixed_share=0.5)
    assert w.batch_size == 4 and w.own_index.tolist() == [0, 1, 4, 5]
    # A snapshot that always waits: its agents never leave their start cells.
    waiting = w.policy.get_weights()
    last = max(k for k in waiting if k.startswith("policy_head") and k.endswith("bias"))
    waiting[last] = np.full_like(waiting[last], -50.0)
    waiting[last][0] = 50.0
    w.set_opponent_weights(waiting)
    w.world.reset()
    w._started = True
    starts = w.world.agent_pos.copy()
    batch, _ = w.sample(30)
    assert batch.images.shape[1] == 4 and batch.actions.shape == (30, 4)
    np.testing.assert_array_equal(w.world.agent_pos[:, 2:], starts[:, 2:])
    assert (w.world.agent_pos[:, :2] != starts[:, :2]).any()  # the member's own agents do move


def test_bad_arguments_name_the_field():
    config = tiny_config()
    w = worker(config)
    with pytest.raises(RolloutError, match="n_steps = 0"):
        w.sample(0)
    with pytest.raises(RolloutError, match="num_worlds = 0"):
        worker(config, num_worlds=0)
    with pytest.raises(RolloutError, match="mixed_share = 1.5"):
        worker(config, mixed_share=1.5)
    with pytest.raises(RolloutError, match="next_ready"):
        LocalRollouts(w).next_ready()


@pytest.mark.parametrize("interaction", ["self", "mixed", "shared"])
def test_resting_agents_get_no_forward_and_nothing_learned_changes(interaction):
    # The oracle: the same seeded worker evaluating every agent (a2c.infer_resting, the code before issue 7).
    # Agents arrive (goal range 2), so resting agents occur and the two paths' forwards differ in size.
    world = ["env.world.time_limit=30",
             'curriculum=[{name: tiny, world: {map: "20_20", num_agents: 4, num_dynamic: 2, goal_range: 2}}]']
    kwargs = {"mixed": {"mixed_share": 0.5}, "shared": {"shared": (0, 2)}}.get(interaction, {})
    runs = {}
    for infer_resting in (False, True):
        config = load_config(None, [*world, f"a2c.infer_resting={infer_resting}"])
        w = worker(config, num_worlds=3, seed=2, **kwargs)
        if interaction == "shared":
            w.set_member_weights(1, w.policy.get_weights(), 0)
        forwards = []
        for policy in {id(p): p for p in (w.policy, *w.policies.values())}.values():
            original = policy._forward
            def counted(images, vectors, original=original, forwards=forwards):
                forwards.append(len(images))
                return original(images, vectors)

            policy._forward = counted
        pieces = []
        for _ in range(4):
            out = w.sample_shared(15) if interaction == "shared" else [w.sample(15)]
            pieces.append([(RolloutBatch(**{k: np.array(v) for k, v in vars(b).items()}), rows) for b, rows in out])
        runs[infer_resting] = pieces, forwards, w.rng.random()
    (fast, fast_forwards, fast_next), (full, full_forwards, full_next) = runs[False], runs[True]
    inactive = 0
    for fast_round, full_round in zip(fast, full, strict=True):
        for (a, rows_a), (b, rows_b) in zip(fast_round, full_round, strict=True):
            for name in ("images", "vectors", "rewards", "dones", "active", "bootstrap_images",
                         "bootstrap_vectors", "bootstrap_active"):
                np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
            np.testing.assert_array_equal(a.actions[a.active], b.actions[b.active])
            assert rows_a == rows_b
            inactive += int((~a.active).sum())
    assert fast_next == full_next  # the same draws were taken
    assert inactive > 0, "the test needs resting agents to mean anything"
    assert sum(fast_forwards) < sum(full_forwards)  # ... and the fast path evaluated fewer agents


def test_whole_episodes_of_different_lengths_reuse_one_buffer_per_group():
    """Monte-Carlo returns on maps drawn per episode: every episode's time limit differs (its paths), and the
    worker keeps one buffer per group, grown to the longest episode so far, not one per length (which held
    gigabytes per member after an hour of the passage curriculum). Each batch is as long as its episode."""
    config = load_config(None, ["a2c.returns=monte_carlo",
                                'curriculum=[{name: drawn, world: {map: "generate:random?height=8..24&width=8..24'
                                '&density=0.1", map_draw: per_episode, num_agents: 3, num_dynamic: 1, '
                                'time_limit: null}}]'])
    w = worker(config, num_worlds=2)
    limits, horizons = [], []
    for _ in range(8):
        batch, episodes = w.sample(None)
        limits.append(int(w.world.time_limit.max()))
        horizons.append(batch.horizon)
        assert batch.horizon == max(row["steps"] for row in episodes)  # the slowest world's episode
        assert batch.horizon <= limits[-1]
        batch.validate((3, 15, 15), 9)
    assert len(set(limits)) > 2, limits  # the test means something only if lengths differ
    assert len(w._buffers) == 1
    assert next(iter(w._buffers.values())).horizon == max(limits)
