"""The runs the tests share. The tiny training run the Ray tests share: the smoke job (jobs/smoke.yaml) cut down
to 16-step episodes, K = 2, two members and two generations, and the real CLI that runs it in a subprocess; the
checks of a run's rows; the in-process population of the resume tests; a finished run written without training."""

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


def assert_rows_once(run_dir, generations, members=(0, 1), k=2):
    """Every generation has each member's rows, and no row is there twice (by default TINY's run: members 0
    and 1, K = 2)."""
    from mapper_pbt import results

    expected = {(g, m) for g in generations for m in members}
    selection = results.read(run_dir, "selection")
    assert sorted(zip(selection.generation, selection.member_id, strict=True)) == sorted(expected)
    episodes = results.read(run_dir, "episodes")
    assert not episodes.duplicated(["member_id", "episode"]).any()
    counts = episodes.groupby(["generation", "member_id"]).size()
    assert set(counts.index) == expected and (counts >= k).all()
    updates = results.read(run_dir, "updates")
    assert not updates.duplicated(["member_id", "update"]).any()
    assert set(zip(updates.generation, updates.member_id, strict=True)) == expected
    for member in members:  # counters continue across generations (and restarts, and resumes)
        own = episodes[episodes.member_id == member].sort_values("episode")
        assert own.episode.tolist() == list(range(len(own)))
        assert own.generation.is_monotonic_increasing


# The in-process runs (LocalHandle members, no Ray) of the resume and frozen-member tests.
# 20-step episodes and 8-step rollouts: a generation (K = 2 episodes of each of 2 worlds) ends 4 steps into
# the next episodes every other generation, so the checkpoints hold episodes in progress.
CROSSING = ["env.world.time_limit=20", "a2c.n_steps=8", "evolution.interval_episodes=2", "population.size=3",
            "population.worlds_per_worker=2", "run.max_wall_time_s=null",
            'curriculum=[{name: tiny, world: {map: "20_20", num_agents: 2, num_dynamic: 2, goal_range: 5}}]']


def population(config, run_dir):
    """``config``'s members in this process (LocalHandles) and the coordinator over them."""
    from mapper_pbt.population.coordinator import Coordinator
    from mapper_pbt.population.local import LocalHandle
    from mapper_pbt.population.member import Member, member_seed

    members = {i: LocalHandle(Member(i, config, run_dir, "run", member_seed(config.run.seed, i)))
               for i in range(config.population.size)}
    return members, Coordinator(config, run_dir, "run", config.run.seed, members=members)


def synthetic_run(run_dir: Path, run_id: str, config_path: str, generations: int = 3, members: int = 3,
                  k: int = 2, seed: int = 0, init_from: dict | None = None) -> None:
    """A finished run of ``config_path`` without training: plausible episodes, updates and selection rows
    (``init_from``: the manifest's record of where its weights came from, as ``train --init-from`` writes)."""
    import datetime as dt

    import numpy as np

    from mapper_pbt.config import load_config
    from mapper_pbt.results import tables as results

    rng = np.random.default_rng(seed)
    start = dt.datetime(2026, 1, 1, tzinfo=dt.UTC)
    with results.ResultWriter(run_dir, run_id) as writer:
        writer.write_manifest(load_config(config_path).model_dump_json(), start, status="completed",
                              end_time=start + dt.timedelta(seconds=60), git_revision="0" * 40,
                              init_from_json=init_from)
        for g in range(generations):
            returns = dict.fromkeys(range(members), 0.0)
            for m in range(members):
                for e in range(k):
                    success = float(rng.uniform())
                    value = float(rng.normal(-20 + 5 * g, 3))
                    returns[m] += value
                    writer.append("episodes", [{
                        "stage": "stage1", "generation": g, "member_id": m, "episode": g * k + e, "return": value,
                        "success_rate": success, "all_success": success > 0.9, "collision_rate": float(rng.uniform()),
                        "steps": 32, "env_steps": (g * k + e + 1) * 128, "wall_time_s": float(g * k + e)}])
                writer.append("updates", [{"generation": g, "member_id": m, "update": g, "policy_loss": 0.1,
                                           "value_loss": 1.0, "entropy": 2.0 - 0.1 * g, "grad_norm": 1.0,
                                           "samples_per_s": 100.0}])
            best = max(returns, key=returns.get)
            for m in range(members):
                p = 0.0 if m == best else 0.5
                draw = float(rng.uniform())
                writer.append("selection", [{
                    "generation": g, "member_id": m, "accumulated_return": returns[m],
                    "normalized_return": returns[m] / 10, "p_replace": p, "draw": draw, "replaced": draw < p,
                    "source_member_id": best if draw < p else m, "best_member_id": best, "selection_s": 0.001,
                    "copy_s": 0.01}])
