"""A frozen member is a member that left (population.member_timeout_s): in process (LocalHandle members, no
Ray), member 2 stops answering in generation 1 (its call blocks) for longer than the timeout. The generation
goes on without it, and when it wakes and plays generation 1 after all, none of its rows of generation 1 stay
(the coordinator's fence, checkpoint.fence_path); it rejoins generation 2 from its last checkpoint, its
counters with no row twice."""

from __future__ import annotations

import threading

from runs import CROSSING, population

from mapper_pbt import results
from mapper_pbt.config import load_config
from mapper_pbt.learning import checkpoint


def test_a_member_frozen_past_the_timeout_is_left_out_and_writes_no_row_into_the_generation_that_moved_on(tmp_path):
    config = load_config(None, [*CROSSING, "run.max_generations=3", "population.member_timeout_s=8"])
    members, coordinator = population(config, tmp_path)
    frozen = members[2].target
    wake = threading.Event()
    original = frozen.run_generation

    def run_generation(generation, *args):
        if generation == 1:
            wake.wait(60)  # frozen: no answer, then it plays the generation after all
        return original(generation, *args)

    frozen.run_generation = run_generation
    try:
        summaries = [coordinator.step()]
        summaries.append(coordinator.step())
        wake.set()
        summaries.append(coordinator.step())
    finally:
        wake.set()
        for handle in members.values():
            handle.shutdown()
    assert not summaries[0].failures and not summaries[2].failures, summaries[2].failures
    assert set(summaries[1].failures) == {2} and "no answer within 8 s" in summaries[1].failures[2]
    assert checkpoint.fence_path(tmp_path, 1, 2).is_file()
    assert summaries[2].reports[2].restored_generation is None  # the same process, rolled back
    selection = results.read(tmp_path, "selection")
    assert sorted(selection[selection.generation == 1].member_id) == [0, 1]
    for table, counter in (("episodes", "episode"), ("updates", "update")):
        rows = results.read(tmp_path, table)
        assert not ((rows.generation == 1) & (rows.member_id == 2)).any(), table  # nothing in the moved-on one
        own = rows[rows.member_id == 2].sort_values(counter)
        assert own[counter].tolist() == list(range(len(own))), table  # counters continue, no row twice
        assert set(own.generation) == {0, 2}
    assert checkpoint.latest_complete(tmp_path) == 2
    assert sorted(checkpoint.complete_members(tmp_path)) == [0, 1, 2]


def test_a_member_frozen_in_a_shared_generation_rolls_every_member_back_and_ends_with_the_uninterrupted_rows(
        tmp_path):
    """interaction: shared. Member 2 freezes in its shared_end of generation 1 (after it flushed the
    generation's rows) past the timeout: the attempt fails, every member rolls back, and the generation runs
    again. Its calls are answered in order (a Ray actor's, a LocalHandle's thread), so its rollback runs after
    the late shared_end and removes what that flushed: the run ends with every value of the run that met no
    freeze, and the second attempt's rows once (a fence by attempt is not needed)."""
    from mapper_pbt.results.compare import compare_runs

    shared = [*CROSSING, "population.interaction=shared", "population.member_timeout_s=6", "run.max_generations=3",
              'curriculum=[{name: tiny, world: {map: "20_20", num_agents: 3, num_dynamic: 2, goal_range: 5}}]']
    config = load_config(None, shared)

    def run(run_dir, freeze):
        members, coordinator = population(config, run_dir)
        wake = threading.Event()
        target = members[2].target
        original = target.shared_end
        calls = []

        def shared_end(generation, *args):
            result = original(generation, *args)  # its rows of the generation are flushed here
            calls.append(generation)
            if freeze and generation == 1 and calls.count(1) == 1:
                wake.wait(10)  # frozen past the 6 s timeout
            return result

        target.shared_end = shared_end
        try:
            summaries = [coordinator.step() for _ in range(3)]
        finally:
            wake.set()
            coordinator.close()
            for handle in members.values():
                handle.target.close()
                handle.shutdown()
        return summaries

    control = run(tmp_path / "control", freeze=False)
    frozen = run(tmp_path / "frozen", freeze=True)
    assert [s.shared_attempts for s in control] == [1, 1, 1]
    assert [s.shared_attempts for s in frozen] == [1, 2, 1]  # the freeze failed attempt 1 of generation 1
    assert all(not s.failures for s in control + frozen)
    report = compare_runs(tmp_path / "control", tmp_path / "frozen")
    assert report.same, report.describe()
