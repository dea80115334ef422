"""Resume is exact: a run stopped after a generation and resumed ends with the values of the run that was never
stopped, every row and every column but the timing ones (results.compare). In process (LocalHandle members, no
Ray), with episodes that cross generation boundaries (20-step episodes, 8-step rollouts, K = 2), so a
checkpoint lands in the middle of episodes; and the comparison itself, on hand-made rows."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from runs import CROSSING, population

from mapper_pbt import results
from mapper_pbt.config import load_config
from mapper_pbt.population.rollout import RolloutWorker
from mapper_pbt.population.train import prepare_run_dir
from mapper_pbt.results.compare import compare_runs, compare_tables


def run(config, run_dir, stop_after=None):
    """Generations until done, or until generation ``stop_after`` completed (then the processes are gone,
    as after a SIGKILL of the driver: nothing is flushed or closed)."""
    members, coordinator = population(config, run_dir)
    try:
        while not coordinator.done:
            summary = coordinator.step()
            assert not summary.failures, summary.failures
            if summary.generation == stop_after:
                return
        coordinator.close()
        for handle in members.values():
            handle.target.close()
    finally:
        for handle in members.values():
            handle.shutdown()


def test_a_resumed_run_has_the_values_of_the_uninterrupted_run(tmp_path):
    config = load_config(None, [*CROSSING, "run.max_generations=5"])
    run(config, tmp_path / "plain")
    # Generation 2 ends mid-episode (t = 64 of 20-step episodes) and replaced a member in this seed.
    run(config, tmp_path / "resumed", stop_after=2)
    prepare_run_dir(tmp_path / "resumed", "run", True, config, say=lambda _: None)
    run(config, tmp_path / "resumed")
    report = compare_runs(tmp_path / "plain", tmp_path / "resumed")
    assert report.same, report.describe()
    selection = results.read(tmp_path / "plain", "selection")
    assert selection.replaced.any()  # the resume had a replacement to carry over


def test_a_restored_rollout_worker_continues_its_episodes_in_progress():
    config = load_config(None, CROSSING)

    def worker():
        return RolloutWorker(config.stage_env(0), 2, 123, config.model, config.a2c)

    first = worker()
    for _ in range(3):  # 24 steps: 4 steps into the second episodes
        first.sample(8)
    second = worker()
    second.policy.set_weights(first.policy.get_weights())
    second.set_state(first.get_state())
    for _ in range(4):
        (a, a_rows), (b, b_rows) = first.sample(8), second.sample(8)
        for name in ("images", "vectors", "actions", "rewards", "dones", "active", "bootstrap_images"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        assert a_rows == b_rows


def test_a_checkpoint_of_an_older_version_without_worlds_starts_fresh_episodes():
    config = load_config(None, CROSSING)
    first = RolloutWorker(config.stage_env(0), 2, 123, config.model, config.a2c)
    first.sample(8)
    state = first.get_state()
    del state["world"]
    second = RolloutWorker(config.stage_env(0), 2, 123, config.model, config.a2c)
    second.set_state(state)
    assert not second._started and second.world.episode_index.tolist() == [0, 0]


def frame(rows):
    return pd.DataFrame(rows, columns=["run_id", "generation", "member_id", "episode", "return", "wall_time_s"])


@pytest.mark.parametrize("change, expected", [
    (lambda rows: rows, dict(lost=0, doubled=0, extra=0, differing=0)),
    (lambda rows: rows[:-1], dict(lost=1)),
    (lambda rows: [*rows, rows[0]], dict(doubled=1)),
    (lambda rows: [*rows, ["b", 1, 0, 9, 0.0, 1.0]], dict(extra=1)),
    (lambda rows: [rows[0], ["b", 0, 1, 0, -2.5000001, 7.0]], dict(differing=1)),
])
def test_the_comparison_counts_lost_doubled_extra_and_differing_rows_and_ignores_timing(change, expected):
    control = [["a", 0, 0, 0, -1.0, 0.5], ["a", 0, 1, 0, -2.5, 0.6]]
    # Another run id and other wall times: timing columns, never compared. NaN equals NaN.
    candidate = [[("b" if i else r[0]), *r[1:4], r[4], r[5] + 3] for i, r in enumerate(control)]
    report = compare_tables(frame(control), frame(change(candidate)), "episodes")
    for name, value in {"lost": 0, "doubled": 0, "extra": 0, "differing": 0, **expected}.items():
        assert getattr(report, name) == value, report.describe()
    assert report.same == (not any(expected.values()))
    if expected.get("differing"):
        assert report.columns == ("return",) and report.first == "member_id 1, episode 0"


def test_a_tolerance_accepts_floats_within_it_and_nothing_else():
    control = frame([["a", 0, 0, 0, -1.0, 0.5], ["a", 0, 1, 0, -2.5, 0.6]])
    near = frame([["a", 0, 0, 0, -1.00005, 0.5], ["a", 0, 1, 0, -2.5, 0.6]])      # 5e-5 relative
    far = frame([["a", 0, 0, 0, -1.001, 0.5], ["a", 0, 1, 0, -2.5, 0.6]])         # 1e-3 relative
    other_episode = frame([["a", 0, 0, 0, -1.0, 0.5], ["a", 0, 1, 1, -2.5, 0.6]])  # an integer key moved
    assert not compare_tables(control, near, "episodes").same                       # exact by default
    assert compare_tables(control, near, "episodes", rtol=1e-4).same
    assert compare_tables(control, far, "episodes", rtol=1e-4).differing == 1
    report = compare_tables(control, other_episode, "episodes", rtol=1.0, atol=1.0)
    assert (report.lost, report.extra) == (1, 1)
    with pytest.raises(ValueError, match="rtol=-1"):
        compare_tables(control, near, "episodes", rtol=-1)
