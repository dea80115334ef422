"""Why the agents that fail fail: play episodes of a policy on one generated layout and list, for every agent not
home at the end, how far it still is, how often it moved, and how often it stood still beside another entity.

    python docs/experiments/code_recipe/stuck.py POLICY MAP AGENTS DYNAMIC FIRST LAST [--act FIELD=VALUE ...]
        [--show SEED:AGENT:T1,T2,...]
    python docs/experiments/code_recipe/stuck.py mapper-code "generate:rooms?height=35&width=35&room=3..6&door=1" \
        16 10 0 4 --show 2:13:0,263

Episode seeds are 2^44 + k (bit 44: neither the training seeds' bit 45 nor the evaluation suites' bit 46), so no
episode here is one that trained or evaluates a policy. A diagnostic for reading, not a result: nothing here is
packed or quoted as a figure. ``--show`` prints the map at the given steps with that agent (@), its waypoint (w),
its goal (G), other agents (A, a when home) and dynamic obstacles (o).
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from mapper_pbt.evaluation.episode import load_controller, play
from mapper_pbt.learning import acting
from mapper_pbt.learning.policy_io import load_checkpoint, training_env, with_acting

SEED_BASE = 1 << 44


def board(frame, agent: int) -> str:
    grid = np.full(frame.obstacles.shape, ".", dtype="<U1")
    grid[frame.obstacles] = "#"
    for j, (r, c) in enumerate(frame.agent_pos):
        if frame.agent_visible[j]:
            grid[r, c] = "a" if frame.agent_done[j] else "A"
    for r, c in frame.dynamic_pos:
        grid[r, c] = "o"
    grid[tuple(frame.agent_goal[agent])] = "G"
    if grid[tuple(frame.waypoints[agent])] == ".":
        grid[tuple(frame.waypoints[agent])] = "w"
    grid[tuple(frame.agent_pos[agent])] = "@"
    return "\n".join("".join(row) for row in grid)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("policy"), parser.add_argument("map")
    parser.add_argument("agents", type=int), parser.add_argument("dynamic", type=int)
    parser.add_argument("first", type=int), parser.add_argument("last", type=int)
    parser.add_argument("--act", action="append", default=[], metavar="FIELD=VALUE")
    parser.add_argument("--show", action="append", default=[], metavar="SEED:AGENT:T1,T2")
    args = parser.parse_args()
    torch.set_num_threads(1)
    override = acting.parse(args.act)
    # the policy's own world and reward on this layout; an acting override's guidance fields change the world too
    ckpt = with_acting(load_checkpoint(args.policy), override)
    env = training_env(ckpt, world={"map": args.map, "num_agents": args.agents, "num_dynamic": args.dynamic})
    shows = {}
    for text in args.show:
        seed, agent, steps = text.split(":")
        shows.setdefault(int(seed), []).append((int(agent), [int(t) for t in steps.split(",")]))
    for seed in range(args.first, args.last):
        controller = load_controller(args.policy, env, seed=seed, act=override)
        played = play(env, controller, seed=SEED_BASE + seed, record=True)
        frames, metrics = played.frames, played.metrics
        print(f"seed {seed}: success {metrics.success_rate:.3f}, {metrics.steps} steps")
        positions = np.array([f.agent_pos for f in frames])
        last = frames[-1]
        for i in np.flatnonzero(~last.agent_done):
            track = positions[:, i]
            moved = np.abs(np.diff(track, axis=0)).sum(axis=1) > 0
            beside = sum(1 for t in np.flatnonzero(~moved)
                         if (np.abs(np.concatenate([np.delete(frames[t].agent_pos, i, 0), frames[t].dynamic_pos])
                                    - track[t]).max(axis=1) <= 1).any())
            goal = last.agent_goal[i]
            print(f"  agent {i}: {np.abs(track[0] - goal).max()} -> {np.abs(track[-1] - goal).max()} cells from its "
                  f"goal (Chebyshev), moved {moved.sum()} of {len(moved)} steps, stood beside another entity {beside}")
        for agent, steps in shows.get(seed, []):
            for t in steps:
                frame = frames[min(t, len(frames) - 1)]
                print(f"step {t}: agent {agent} at {tuple(map(int, frame.agent_pos[agent]))}, waypoint "
                      f"{tuple(map(int, frame.waypoints[agent]))}, goal {tuple(map(int, frame.agent_goal[agent]))}")
                print(board(frame, agent))


if __name__ == "__main__":
    main()
