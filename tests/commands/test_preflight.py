"""Checked before anything starts: `mapper-pbt check`, the same checks in `train` and `eval` before Ray,
overrides that a curriculum stage would shadow, a failed start that leaves no half-made run, --version."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from mapper_pbt import __version__
from mapper_pbt.cli import main
from mapper_pbt.config import load_config
from mapper_pbt.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
SMOKE = ROOT / "jobs" / "smoke.yaml"


def cli(*args, env=None, cwd=ROOT, timeout=180):
    environment = dict(os.environ, OMP_NUM_THREADS="1", RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER="0", **(env or {}))
    return subprocess.run([sys.executable, "-m", "mapper_pbt.cli", *args], cwd=cwd, env=environment,
                          capture_output=True, text=True, timeout=timeout)


def test_check_prints_each_stages_effective_world(capsys):
    assert main(["check", str(ROOT / "jobs" / "curriculum.yaml"), "--set", "env.world.num_dynamic=3"]) == 0
    out = capsys.readouterr().out
    assert "stage: 0 stage1" in out and "stage: 1 stage2" in out
    assert out.count("num_dynamic: 3") == 2  # --set env.world.X applies to every stage
    assert "map: '20_20'" in out and "map: '32_32'" in out
    assert out.strip().splitlines()[-1].startswith("ok: ")


@pytest.mark.parametrize("override, words", [
    ('curriculum.0.world.map="nowhere"', ["curriculum[0] (smoke).world.map = 'nowhere'", "bundled maps"]),
    ("curriculum.0.world.num_agents=400", ["curriculum[0] (smoke).world", "cannot hold the task",
                                           "num_agents = 400"]),
    ("curriculum.0.world.goal_range=1", None),  # placeable: a start within one cell of each goal
])
def test_check_names_the_stage_whose_map_or_task_fails(override, words, capsys):
    code = main(["check", str(SMOKE), "--set", override])
    err = capsys.readouterr().err
    if words is None:
        assert code == 0, err
        return
    assert code == 2 and err.count("\n") == 1 and err.startswith("error: "), err
    for word in words:
        assert word in err


def test_train_and_eval_find_an_unknown_map_before_ray(tmp_path, monkeypatch, capsys):
    # An address nobody answers: had train or eval contacted Ray first, the error would be about it.
    monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:9")
    code = main(["train", str(SMOKE), "--set", 'curriculum.0.world.map="nowhere"', "--output", str(tmp_path),
                 "--run-id", "r"])
    err = capsys.readouterr().err
    assert code == 2 and "curriculum[0] (smoke).world.map = 'nowhere'" in err, err
    assert list(tmp_path.iterdir()) == []  # nothing made: no run directory, no lease
    suite = tmp_path / "suite.yaml"
    suite.write_text("name: s\nseed: 0\nsettings:\n  - {name: a, map: nowhere, num_agents: 2, num_dynamic: 0, "
                     "episodes: 1}\n")
    code = main(["eval", "--suite", str(suite), "--method", "random", "--output", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and "setting 'a'" in err and "'nowhere'" in err, err  # eval's plan, before Ray
    assert not (tmp_path / "out").exists()
    assert "ray" not in sys.modules or not sys.modules["ray"].is_initialized()


def test_a_failed_connect_leaves_no_half_made_run(tmp_path, capsys):
    args = ["train", str(SMOKE), "--output", str(tmp_path), "--run-id", "again"]
    assert main([*args, "--address", "http://127.0.0.1:8265"]) == 2
    err = capsys.readouterr().err
    assert "that is a dashboard (job API) address" in err, err
    run_dir = tmp_path / "again"
    assert not run_dir.exists() or list(run_dir.iterdir()) == []  # no manifest 'running', no lease
    # The same run id starts afresh: it passes the checks a taken run directory would fail.
    from mapper_pbt.population.train import check_new_run_dir

    check_new_run_dir(run_dir, "again", resume=False, command="")


@pytest.mark.ray
@pytest.mark.subprocess
def test_gpus_asked_of_a_machine_without_them_is_one_clear_error(tmp_path):
    done = cli("train", str(SMOKE), "--set", "population.member_gpus=0.5", "--output", str(tmp_path),
               "--run-id", "gpu", timeout=240)
    assert done.returncode == 2, done.stdout[-2000:] + done.stderr[-2000:]
    error = done.stderr.strip().splitlines()[-1]
    assert error.startswith("error: population.member_gpus = 0.5: this machine's Ray has no GPU"), error
    assert list((tmp_path / "gpu").iterdir()) == []


def test_world_overrides_apply_to_every_stage_and_file_shadowing_is_an_error(tmp_path):
    config = load_config(SMOKE, ['env.world.map="32_32"', "env.world.num_agents=3"])
    assert config.stage_env(0).world.map == "32_32" and config.stage_env(0).world.num_agents == 3
    default = load_config(None, ["env.world.goal_range=4", "curriculum.1.world.goal_range=9"])
    assert [default.stage_env(i).world.goal_range for i in (0, 1)] == [4, 9]  # the stage's own --set wins
    assert load_config(None, ["env.world.time_limit=20"]).stage_env(1).world.time_limit == 20  # not shadowed
    path = tmp_path / "c.yaml"
    path.write_text("env:\n  world:\n    map: '32_32'\n")
    with pytest.raises(ConfigError, match=r"env.world.map = '32_32' is shadowed by curriculum\[0\] "
                                          r"\(stage1\).world.map = '20_20'"):
        load_config(path)
    assert load_config(path, ['env.world.map="60_65_easy"']).stage_env(1).world.map == "60_65_easy"


def test_gpu_and_device_options_are_validated():
    with pytest.raises(ConfigError, match="population.member_gpus"):
        load_config(SMOKE, ["population.member_gpus=-1"])
    with pytest.raises(ConfigError, match="rollout_device = 'learner'.*num_rollout_workers = 1"):
        load_config(SMOKE, ["population.rollout_device=learner", "population.num_rollout_workers=1"])


def test_version(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0 and capsys.readouterr().out.strip() == f"mapper-pbt {__version__}"
