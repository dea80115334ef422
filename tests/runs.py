"""The tiny training run the Ray tests share: the smoke job (jobs/smoke.yaml) cut down to 16-step episodes,
K = 2, two members and two generations, and the real CLI that runs it in a subprocess."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
SMOKE = ROOT / "jobs" / "smoke.yaml"
TINY = ["env.world.time_limit=16", "population.size=2", "population.member_cpus=0.5",
        "population.worlds_per_worker=2", "evolution.interval_episodes=2", "a2c.n_steps=8",
        "run.max_generations=2", "run.max_wall_time_s=null", "population.member_timeout_s=120"]


def ray_env(**extra):
    env = dict(os.environ, RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER="0", OMP_NUM_THREADS="1",
               PATH=f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}", **extra)
    env.pop("RAY_ADDRESS", None)
    return env


def train(*args, timeout=240, env=None):
    """``mapper-pbt train jobs/smoke.yaml ARGS`` (embedded local Ray unless ARGS say otherwise)."""
    command = [sys.executable, "-m", "mapper_pbt.cli", "train", str(SMOKE), *args]
    return subprocess.run(command, cwd=ROOT, env=env or ray_env(), capture_output=True, text=True,
                          timeout=timeout)


def sets(overrides):
    return [item for value in overrides for item in ("--set", value)]


def assert_same_rows(control, candidate, tables=None):
    """The rows of run ``candidate`` (which met faults) are exactly those of run ``control`` (the same config
    and seed, no faults): none lost, doubled, extra or differing in any column but the timing ones
    (mapper_pbt.results.compare)."""
    from mapper_pbt.results.compare import COMPARED_TABLES, compare_runs

    report = compare_runs(control, candidate, COMPARED_TABLES if tables is None else tables)
    assert report.same, report.describe()
    return report


def run_job(run_dir, config, hooks=None):
    """The run of ``config`` on the connected Ray, through remote.launch (in this process); returns the
    generation summaries and the members' pids at the end."""
    import ray

    from mapper_pbt.population import remote

    job = remote.launch(config, run_dir, run_dir.name, hooks=hooks)
    try:
        summaries = []
        while not summaries or not summaries[-1].done:
            summaries.append(job.step())
        pids = {i: ray.get(handle.pid.remote()) for i, handle in job.members.items()}
    finally:
        job.close()
    return summaries, pids


def scripted_report(member_id, generation, stage_index, accumulated_return, mean_return, mean_success, env_steps,
                    stopped=False, hyperparameters=None):
    """What a fake member hands the coordinator for a generation: a real seam.MemberReport with the values a
    test scripts and plain counters for the rest."""
    from mapper_pbt.population.seam import MemberReport

    return MemberReport(member_id=member_id, generation=generation, stage_index=stage_index,
                        accumulated_return=float(accumulated_return), mean_return=float(mean_return),
                        mean_success=float(mean_success), episodes=1, counted_episodes=1, updates=1,
                        env_steps=env_steps, wall_s=0.0, stopped=stopped, restored_generation=None,
                        hyperparameters=dict(hyperparameters or {}))
