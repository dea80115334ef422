"""`mapper-pbt train` on real Ray with maps drawn per episode (issue 12): members and remote rollout-worker
actors draw their maps from a tiny pool, and every episode row names a map that rebuilds from the name."""

import subprocess
import sys
from pathlib import Path

import pytest

from mapper_pbt import results
from mapper_pbt.world.maps import load_map

pytestmark = pytest.mark.ray

ROOT = Path(__file__).resolve().parents[2]
POOL = '["20_20", "generate:warehouse?height=10..14&width=12..16&shelf_length=3&margin=1"]'


def test_train_with_rollout_worker_actors_on_a_drawn_pool(tmp_path, ray_head):
    overrides = ["env.world.time_limit=16", "population.size=2", "population.member_cpus=0.5",
                 "population.num_rollout_workers=1", "population.worker_cpus=0.5",
                 "population.worlds_per_worker=2", "evolution.interval_episodes=2", "a2c.n_steps=8",
                 "run.max_generations=2", "run.max_wall_time_s=null", "population.member_timeout_s=120",
                 f"curriculum.0.world.map_pool={POOL}", "curriculum.0.world.map_draw=per_episode"]
    # On the session's local Ray head (conftest.ray_head), as a driver of its own job.
    command = [sys.executable, "-m", "mapper_pbt.cli", "train", str(ROOT / "jobs" / "smoke.yaml"),
               "--output", str(tmp_path), "--run-id", "pool", *[x for o in overrides for x in ("--set", o)],
               "--address", ray_head.address]
    done = subprocess.run(command, cwd=ROOT, env=ray_head.env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
    episodes = results.read(tmp_path / "pool", "episodes")
    assert set(episodes.generation) == {0, 1} and len(episodes) >= 8
    names = set(episodes["map"])
    assert any(name.startswith("generate:warehouse") and "&seed=" in name for name in names), names
    for name in names:
        assert load_map(name).height <= 20
