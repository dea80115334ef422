"""How often dynamic obstacles stay stuck for good without `world.dynamic_patience` (the authors' obstacles
never give up a goal), on the Table I settings, with LRA* agents (the strongest controller here).

    python docs/experiments/recipe/patience.py [--episodes 2] [--out docs/experiments/recipe/patience.parquet]

For each Table I setting (jobs/eval/table1.yaml) and each patience (10, the default before this
measurement, and None = never), the same seeded episodes (the suite's episode seeds) are played; a row per
episode records the agents' success, the episode length and `dynamic_stuck`: obstacles that had not moved
for 50 steps when the episode ended (mapper_pbt.world.views.STUCK_STEPS).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import pandas as pd

from mapper_pbt.evaluation.episode import load_controller
from mapper_pbt.evaluation.suite import Method, episode_seed, load_suite, method_env, play_episode

ROOT = Path(__file__).resolve().parents[3]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--suite", default=str(ROOT / "jobs" / "eval" / "table1.yaml"))
    parser.add_argument("--out", default=str(Path(__file__).resolve().parent / "patience.parquet"))
    args = parser.parse_args()
    suite = load_suite(args.suite)
    method = Method("lra_star", "lra_star")
    rows = []
    for setting in suite.settings:
        for patience in (10, None):
            env = method_env(method, setting, suite)
            env = env.model_copy(update={"world": env.world.model_copy(update={"dynamic_patience": patience})})
            for episode in range(args.episodes):
                seed = episode_seed(suite.seed, setting.name, episode)
                controller = load_controller("lra_star", env, seed=seed)
                start = time.perf_counter()
                metrics, _, _ = play_episode(env, controller, seed)
                rows.append({"setting": setting.name, "patience": "10" if patience else "never",
                             "episode": episode, "seed": seed, "num_dynamic": setting.num_dynamic,
                             "success_rate": metrics.success_rate, "steps": metrics.steps,
                             "dynamic_stuck": metrics.dynamic_stuck,
                             "stuck_share": metrics.dynamic_stuck / max(setting.num_dynamic, 1),
                             "seconds": time.perf_counter() - start})
                print(rows[-1], flush=True)
    frame = pd.DataFrame(rows)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    frame.to_parquet(args.out, index=False)
    print(frame.groupby(["setting", "patience"])[["success_rate", "stuck_share", "steps"]].mean().to_string())


if __name__ == "__main__":
    main()
