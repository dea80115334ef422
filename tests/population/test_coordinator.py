"""Coordinator in-process over fake members: the selection rule applied, copies for the replaced only,
failing and late members left out, curriculum switching, limits and resume."""

import threading

import numpy as np
import pytest
from runs import scripted_report

from mapper_pbt import results
from mapper_pbt.config import load_config
from mapper_pbt.learning import checkpoint
from mapper_pbt.population.coordinator import Coordinator, CoordinatorError
from mapper_pbt.population.local import LocalHandle
from mapper_pbt.population.selection import select


class FakeMember:
    """Reports a scripted return and success; its 'weights' are one number that selection copies."""

    def __init__(self, member_id, run_dir, returns, success=0.0, fail_at=(), sleep_at=(), sleep_s=0.0):
        self.member_id = member_id
        self.run_dir = run_dir
        self.returns = returns  # generation -> R_i (or one number for every generation)
        self.success = success
        self.fail_at, self.sleep_at, self.sleep_s = set(fail_at), set(sleep_at), sleep_s
        self.weights = float(member_id)
        self.calls = []
        self.stop = threading.Event()
        self.release = threading.Event()  # ends a scripted sleep early

    def run_generation(self, generation, stage_index, wall_time_s=0.0):
        self.calls.append(("run_generation", generation, stage_index))
        if generation in self.fail_at:
            raise RuntimeError(f"member {self.member_id} broke")
        if generation in self.sleep_at:
            self.release.wait(self.sleep_s)
        value = self.returns[generation] if isinstance(self.returns, dict) else self.returns
        return scripted_report(self.member_id, generation, stage_index, float(value), value / 2, self.success, 10,
                               self.stop.is_set())

    def get_state(self):
        self.calls.append(("get_state",))
        return {"weights": self.weights, "from": self.member_id}

    def set_state(self, state):
        self.calls.append(("set_state", state["from"]))
        self.weights = state["weights"]

    def get_weights(self):
        return {"w": np.array([self.weights])}

    def set_opponent_weights(self, weights):
        self.calls.append(("set_opponent_weights", float(weights["w"][0])))

    def save_checkpoint(self, generation):
        return str(checkpoint.save_member(self.run_dir, generation, self.member_id, {"weights": self.weights}))

    def request_stop(self):
        self.stop.set()
        self.release.set()


def make(tmp_path, fakes, *overrides, seed=7):
    config = load_config(None, [f"population.size={len(fakes)}", *overrides])
    handles = {fake.member_id: LocalHandle(fake) for fake in fakes}
    return Coordinator(config, tmp_path, "run", seed, members=handles)


def test_selection_rule_is_applied_and_only_replaced_members_copy(tmp_path):
    returns = [1.0, 2.0, 3.0, 10.0]
    fakes = [FakeMember(i, tmp_path, r) for i, r in enumerate(returns)]
    coordinator = make(tmp_path, fakes, seed=11)
    reference_rng = np.random.Generator(type(coordinator.rng.bit_generator)())
    reference_rng.bit_generator.state = coordinator.rng.bit_generator.state
    expected = select(returns, 2.0, reference_rng)
    summary = coordinator.step()
    assert summary.replaced == expected.replacements and summary.best_member_id == 3
    assert expected.replacements, "seed chosen so that somebody is replaced"
    for fake in fakes:
        copied = ("set_state", 3) in fake.calls
        assert copied == (fake.member_id in expected.replacements)
        assert fake.weights == (3.0 if copied else float(fake.member_id))
    assert sum(("get_state",) in f.calls for f in fakes) == 1  # one state read from the winner, for all
    rows = results.read(tmp_path, "selection")
    assert rows.member_id.tolist() == [0, 1, 2, 3]
    for row, record in zip(rows.itertuples(), expected.records, strict=True):
        assert row.p_replace == pytest.approx(record.p_replace)
        assert row.draw == pytest.approx(record.draw) and row.replaced == record.replaced
        assert row.source_member_id == record.source_member_id and row.best_member_id == 3
    assert (rows.selection_s >= 0).all() and (rows.copy_s > 0).all()
    assert checkpoint.latest_complete(tmp_path) == 0


def test_success_fitness_selects_by_success_and_records_it(tmp_path):
    """evolution.fitness = success: the member with the best return but no success is not the winner, and the
    selection rows carry both the return and the ranked value."""
    fakes = [FakeMember(0, tmp_path, 100.0, success=0.0), FakeMember(1, tmp_path, 1.0, success=0.8),
             FakeMember(2, tmp_path, 2.0, success=0.4)]
    summary = make(tmp_path, fakes, "evolution.fitness=success").step()
    assert summary.best_member_id == 1
    rows = results.read(tmp_path, "selection")
    assert rows.accumulated_return.tolist() == [100.0, 1.0, 2.0]
    assert rows.fitness.tolist() == [0.0, 0.8, 0.4] and set(rows.fitness_kind) == {"success"}
    assert rows.p_replace.iloc[0] == pytest.approx(1 - np.exp(-2.0))  # (0 - 0.8) / 0.8 spread


def test_equal_returns_replace_nobody(tmp_path):
    fakes = [FakeMember(i, tmp_path, 5.0) for i in range(3)]
    summary = make(tmp_path, fakes).step()
    assert summary.replaced == {}
    assert not any(call[0] == "set_state" for fake in fakes for call in fake.calls)


def test_a_member_that_raises_or_is_late_is_left_out_and_the_run_goes_on(tmp_path):
    fakes = [FakeMember(0, tmp_path, {0: 1.0, 1: 1.0}),
             FakeMember(1, tmp_path, {0: 9.0, 1: 9.0}, fail_at={0}),
             FakeMember(2, tmp_path, {0: 5.0, 1: 5.0}, sleep_at={0}, sleep_s=3.0),
             FakeMember(3, tmp_path, {0: 3.0, 1: 3.0})]
    coordinator = make(tmp_path, fakes, "population.member_timeout_s=0.5", "run.max_generations=2")
    first = coordinator.step()
    # "no answer" for member 2: the coordinator went on at the timeout instead of waiting for its 3 s sleep.
    assert sorted(first.failures) == [1, 2] and "broke" in first.failures[1]
    assert "no answer" in first.failures[2]
    assert first.best_member_id == 3  # among the members that reported
    rows = results.read(tmp_path, "selection")
    assert rows.member_id.tolist() == [0, 3]
    assert checkpoint.latest_complete(tmp_path) == 0
    assert not checkpoint.member_path(tmp_path, 0, 1).exists()
    fakes[2].release.set()  # let the late member finish its old generation
    summary = coordinator.run()
    assert summary["done"] and coordinator.generation == 2
    rows = results.read(tmp_path, "selection")
    assert rows[rows.generation == 1].member_id.tolist() == [0, 1, 2, 3]


def test_no_member_reporting_for_several_generations_fails_the_run(tmp_path):
    fakes = [FakeMember(i, tmp_path, 1.0, fail_at={0, 1, 2}) for i in range(2)]
    coordinator = make(tmp_path, fakes)
    coordinator.step()
    coordinator.step()
    with pytest.raises(CoordinatorError, match="no member reported"):
        coordinator.step()


def test_curriculum_switches_by_count_and_by_success_then_finishes(tmp_path):
    stages = ('curriculum=[{name: a, generations: 2}, {name: b, generations: 50, success_threshold: 0.8}, '
              '{name: c, generations: 1}]')
    fakes = [FakeMember(i, tmp_path, float(i), success=0.9 * i) for i in range(2)]
    coordinator = make(tmp_path, fakes, stages)
    coordinator.run()
    stages_run = [call[2] for call in fakes[0].calls if call[0] == "run_generation"]
    assert stages_run == [0, 0, 1, 2]  # a for 2 generations, b until best success 0.9 >= 0.8, c once
    assert coordinator.done and "curriculum finished" in coordinator.done_reason
    assert set(results.read(tmp_path, "selection").stage) == {"a", "b", "c"}


def test_limits_and_resume_from_the_checkpoint(tmp_path):
    fakes = [FakeMember(i, tmp_path, float(i)) for i in range(2)]
    coordinator = make(tmp_path, fakes, "run.max_generations=2")
    coordinator.run()
    assert coordinator.generation == 2 and coordinator.done
    state = coordinator.rng.bit_generator.state
    resumed = make(tmp_path, fakes, "run.max_generations=3")
    assert resumed.generation == 2 and not resumed.done
    assert resumed.rng.bit_generator.state == state
    resumed.run()
    assert sorted(set(results.read(tmp_path, "selection").generation)) == [0, 1, 2]
    stopped_at_limit = make(tmp_path, fakes, "run.max_generations=3")
    assert stopped_at_limit.done and stopped_at_limit.step().done


def test_stop_request_skips_selection_and_checkpoint(tmp_path):
    fakes = [FakeMember(i, tmp_path, float(i), sleep_at={0}, sleep_s=10.0) for i in range(2)]
    coordinator = make(tmp_path, fakes)
    threading.Timer(0.3, coordinator.request_stop).start()
    summary = coordinator.step()
    assert summary.stopped and "stopped" in summary.progress
    assert checkpoint.latest_complete(tmp_path) is None
    assert results.read(tmp_path, "selection").empty


def test_mixed_interaction_gives_every_member_another_members_snapshot(tmp_path):
    fakes = [FakeMember(i, tmp_path, float(i)) for i in range(3)]
    coordinator = make(tmp_path, fakes, "population.interaction=mixed")
    coordinator.step()
    for fake in fakes:
        received = [call[1] for call in fake.calls if call[0] == "set_opponent_weights"]
        assert len(received) == 1 and received[0] != fake.member_id


def test_disabled_evolution_writes_rows_but_replaces_nobody(tmp_path):
    fakes = [FakeMember(i, tmp_path, float(i)) for i in range(3)]
    summary = make(tmp_path, fakes, "evolution.enabled=false").step()
    rows = results.read(tmp_path, "selection")
    assert summary.replaced == {} and (rows.p_replace == 0).all() and len(rows) == 3


def test_real_members_in_process(tmp_path):
    from mapper_pbt.population.member import Member, member_seed

    config = load_config(None, ["env.world.time_limit=16", "a2c.n_steps=8", "evolution.interval_episodes=2",
                                "population.size=2", "population.worlds_per_worker=2", "run.max_generations=2",
                                'curriculum=[{name: tiny, world: {map: "20_20", num_agents: 2, num_dynamic: 2, '
                                'goal_range: 5}}]'])
    members = {i: LocalHandle(Member(i, config, tmp_path, "run", member_seed(0, i))) for i in range(2)}
    coordinator = Coordinator(config, tmp_path, "run", 0, members=members)
    lines = []
    coordinator.run(on_generation=lambda summary: lines.append(summary.progress))
    assert len(lines) == 2 and all("agent-steps/s" in line for line in lines)
    for table in ("episodes", "updates", "selection"):
        frame = results.read(tmp_path, table)
        assert set(zip(frame.generation, frame.member_id, strict=True)) == {(g, m) for g in (0, 1) for m in (0, 1)}
    last = coordinator.history[-1]
    for member_id, source in last.replaced.items():
        a, b = members[member_id].target.get_weights(), members[source].target.get_weights()
        assert all(np.array_equal(a[k], b[k]) for k in a)
