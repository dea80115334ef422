"""interaction 'shared', the paper's population: every world holds every member's agents (slot k belongs to
member k mod N), all act with their members' current weights, and each member learns only from its own
slots. In one process over LocalHandles, against an oracle recorded at the worlds themselves."""

import numpy as np
import pytest

from mapper_pbt import results
from mapper_pbt.config import load_config
from mapper_pbt.errors import ConfigError
from mapper_pbt.learning.returns import nstep_returns_reference
from mapper_pbt.population.coordinator import Coordinator
from mapper_pbt.population.local import LocalHandle
from mapper_pbt.population.member import Member, member_seed
from mapper_pbt.population.rollout import RolloutError, RolloutWorker
from mapper_pbt.world.views import EpisodeMetrics

TINY = ["env.world.time_limit=16", "a2c.n_steps=8", "evolution.interval_episodes=3",
        "population.worlds_per_worker=2", "population.interaction=shared", "population.size=2",
        'curriculum=[{name: tiny, world: {map: "20_20", num_agents: 4, num_dynamic: 2, goal_range: 5}}]',
        "run.max_generations=2"]


def shared_run(tmp_path, *overrides):
    config = load_config(None, [*TINY, *overrides])
    members = {i: Member(i, config, tmp_path, "run", member_seed(config.run.seed, i))
               for i in range(config.population.size)}
    # Spies at the two ends: what every host's worlds were given (images before the step, the actions of
    # every slot) and what every learner was asked to update on.
    seen: dict[int, list] = {i: [] for i in members}
    learned: dict[int, list] = {i: [] for i in members}
    for host, member in members.items():
        world = member.rollouts.worker.world
        step = world.step

        def recording_step(actions, world=world, step=step, host=host):
            seen[host].append((world.images.copy(), np.array(actions).copy()))
            return step(actions)

        world.step = recording_step
        update = member.learner.update

        def recording_update(batch, update=update, member_id=host):
            learned[member_id].append(batch)
            return update(batch)

        member.learner.update = recording_update
    handles = {i: LocalHandle(m, f"member-{i}") for i, m in members.items()}
    coordinator = Coordinator(config, tmp_path, "run", config.run.seed, members=handles)
    summaries = [coordinator.step() for _ in range(2)]
    for handle in handles.values():
        handle.shutdown()
    return config, members, seen, learned, summaries


def test_each_member_updates_on_exactly_its_own_slots_of_every_world(tmp_path):
    config, members, seen, learned, summaries = shared_run(tmp_path)
    assert all(not s.failures for s in summaries) and summaries[-1].done
    size, agents, worlds = 2, 4, config.population.worlds_per_worker
    horizon = config.a2c.n_steps
    rounds = len(learned[0])
    assert rounds == len(learned[1]) and rounds * horizon == len(seen[0]) == len(seen[1])
    for member_id in members:
        slots = [k for k in range(agents) if k % size == member_id]  # slot k belongs to member k mod N
        flat = np.array([b * agents + k for b in range(worlds) for k in slots])
        for r, batch in enumerate(learned[member_id]):
            # The batch is the member's slots of host 0's worlds, then of host 1's, side by side.
            assert batch.batch_size == size * flat.size
            for t in range(horizon):
                images = np.concatenate([seen[h][r * horizon + t][0][flat] for h in sorted(members)])
                actions = np.concatenate([seen[h][r * horizon + t][1][flat] for h in sorted(members)])
                np.testing.assert_array_equal(batch.images[t], images)
                np.testing.assert_array_equal(batch.actions[t], actions)
    updates = results.read(tmp_path, "updates")
    assert (updates.policy_lag == 0).all()  # every agent acted with its member's latest weights
    episodes = results.read(tmp_path, "episodes")
    # One row per member per world-episode, with the same worlds' success for both members.
    counts = episodes.groupby(["generation", "member_id"]).size().unstack()
    assert (counts[0] == counts[1]).all() and (counts >= 3).all().all()


def test_refreshing_other_members_weights_every_r_rounds_bounds_the_lag_by_r_minus_1(tmp_path):
    *_, summaries = shared_run(tmp_path, "population.shared_weight_refresh=2")
    assert all(not s.failures for s in summaries)
    lag = results.read(tmp_path, "updates").policy_lag
    assert lag.max() == 1 and lag.min() == 0  # a member's own slots on other hosts act 0 or 1 update late


def test_episode_return_and_own_success_are_the_members_own_slots():
    config = load_config(None, TINY)
    worker = RolloutWorker(config.stage_env(0), 2, 5, config.model, config.a2c, shared=(1, 2))
    metrics = EpisodeMetrics(world=0, seed=0, episode=0, steps=9, num_agents=4, success_rate=0.5,
                             all_success=False, collision_rate=0.0, collisions_static=0, collisions_agent=0,
                             collisions_dynamic=0, makespan=9, sum_of_costs=30, extra_time_ratio=0.0,
                             mean_return=0.0, returns=np.array([1.0, 2.0, 3.0, 6.0]),
                             done=np.array([True, False, True, True]))
    rows = [worker.episode_row(metrics, group) for group in worker.groups]
    assert [row["return"] for row in rows] == [2.0, 4.0]  # member 0: slots 0, 2; member 1: slots 1, 3
    assert [row["own_success_rate"] for row in rows] == [1.0, 0.5]
    assert all(row["success_rate"] == 0.5 for row in rows)  # the world's, as in mixed


def test_shared_config_errors_name_the_field():
    assert load_config(None, [*TINY, "population.size=5"]).population.size == 5  # worlds draw their members
    with pytest.raises(ConfigError, match="num_rollout_workers = 2"):
        load_config(None, [*TINY, "population.num_rollout_workers=2"])
    with pytest.raises(RolloutError, match="no weights yet"):
        config = load_config(None, TINY)
        RolloutWorker(config.stage_env(0), 1, 0, config.model, config.a2c, shared=(0, 2)).sample_shared(2)


def test_a_member_that_fails_mid_generation_rolls_everyone_back_and_the_generation_runs_again(tmp_path):
    config = load_config(None, [*TINY, "run.max_generations=2"])
    members = {i: Member(i, config, tmp_path, "run", member_seed(config.run.seed, i)) for i in range(2)}
    learn = members[1].shared_learn
    calls = {"n": 0}

    def failing_once(*args):
        calls["n"] += 1
        if calls["n"] == 2:  # the second round of generation 0
            raise RuntimeError("member 1 broke")
        return learn(*args)

    members[1].shared_learn = failing_once
    handles = {i: LocalHandle(m) for i, m in members.items()}
    coordinator = Coordinator(config, tmp_path, "run", 0, members=handles)
    first, second = coordinator.step(), coordinator.step()
    for handle in handles.values():
        handle.shutdown()
    assert not first.failures and not second.failures
    assert first.shared_attempts == 2 and second.shared_attempts == 1
    episodes = results.read(tmp_path, "episodes")
    assert not episodes.duplicated(["member_id", "episode"]).any()
    for member_id in (0, 1):
        own = episodes[episodes.member_id == member_id].sort_values("episode")
        assert own.episode.tolist() == list(range(len(own)))  # counters rolled back with the rows
    updates = results.read(tmp_path, "updates")
    assert not updates.duplicated(["member_id", "update"]).any()
    assert sorted(set(results.read(tmp_path, "selection").generation)) == [0, 1]


def _shared_generations(run_dir, config, restart_after_end=None):
    members = {i: Member(i, config, run_dir, "run", member_seed(config.run.seed, i)) for i in range(2)}
    handles = {i: LocalHandle(m) for i, m in members.items()}
    if restart_after_end is not None:
        end = members[restart_after_end].shared_end

        def lost_answer(generation, stopped=False):
            # The member ends generation 0, then its process is lost before the answer returns; Ray retries the
            # call on the restarted actor, which reloads its files (the trained state and the report with it).
            end(generation, stopped)
            if generation != 0:
                return end(generation, stopped)
            restarted = Member(restart_after_end, config, run_dir, "run",
                               member_seed(config.run.seed, restart_after_end))
            handles[restart_after_end].target = restarted
            return restarted.shared_end(generation, stopped)

        members[restart_after_end].shared_end = lost_answer
    coordinator = Coordinator(config, run_dir, "run", 0, members=handles)
    summaries = [coordinator.step(), coordinator.step()]
    for handle in handles.values():
        handle.shutdown()
    return summaries


def test_a_shared_member_lost_after_ending_its_generation_answers_the_retry_with_the_same_report(tmp_path):
    from mapper_pbt.results.compare import COMPARED_TABLES, compare_runs

    config = load_config(None, [*TINY, "run.max_generations=2"])
    plain = _shared_generations(tmp_path / "plain", config)
    lost = _shared_generations(tmp_path / "lost", config, restart_after_end=1)
    assert [s.shared_attempts for s in lost] == [1, 1] and not any(s.failures for s in lost)
    assert lost[0].reports[1].restored_generation == 0
    assert lost[0].reports[1].accumulated_return == plain[0].reports[1].accumulated_return
    report = compare_runs(str(tmp_path / "plain"), str(tmp_path / "lost"), COMPARED_TABLES)
    assert report.same, report.describe()


def test_monte_carlo_plays_one_whole_episode_per_world_with_no_bootstrap():
    config = load_config(None, ["a2c.returns=monte_carlo", "env.world.time_limit=12",
                                'curriculum=[{name: t, world: {map: "20_20", num_agents: 3, num_dynamic: 2, '
                                'goal_range: 4}}]'])
    worker = RolloutWorker(config.stage_env(0), 3, 2, config.model, config.a2c)
    for _ in range(2):
        batch, episodes = worker.sample(None)
        assert sorted(row["world"] for row in episodes) == [0, 1, 2]  # each world's episode, once
        assert batch.horizon <= 12 and not batch.bootstrap_active.any()
        # Every agent's last active step is done: the return never flows past an episode.
        active = batch.active
        for b in range(batch.batch_size):
            steps = np.flatnonzero(active[:, b])
            assert steps.size and batch.dones[steps[-1], b]
            assert not active[steps[-1] + 1:, b].any()
        returns = nstep_returns_reference(np.where(active, batch.rewards, 0.0), batch.dones,
                                          np.zeros(batch.batch_size), 0.99)
        first = returns[0]  # the discounted return of the whole episode from its first step
        assert np.isfinite(first).all()
