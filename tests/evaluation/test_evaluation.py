"""`mapper-pbt eval` end to end: the real command on the small Table I suite, the same seeded episodes for
every method, trained checkpoints (real checkpoint format) accepted or refused before the suite starts,
bad suite files, and failed episodes recorded while the suite goes on."""

from __future__ import annotations

import dataclasses
import datetime as dt
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mapper_pbt import cli
from mapper_pbt.config import load_config
from mapper_pbt.evaluation import suite as evaluation
from mapper_pbt.evaluation.suite import Method, episode_seed, load_suite, make_world, method_env
from mapper_pbt.learning import checkpoint
from mapper_pbt.learning.policy_io import resolve
from mapper_pbt.results import tables as results

ROOT = Path(__file__).resolve().parents[2]
TABLE1_SMALL = ROOT / "jobs" / "eval" / "table1_small.yaml"
REQUIRED = ["run_id", "method", "suite", "setting", "map", "num_agents", "num_dynamic", "seed",
            "success_rate", "all_success", "collision_rate", "collisions_static", "collisions_agent",
            "collisions_dynamic", "makespan", "sum_of_costs", "extra_time_ratio", "step_time_ms", "status",
            "error"]

TINY_SUITE = """
name: tiny
seed: 3
episodes_per_chunk: 2
observation: {view_radius: 7}
settings:
  - {name: small, map: "20_20", num_agents: 4, num_dynamic: 2, goal_range: 5, episodes: 3, time_limit: 24}
  - {name: crowded, map: "20_20", num_agents: 12, num_dynamic: 6, goal_range: null, episodes: 2,
     time_limit: 30}
"""


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def fake_run(root: Path, name: str, *, overrides: tuple[str, ...] = (), members: tuple[int, ...] = (0, 1),
             best: int | None = 1) -> Path:
    """A training run directory in the real layout: the manifest with the run's config, member checkpoints
    of generation 0 (Member.checkpoint_state's keys) marked complete, and the generation's selection rows."""
    from mapper_pbt.learning.learner import A2CLearner

    config = load_config(None, list(overrides))
    run_dir = root / name
    writer = results.ResultWriter(run_dir, name)
    writer.write_manifest(config_json=config.model_dump_json(), start_time=dt.datetime.now(dt.UTC),
                          status="completed")
    for member_id in members:
        learner = A2CLearner(config.model, config.a2c, config.env.observation.image_shape, seed=member_id)
        checkpoint.save_member(run_dir, 0, member_id, {
            "member_id": member_id, "learner": learner.state_dict(), "stage_index": 0, "rollouts": [],
            "counters": {"episodes": 0, "updates": 0, "env_steps": 0}})
    checkpoint.mark_complete(run_dir, 0, members, coordinator=False)
    if best is not None:
        writer.append("selection", [{
            "generation": 0, "member_id": m, "accumulated_return": float(m == best), "normalized_return": 0.0,
            "p_replace": 0.0, "draw": 0.5, "replaced": False, "source_member_id": m, "best_member_id": best,
            "selection_s": 0.0, "copy_s": 0.0} for m in members])
        writer.flush()
    return run_dir


def run_cli(*args: str) -> int:
    return cli.main(["eval", *args])


# ---------------------------------------------------------------------- the real command, on Ray
@pytest.mark.ray
@pytest.mark.subprocess
def test_the_eval_command_runs_table1_small_for_lra_star_and_random(tmp_path, ray_head):
    # On the session's local Ray head (conftest.ray_head: the machine's CPUs, as an embedded Ray has them).
    done = subprocess.run(
        [sys.executable, "-m", "mapper_pbt.cli", "eval", "--suite", str(TABLE1_SMALL), "--method", "lra_star",
         "--method", "random", "--output", str(tmp_path), "--run-id", "t1", "--workers", "2",
         "--address", ray_head.address],
        cwd=ROOT, env=ray_head.env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "agent-steps/s" in done.stdout and "mean success rate" in done.stdout
    assert "16/16 episodes" in done.stderr  # the progress bar
    frame = results.read(tmp_path / "t1", "eval")
    assert set(REQUIRED) <= set(frame.columns)
    suite = load_suite(TABLE1_SMALL)
    assert len(frame) == 2 * len(suite.settings)  # one row per episode and method
    assert (frame["status"] == "ok").all() and frame["error"].isna().all()
    assert frame.groupby(["method", "setting", "episode"]).size().eq(1).all()
    seeds = frame.pivot(index="setting", columns="method", values="seed")
    assert (seeds["lra_star"] == seeds["random"]).all()  # the same fixed episodes for both methods
    assert all(seeds.loc[s.name, "lra_star"] == episode_seed(suite.seed, s.name, 0) for s in suite.settings)
    lra = frame[frame["method"] == "lra_star"]
    rand = frame[frame["method"] == "random"]
    assert lra["success_rate"].mean() > 0.9 > 0.3 > rand["success_rate"].mean()
    assert (lra["collisions_agent"] == 0).all()  # the coordinator resolves every agent-agent conflict
    assert (frame["step_time_ms"] > 0).all()
    assert (lra.loc[lra["all_success"].astype(bool), "makespan"].notna()).all()


# ---------------------------------------------------------------------- fixed episodes
def test_every_method_meets_the_same_episode(tmp_path):
    suite = load_suite(TABLE1_SMALL)
    setting = suite.settings[1]
    trained = load_config(None, ["env.observation.trajectory=false", "env.guidance.enabled=false"]).env
    env_lra = method_env(Method("lra_star", "lra_star"), setting, suite)
    env_policy = method_env(Method("no_guid", "x"), setting, suite, trained)
    assert env_policy.observation.trajectory is False and env_policy.guidance.enabled is False
    assert env_policy.world == env_lra.world
    seed = episode_seed(suite.seed, setting.name, 0)
    a, b = make_world(env_lra, seed), make_world(env_policy, seed)
    for name in ("agent_start", "agent_goal", "dyn_pos", "dyn_cooperative"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    a.step(np.zeros(a.num_agents, dtype=np.int64))
    b.step(np.random.default_rng(0).integers(0, 9, size=b.num_agents))
    np.testing.assert_array_equal(a.dyn_goal, b.dyn_goal)  # the obstacles' goals do not depend on the agents
    assert episode_seed(0, "s", 1) != episode_seed(0, "s", 2) != episode_seed(0, "t", 1)


# ---------------------------------------------------------------------- trained policies
def test_a_trained_checkpoint_runs_beside_lra_star(tmp_path, capsys):
    run_dir = fake_run(tmp_path, "train1")
    suite = write(tmp_path / "tiny.yaml", TINY_SUITE)
    code = run_cli("--suite", str(suite), "--method", "lra_star", "--method", f"mapper={run_dir}",
                   "--output", str(tmp_path / "out"), "--run-id", "e1", "--workers", "0")
    out = capsys.readouterr()
    assert code == 0, out.err
    frame = results.read(tmp_path / "out" / "e1", "eval")
    assert len(frame) == 2 * (3 + 2) and (frame["status"] == "ok").all()
    mapper = frame[frame["method"] == "mapper"]
    best = checkpoint.member_path(run_dir, 0, 1)  # the selection rows name member 1 the best
    assert set(mapper["checkpoint"]) == {str(best)}
    lra = frame[frame["method"] == "lra_star"].set_index(["setting", "episode"])
    assert (mapper.set_index(["setting", "episode"])["seed"] == lra["seed"]).all()
    assert "mapper" in out.out and "agent-steps/s" in out.out
    # The same run and suite again: refused, nothing is written twice.
    code = run_cli("--suite", str(suite), "--method", "lra_star", "--output", str(tmp_path / "out"),
                   "--run-id", "e1", "--workers", "0")
    assert code == 2 and "already holds eval rows" in capsys.readouterr().err
    assert len(results.read(tmp_path / "out" / "e1", "eval")) == len(frame)


def test_resume_plays_only_the_missing_episodes_and_ends_as_one_uninterrupted_evaluation(tmp_path, capsys):
    run_dir = fake_run(tmp_path, "train1")
    suite = write(tmp_path / "tiny.yaml", TINY_SUITE)
    out = str(tmp_path / "out")
    both = ["--suite", str(suite), "--method", "lra_star", "--method", f"mapper={run_dir}", "--workers", "0"]
    assert run_cli(*both, "--output", out, "--run-id", "whole") == 0  # the oracle: 3 + 2 episodes at once
    # A first sitting of 1 episode per setting, then --resume with the suite's own count: only the rest is played.
    assert run_cli(*both, "--output", out, "--run-id", "parts", "--episodes", "1") == 0
    first = results.read(tmp_path / "out" / "parts", "eval")
    assert len(first) == 2 * 2 and first["weights_digest"].notna().sum() == 2  # the policy's rows carry it
    capsys.readouterr()
    assert run_cli(*both, "--output", out, "--run-id", "parts", "--resume") == 0
    text = capsys.readouterr().out
    assert "resuming parts: 4 of the plan's 10 episodes are there already" in text
    parts = results.read(tmp_path / "out" / "parts", "eval")
    whole = results.read(tmp_path / "out" / "whole", "eval")
    key = ["method", "setting", "episode"]
    assert not parts.duplicated(key).any()
    measured = [c for c in whole.columns if c not in ("run_id", "step_time_ms")]
    assert parts[measured].equals(whole[measured])  # the same episodes, played the same, once each
    kept = parts.merge(first[[*key, "step_time_ms"]], on=key)  # the first sitting's rows were not played again
    assert len(kept) == 4 and (kept.step_time_ms_x == kept.step_time_ms_y).all()
    # Nothing left: says so, plays nothing, exit 0.
    assert run_cli(*both, "--output", out, "--run-id", "parts", "--resume") == 0
    assert "10 of the plan's 10 episodes are there already" in capsys.readouterr().out
    assert len(results.read(tmp_path / "out" / "parts", "eval")) == 10


def test_resume_refuses_other_weights_under_the_same_name_and_a_missing_run_in_one_line(tmp_path, capsys):
    suite = write(tmp_path / "tiny.yaml", TINY_SUITE)
    out = str(tmp_path / "out")
    first, other = fake_run(tmp_path, "a", best=1), fake_run(tmp_path, "b", best=0)  # members differ in weights
    assert run_cli("--suite", str(suite), "--method", f"mapper={first}", "--workers", "0", "--output", out,
                   "--run-id", "e", "--episodes", "1") == 0
    before = results.read(tmp_path / "out" / "e", "eval")
    capsys.readouterr()
    code = run_cli("--suite", str(suite), "--method", f"mapper={other}", "--workers", "0", "--output", out,
                   "--run-id", "e", "--resume")
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "weights digest" in err and "'mapper'" in err
    assert results.read(tmp_path / "out" / "e", "eval").equals(before)
    reseeded = write(tmp_path / "reseeded.yaml", TINY_SUITE.replace("seed: 3", "seed: 4"))
    code = run_cli("--suite", str(reseeded), "--method", f"mapper={first}", "--workers", "0", "--output", out,
                   "--run-id", "e", "--resume")
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "was played with seed" in err
    assert results.read(tmp_path / "out" / "e", "eval").equals(before)
    for args, expected in ((["--run-id", "nope", "--resume"], "does not exist"),
                           (["--resume"], "expected --run-id")):
        code = run_cli("--suite", str(suite), "--method", "lra_star", "--workers", "0", "--output", out, *args)
        err = capsys.readouterr().err
        assert code == 2 and expected in err and len(err.strip().splitlines()) == 1


def test_a_run_directory_resolves_to_the_best_member_of_the_latest_complete_generation(tmp_path):
    run_dir = fake_run(tmp_path, "r", best=1)
    assert resolve(run_dir)[0] == checkpoint.member_path(run_dir, 0, 1)
    plain = fake_run(tmp_path, "plain", best=None, members=(2, 3))  # no selection, no episodes: lowest id
    path, found_run, generation, member = resolve(plain)
    assert (path, found_run, generation, member) == (checkpoint.member_path(plain, 0, 2), plain, 0, 2)
    member_file = checkpoint.member_path(run_dir, 0, 0)
    assert resolve(member_file) == (member_file, run_dir, 0, 0)


def test_a_run_whose_stored_config_has_removed_fields_still_loads_and_evaluates(tmp_path, capsys):
    """Runs written before a2c.greedy_eval and run.checkpoint_every went keep them in their manifest: eval,
    --init-from and render read such a run (load_checkpoint), the removed keys dropped."""
    import json

    from mapper_pbt.learning.policy_io import load_checkpoint

    run_dir = fake_run(tmp_path, "old", overrides=("a2c.lr=0.001",))
    tree = json.loads(results.read(run_dir, "run")["config_json"].iloc[0])
    tree["a2c"]["greedy_eval"], tree["run"]["checkpoint_every"] = True, 1
    results.ResultWriter(run_dir, "old").write_manifest(config_json=tree, start_time=dt.datetime.now(dt.UTC),
                                                        status="completed")
    assert "greedy_eval" in results.read(run_dir, "run")["config_json"].iloc[0]
    assert load_checkpoint(str(run_dir)).config.a2c.lr == 0.001
    suite = write(tmp_path / "tiny.yaml", TINY_SUITE)
    code = run_cli("--suite", str(suite), "--method", f"old={run_dir}", "--output", str(tmp_path), "--run-id", "e",
                   "--workers", "0", "--episodes", "1")
    assert code == 0, capsys.readouterr().err
    assert (results.read(tmp_path / "e", "eval")["status"] == "ok").all()


@pytest.mark.parametrize(("overrides", "expected"), [
    (("env.observation.view_radius=5",), "image 3x11x11 (needed: 3x15x15)"),
    (("env.observation.trajectory=false",), "observation.trajectory False (needed: True)"),
])
def test_an_incompatible_checkpoint_is_refused_before_the_suite_starts(tmp_path, capsys, overrides, expected):
    run_dir = fake_run(tmp_path, "narrow", overrides=overrides)
    suite = TABLE1_SMALL
    if "trajectory" in overrides[0]:  # a suite that pins the trajectory channel
        suite = write(tmp_path / "pinned.yaml", TINY_SUITE.replace("{view_radius: 7}", "{trajectory: true}"))
    code = run_cli("--suite", str(suite), "--method", "lra_star", "--method", str(run_dir),
                   "--output", str(tmp_path / "out"), "--run-id", "e2", "--workers", "0")
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("error: the suite cannot start") and expected in err and "narrow" in err
    assert not (tmp_path / "out" / "e2").exists()  # nothing ran, nothing was written


def test_a_checkpoint_without_its_run_is_refused_with_a_reason(tmp_path, capsys):
    run_dir = fake_run(tmp_path, "r")
    loose = tmp_path / "loose.pt"
    loose.write_bytes(checkpoint.member_path(run_dir, 0, 0).read_bytes())
    code = run_cli("--suite", str(TABLE1_SMALL), "--method", str(loose), "--output", str(tmp_path / "o"),
                   "--workers", "0")
    assert code == 2 and "cannot tell how it was trained" in capsys.readouterr().err


# ---------------------------------------------------------------------- bad input
@pytest.mark.parametrize(("text", "expected"), [
    ("name: s\nsettings:\n  - {name: a, map: 20_20, num_agents: 2, num_dynamic: 1}\n", "quote map names"),
    ("name: s\nsettings:\n  - {name: a, map: '20_20', num_agents: 2, num_dynamic: 1, colour: red}\n",
     "colour"),
    ("name: s\n", "settings"),
    ("name: s\nsettings:\n  - {name: a, map: '20_20', num_agents: 0, num_dynamic: 1}\n", "num_agents"),
    ("name: s\nsettings:\n  - {name: a, map: '20_20', num_agents: 2, num_dynamic: 1, time_limit: 0}\n",
     "time_limit"),
    ("name: s\nsettings:\n  - {name: a, map: '20_20', num_agents: 2, num_dynamic: 1}\n"
     "  - {name: a, map: '20_20', num_agents: 3, num_dynamic: 1}\n", "more than once"),
    ("name: s\nobservation: {view_radius: 0}\nsettings:\n  - {name: a, map: '20_20', num_agents: 2, "
     "num_dynamic: 1}\n", "view_radius"),
    ("name: [unclosed\n", "not valid YAML"),
    ("- just\n- a list\n", "expected a mapping"),
])
def test_a_bad_suite_file_gives_a_clear_error(tmp_path, capsys, text, expected):
    suite = write(tmp_path / "bad.yaml", text)
    code = run_cli("--suite", str(suite), "--method", "lra_star", "--output", str(tmp_path), "--workers", "0")
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("error: suite file") and expected in err, err


@pytest.mark.parametrize(("args", "expected"), [
    (("--method", "no_such_method"), "--method 'no_such_method'"),
    (("--method", "lra_star", "--method", "lra_star"), "given twice"),
    (("--method", "lra_star", "--episodes", "0"), "--episodes 0"),
    (("--method", "lra_star", "--run-id", "../up"), "--run-id"),
])
def test_bad_options_are_refused(tmp_path, capsys, args, expected):
    code = run_cli("--suite", str(TABLE1_SMALL), *args, "--output", str(tmp_path), "--workers", "0")
    assert code == 2 and expected in capsys.readouterr().err


def test_a_setting_that_cannot_be_placed_is_refused_up_front(tmp_path, capsys):
    suite = write(tmp_path / "s.yaml", "name: s\nsettings:\n  - {name: a, map: '20_20', num_agents: 300, "
                  "num_dynamic: 200}\n  - {name: b, map: nowhere, num_agents: 2, num_dynamic: 0}\n")
    code = run_cli("--suite", str(suite), "--method", "lra_star", "--output", str(tmp_path), "--workers", "0")
    err = capsys.readouterr().err
    assert code == 2 and "do not fit" in err and "'nowhere'" in err  # every problem, in one message


def test_the_old_key_episodes_per_task_is_read_with_a_warning_naming_the_new_one(tmp_path, capsys):
    old = write(tmp_path / "old.yaml", TINY_SUITE.replace("episodes_per_chunk", "episodes_per_task"))
    with pytest.warns(FutureWarning, match="episodes_per_task = 2 is renamed episodes_per_chunk"):
        suite = load_suite(old)
    assert suite.episodes_per_chunk == 2
    both = write(tmp_path / "both.yaml", TINY_SUITE + "episodes_per_task: 3\n")
    code = run_cli("--suite", str(both), "--method", "lra_star", "--output", str(tmp_path), "--workers", "0")
    err = capsys.readouterr().err
    assert code == 2 and "episodes_per_task = 3 and episodes_per_chunk = 2" in err and "\n" not in err.strip()


def test_the_plan_cuts_each_setting_into_chunks_and_says_so(tmp_path, capsys):
    suite = write(tmp_path / "tiny.yaml", TINY_SUITE)
    code = run_cli("--suite", str(suite), "--method", "random", "--output", str(tmp_path), "--run-id", "c",
                   "--workers", "0")
    out = capsys.readouterr().out
    # 'small': 3 episodes in chunks of 2 -> 2 chunks; 'crowded': 2 episodes -> 1 chunk
    assert code == 0 and "5 episodes in 3 chunks in this process" in out, out


# ---------------------------------------------------------------------- failures inside the suite
def test_an_episode_that_raises_is_recorded_as_failed_and_the_suite_goes_on(tmp_path, capsys, monkeypatch):
    real = evaluation.play_episode
    doomed = episode_seed(3, "small", 1)  # TINY_SUITE's seed 3, setting 'small', episode 1

    def flaky(env, controller, seed):
        if seed == doomed:
            raise RuntimeError("the planner fell over")
        return real(env, controller, seed)

    monkeypatch.setattr(evaluation, "play_episode", flaky)
    suite = write(tmp_path / "tiny.yaml", TINY_SUITE)
    code = run_cli("--suite", str(suite), "--method", "random", "--output", str(tmp_path), "--run-id", "f",
                   "--workers", "0")
    out = capsys.readouterr().out
    assert code == 0
    frame = results.read(tmp_path / "f", "eval")
    assert len(frame) == 5 and (frame["status"] == "failed").sum() == 1
    failed = frame[frame["status"] == "failed"].iloc[0]
    assert "RuntimeError: the planner fell over" in failed["error"] and np.isnan(failed["success_rate"])
    assert failed["seed"] == doomed and failed["setting"] == "small" and failed["episode"] == 1
    assert "1 episode(s) failed" in out


# ---------------------------------------------------------------------- evaluation seeds vs training seeds
def test_evaluation_episodes_share_no_seed_with_training_episodes():
    """Every world seed a training run can use (the in-process worker of each member and the remote rollout
    workers, from the real constructors) lies below EVAL_SEED_DOMAIN; every episode seed of every suite in
    jobs/eval lies at or above it, so no evaluation episode is a training episode."""
    from mapper_pbt.population.rollout import RolloutWorker
    from mapper_pbt.seeds import member_seed, member_seeds, rollout_worker_seed

    config = load_config(ROOT / "jobs" / "smoke.yaml", ["population.worlds_per_worker=4"])
    training: set[int] = set()
    for run_seed in (0, 1, 12345, 2**62 + 7):
        for member_id in range(3):
            seed = member_seed(run_seed, member_id)
            worker_seeds = [member_seeds(seed)[1]] + [rollout_worker_seed(seed, i) for i in range(2)]
            for worker_seed in worker_seeds:
                worker = RolloutWorker(config.stage_env(0), config.population.worlds_per_worker, worker_seed,
                                       config.model, config.a2c)
                training.update(int(s) for s in worker.world.seeds)
    assert len(training) == 4 * 3 * 3 * 4
    assert max(training) < evaluation.EVAL_SEED_DOMAIN
    suites = sorted((ROOT / "jobs" / "eval").glob("*.yaml"))
    assert {p.stem for p in suites} >= {"table1", "table1_small", "goal_range"}
    for path in suites:
        suite = load_suite(path)
        seeds = {episode_seed(suite.seed, s.name, e) for s in suite.settings for e in range(s.episodes)}
        assert min(seeds) >= evaluation.EVAL_SEED_DOMAIN and max(seeds) < 2**47, path.name  # the world keeps 48
        assert not seeds & training, path.name


@pytest.mark.parametrize("greedy", [False, True])
def test_resting_agents_get_no_forward_in_eval_and_the_episodes_are_the_same(greedy):
    # The oracle: the same seeded episodes played by a controller that runs the forward over every agent
    # (infer_resting, the code before). The repository's shipped policy reaches goals, so agents rest.
    from mapper_pbt.evaluation.episode import play
    from mapper_pbt.learning.policy_io import policy_controller, training_env

    shipped = ROOT / "policies" / "mapper"
    env = training_env(shipped, world={"map": "20_20", "num_agents": 8, "num_dynamic": 4, "goal_range": 6,
                                       "time_limit": 40})
    played, forwards = {}, {}
    for infer_resting in (False, True):
        controller = policy_controller(shipped, env, greedy=greedy, infer_resting=infer_resting)
        rows = []
        original = controller.policy._forward

        def counted(images, vectors, original=original, rows=rows):
            rows.append(len(images))
            return original(images, vectors)

        controller.policy._forward = counted
        episodes = []
        for seed in (11, 12, 13):
            controller.reseed(seed)
            episodes.append(play(env, controller, seed).metrics)
        played[infer_resting], forwards[infer_resting] = episodes, sum(rows)
        next_draw = controller.rng.random()
        played[infer_resting].append(next_draw)  # the same draws were taken
    fast, full = played[False], played[True]
    assert fast[-1] == full[-1]
    for a, b in zip(fast[:-1], full[:-1], strict=True):
        for field in dataclasses.fields(a):
            np.testing.assert_array_equal(getattr(a, field.name), getattr(b, field.name), err_msg=field.name)
    assert all(m is not None and m.success_rate > 0 for m in played[False][:3]), "the test needs agents to rest"
    assert forwards[False] < forwards[True]
