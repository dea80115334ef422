"""Member in-process: one generation of K tiny episodes and its rows; state copies; checkpoint reload."""

import numpy as np
import pytest
import torch

from mapper_pbt import results
from mapper_pbt.config import load_config
from mapper_pbt.learning import checkpoint
from mapper_pbt.population.member import Member, MemberError, concat_batches

TINY = ["env.world.time_limit=16", "a2c.n_steps=8", "evolution.interval_episodes=2",
        "population.worlds_per_worker=2",
        'curriculum=[{name: tiny, generations: 1, world: {map: "20_20", num_agents: 2, num_dynamic: 2, '
        'goal_range: 5}}, {name: next, world: {map: "20_20", num_agents: 3, num_dynamic: 1, goal_range: 4}}]']


def tiny_config(*overrides):
    return load_config(None, [*TINY, *overrides])


def weights_equal(a, b):
    return all(np.array_equal(a[k], b[k]) for k in a)


def test_run_generation_completes_k_episodes_and_writes_rows(tmp_path):
    member = Member(0, tiny_config(), tmp_path, "run", seed=1)
    summary = member.run_generation(0, 0)
    episodes = results.read(tmp_path, "episodes")
    updates = results.read(tmp_path, "updates")
    assert summary.counted_episodes == 2 and summary.episodes == len(episodes) >= 2
    assert summary.updates == len(updates) >= 2  # 16-step episodes, 8-step rollouts
    assert set(episodes.generation) == {0} and set(episodes.member_id) == {0}
    assert set(episodes.stage) == {"tiny"} and episodes.episode.tolist() == list(range(len(episodes)))
    # R_i is the sum of the first K episodes' returns (mean over the member's agents).
    assert summary.accumulated_return == pytest.approx(episodes["return"].iloc[:2].sum())
    assert summary.mean_success == pytest.approx(episodes.success_rate.iloc[:2].mean())
    assert updates["update"].tolist() == list(range(len(updates)))
    assert np.isfinite(updates.policy_loss).all() and (updates.samples > 0).all()
    assert summary.env_steps == summary.updates * 8 * 4
    # The next generation continues the counters.
    member.run_generation(1, 0)
    episodes = results.read(tmp_path, "episodes")
    assert episodes.episode.is_unique and set(episodes.generation) == {0, 1}


def _same_report(a, b):
    def kept(report):
        return {k: v for k, v in vars(report).items() if k not in ("wall_s", "timings", "restored_generation")}
    return kept(a) == kept(b)


def test_running_a_generation_again_writes_its_rows_once(tmp_path):
    member = Member(0, tiny_config(), tmp_path, "run", seed=1)
    report = member.run_generation(0, 0)
    first, updates = results.read(tmp_path, "episodes"), results.read(tmp_path, "updates")
    # The same call again (Ray retries a call whose answer was lost): the same report, nothing written.
    again = member.run_generation(0, 0)
    assert _same_report(again, report) and again.accumulated_return == report.accumulated_return
    assert results.read(tmp_path, "episodes").equals(first) and results.read(tmp_path, "updates").equals(updates)
    # A process lost after it wrote its trained state and before its answer reached the coordinator (seen in CI's
    # chaos storm): the restarted actor reloads that state with the report, and the retried call returns it.
    restarted = Member(0, tiny_config(), tmp_path, "run", seed=1)
    assert restarted.generation_state == (0, "trained")
    retried = restarted.run_generation(0, 0)
    assert _same_report(retried, report) and retried.restored_generation == 0
    assert results.read(tmp_path, "episodes").equals(first) and results.read(tmp_path, "updates").equals(updates)
    # Once it took a winner's state, the generation is not its to run again: refused, nothing written.
    restarted.set_state(member.get_state())
    with pytest.raises(MemberError, match="already that of generation 0"):
        restarted.run_generation(0, 0)
    assert results.read(tmp_path, "episodes").equals(first)
    # A process that died before its generation ended (no trained state) runs it again on a fresh actor.
    checkpoint.trained_path(tmp_path, 0, 0).unlink()
    retried = Member(0, tiny_config(), tmp_path, "run", seed=1)
    assert retried.generation_state is None
    retried.run_generation(0, 0)  # as a retried call after a restart would
    episodes = results.read(tmp_path, "episodes")
    assert len(episodes) == len(first) and episodes.episode.tolist() == list(range(len(first)))
    assert len(results.read(tmp_path, "updates")) == retried.updates


def test_a_member_restarted_after_training_rejoins_in_the_same_state(tmp_path):
    """Killed while idle (trained, before selection): the restarted actor reloads the trained state and a
    replacement it had taken, so its checkpoint and next generation are those of the uninterrupted run."""
    config = tiny_config()
    winner, loser = Member(0, config, tmp_path, "run", seed=1), Member(1, config, tmp_path, "run", seed=2)
    winner.run_generation(0, 0)
    loser.run_generation(0, 0)
    loser.set_state(winner.get_state())
    restarted_winner, restarted_loser = (Member(i, config, tmp_path, "run", seed=i + 1) for i in (0, 1))
    assert restarted_winner.generation_state == (0, "trained")
    assert restarted_loser.generation_state == (0, "selected")
    assert weights_equal(restarted_loser.get_weights(), winner.get_weights())
    assert (restarted_loser.episodes, restarted_loser.updates) == (loser.episodes, loser.updates)
    restarted_winner.save_checkpoint(0)
    restarted_loser.save_checkpoint(0)
    assert not checkpoint.trained_path(tmp_path, 0, 0).exists()  # renamed into the checkpoint
    saved = Member(1, config, tmp_path, "run", seed=2)
    assert saved.generation_state == (0, "saved") and saved.episodes == loser.episodes
    assert weights_equal(saved.get_weights(), winner.get_weights())
    loser.run_generation(1, 0)
    restarted_loser.writer.writer_id = "member-1-again"  # rows side by side, to compare the two runs
    restarted_loser.run_generation(1, 0)
    episodes = results.read(tmp_path, "episodes")
    gen1 = episodes[(episodes.generation == 1) & (episodes.member_id == 1)]
    uninterrupted, rejoined = (gen1[gen1.episode.duplicated(keep=keep)] for keep in ("last", "first"))
    assert len(uninterrupted) >= 2 and len(uninterrupted) == len(gen1) // 2
    assert uninterrupted["return"].tolist() == rejoined["return"].tolist()


def test_a_member_whose_state_is_behind_its_rows_is_left_out_and_says_why(tmp_path):
    config = tiny_config()
    member = Member(0, config, tmp_path, "run", seed=1)
    member.run_generation(0, 0)
    member.save_checkpoint(0)
    checkpoint.save_coordinator(tmp_path, 0, {})
    checkpoint.mark_complete(tmp_path, 0, [0])
    member.run_generation(1, 0)
    checkpoint.trained_path(tmp_path, 1, 0).unlink()  # its state after generation 1 is lost
    restarted = Member(0, config, tmp_path, "run", seed=1)
    assert restarted.generation_state == (0, "saved")
    with pytest.raises(MemberError, match=r"cannot save the checkpoint of generation 1: its state is that of "
                                          r"generation 0"):
        restarted.save_checkpoint(1)
    before = results.read(tmp_path, "episodes")
    with pytest.raises(MemberError, match=r"rows of generation\(s\) \[1\] come from the lost process"):
        restarted.run_generation(2, 0)
    after = results.read(tmp_path, "episodes")
    assert after.equals(before) and not after.duplicated(["member_id", "episode"]).any()


def test_state_copy_makes_weights_equal_and_does_not_alias(tmp_path):
    config = tiny_config()
    winner, loser = Member(0, config, tmp_path, "run", seed=1), Member(1, config, tmp_path, "run", seed=2)
    winner.run_generation(0, 0)
    assert not weights_equal(winner.get_weights(), loser.get_weights())
    loser_updates = loser.updates
    loser.set_state(winner.get_state())
    assert weights_equal(winner.get_weights(), loser.get_weights())
    # Adam's moments came along (the default), the loser's own counters did not.
    winner_adam = winner.learner.optimizer.state_dict()["state"]
    loser_adam = loser.learner.optimizer.state_dict()["state"]
    assert winner_adam.keys() == loser_adam.keys() and winner_adam
    for key in winner_adam:
        assert torch.equal(winner_adam[key]["exp_avg"], loser_adam[key]["exp_avg"])
    assert loser.updates == loser_updates
    # Training one afterwards leaves the other untouched.
    before = loser.get_weights()
    winner.run_generation(1, 0)
    assert weights_equal(before, loser.get_weights())
    assert not weights_equal(winner.get_weights(), loser.get_weights())


def test_set_state_can_reset_the_optimizer(tmp_path):
    config = tiny_config("evolution.reset_optimizer=true")
    winner, loser = Member(0, config, tmp_path, "run", seed=1), Member(1, config, tmp_path, "run", seed=2)
    winner.run_generation(0, 0)
    loser.set_state(winner.get_state())
    assert weights_equal(winner.get_weights(), loser.get_weights())
    assert loser.learner.optimizer.state_dict()["state"] == {}
    with pytest.raises(MemberError, match="learner"):
        loser.set_state({"weights": {}})


def test_constructor_reloads_the_last_complete_checkpoint(tmp_path):
    config = tiny_config()
    member = Member(0, config, tmp_path, "run", seed=1)
    member.run_generation(0, 0)
    member.save_checkpoint(0)
    checkpoint.save_coordinator(tmp_path, 0, {"generation": 0})
    checkpoint.mark_complete(tmp_path, 0, [0])
    saved = member.get_weights()
    member.run_generation(1, 1)  # trains on and moves to stage 1, but generation 1 is never marked complete
    member.save_checkpoint(1)
    # In the live run, generation 1's checkpoint is the member's progress: a restart continues from it.
    assert Member(0, config, tmp_path, "run", seed=1).generation_state == (1, "saved")
    # A resume removes what is newer than the latest complete checkpoint first.
    checkpoint.remove_after(tmp_path, 0)
    restarted = Member(0, config, tmp_path, "run", seed=1)
    assert restarted.restored_generation == 0
    assert weights_equal(saved, restarted.get_weights())
    assert restarted.stage_index == 0
    fresh = Member(0, config, tmp_path / "other", "run", seed=1)
    assert fresh.restored_generation is None and not weights_equal(saved, fresh.get_weights())


def test_stage_switch_rebuilds_the_worlds(tmp_path):
    member = Member(0, tiny_config(), tmp_path, "run", seed=1)
    member.run_generation(0, 1)
    episodes = results.read(tmp_path, "episodes")
    assert set(episodes.stage) == {"next"} and set(episodes.num_agents) == {3}
    with pytest.raises(MemberError, match="stage_index = 5"):
        member.run_generation(1, 5)


def test_stop_request_ends_a_generation_early(tmp_path):
    member = Member(0, tiny_config("evolution.interval_episodes=1000"), tmp_path, "run", seed=1)
    member.learner.update = _stopping(member, member.learner.update, after=3)
    summary = member.run_generation(0, 0)
    assert summary.stopped and summary.updates == 3
    assert len(results.read(tmp_path, "updates")) == 3  # flushed on the way out


def _stopping(member, update, after):
    calls = []

    def wrapped(batch):
        calls.append(1)
        if len(calls) >= after:
            member.request_stop()
        return update(batch)

    return wrapped


def test_concat_batches_puts_workers_side_by_side(tmp_path):
    member = Member(0, tiny_config(), tmp_path, "run", seed=1)
    (a, _), = member.rollouts.sample_all(4)
    a = concat_batches([a])
    copy = type(a)(**{k: v.copy() for k, v in vars(a).items()})
    joined = concat_batches([copy, copy])
    assert joined.images.shape[:2] == (4, 8) and joined.bootstrap_active.shape == (8,)
    joined.validate((3, 15, 15), 9)


def test_asynchronous_member_updates_per_batch(tmp_path):
    config = tiny_config("run.algorithm=a3c", "population.size=1")
    member = Member(0, config, tmp_path, "run", seed=1)
    assert member.asynchronous
    summary = member.run_generation(0, 0)
    assert summary.counted_episodes == 2 and summary.updates >= 2
    assert member.rollouts.pending() == 1  # the next rollout is already asked for, across generations
    member.run_generation(1, 0)
    assert set(results.read(tmp_path, "episodes").generation) == {0, 1}


def test_monte_carlo_member_updates_once_per_episode_of_its_worlds(tmp_path):
    member = Member(0, tiny_config("a2c.returns=monte_carlo", "evolution.interval_episodes=4"), tmp_path, "run",
                    seed=2)
    summary = member.run_generation(0, 0)
    episodes = results.read(tmp_path, "episodes")
    updates = results.read(tmp_path, "updates")
    # Algorithm 1's inner loop: every update follows one whole episode of each of the 2 worlds.
    assert summary.updates == len(updates) and summary.episodes == len(episodes) == 2 * len(updates)
    assert (episodes.steps <= 16).all()


def test_a_bf16_request_on_a_cpu_without_native_bf16_says_it_trains_in_fp32(tmp_path, monkeypatch, capsys):
    import mapper_pbt.learning.learner as learner_module

    monkeypatch.setattr(learner_module, "bf16_supported", lambda: False)
    member = Member(3, tiny_config("a2c.bf16=true"), tmp_path, "run", seed=1)
    assert not member.learner.bf16
    assert "warning: member 3: a2c.bf16 = true, but this CPU has no native bf16" in capsys.readouterr().err
    Member(4, tiny_config("a2c.bf16=auto"), tmp_path, "run", seed=1)
    assert "warning" not in capsys.readouterr().err
