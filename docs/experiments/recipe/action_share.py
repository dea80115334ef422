"""How a trained run's policy acts on its own stage-1 task: the share of each action over agent-steps that
still act, and the success rate (docs/experiments/recipe/README.md: does the paper's plain A2C collapse onto 'wait'?).

    python docs/experiments/recipe/action_share.py RUN_DIR [RUN_DIR ...] [--episodes 5]

Each run's best member of its latest complete generation (mapper_pbt.load_policy), actions sampled as in
training, on `jobs/stage1.yaml`'s world (20x20, 4 agents, 10 dynamic obstacles, goal range 7), episode seeds
0..episodes-1 of the public parallel_env.
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

from mapper_pbt import load_policy
from mapper_pbt.world.actions import ACTION_NAMES

WORLD = {"map": "20_20", "num_agents": 4, "num_dynamic": 10, "goal_range": 7}


def action_share(run_dir: Path, episodes: int) -> tuple[dict[str, float], float]:
    policy = load_policy(run_dir)
    counts: Counter[int] = Counter()
    reached = total = 0
    for seed in range(episodes):
        env = policy.parallel_env(seed=seed, **WORLD)
        observations, _ = env.reset(seed=seed)
        done: set[str] = set()
        while env.agents:
            actions = policy.act(observations)
            # observations still hold an agent on the step after it reached its goal: not counted as acting
            counts.update(a for agent, a in actions.items() if agent not in done)
            observations, _, terminations, _, _ = env.step(actions)
            done |= {agent for agent, ended in terminations.items() if ended}
        reached += len(done)
        total += WORLD["num_agents"]
    steps = sum(counts.values())
    return {name: counts[i] / steps for i, name in enumerate(ACTION_NAMES)}, reached / total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--episodes", type=int, default=5)
    args = parser.parse_args()
    print("| run | " + " | ".join(ACTION_NAMES) + " | agents on their goal |")
    print("|" + " --- |" * (len(ACTION_NAMES) + 2))
    for run in args.runs:
        share, success = action_share(run, args.episodes)
        print(f"| {run.name} | " + " | ".join(f"{share[n]:.2f}" for n in ACTION_NAMES) + f" | {success:.2f} |")


if __name__ == "__main__":
    main()
