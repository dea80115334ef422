"""How a trained policy acts on drawn layouts under other guidance and with blocked moves masked, without
any training (issue 12, docs/experiments/general/README.md "Acting on new layouts").

    python docs/experiments/general/acting_probe.py [--policy mapper] [--maps 12] [--output probe.parquet]

Plays the policy (sampled actions) on ``--maps`` warehouse layouts (41 x 57, 30 agents, 20 dynamic
obstacles) and random layouts (37 x 29, density 0.22, 20 agents, 15 dynamic obstacles), one episode per map,
under each variant: the paper's waypoints every 5 cells, every 2 or 1 cells, the authors' code's "carrot"
(A* every step around the entities in view, the waypoint 1-5 path cells ahead), each with and without
``model.mask_blocked_moves``. Map seeds and episode seeds carry the training domain's bit 45 (never an
evaluation seed, ``mapper_pbt.seeds``), so nothing here is tuned on ``jobs/eval/generated.yaml``. One row per
(variant, kind, map) to ``--output``; a summary line per (variant, kind) to stdout.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import pandas as pd
import torch

from mapper_pbt import seeds
from mapper_pbt.evaluation.episode import play
from mapper_pbt.learning.policy_io import load_checkpoint, policy_controller, training_env

KINDS = {
    "warehouse": ("generate:warehouse?height=41&width=57&seed={seed}", 30, 20),
    "random": ("generate:random?height=37&width=29&density=0.22&seed={seed}", 20, 15),
}
GUIDANCE = {
    "waypoints5": {},
    "waypoints2": {"waypoint_interval": 2},
    "waypoints1": {"waypoint_interval": 1},
    "carrot1": {"mode": "carrot", "carrot_lookahead": 1},
    "carrot2": {"mode": "carrot", "carrot_lookahead": 2},
    "carrot3": {"mode": "carrot", "carrot_lookahead": 3},
    "carrot5": {"mode": "carrot", "carrot_lookahead": 5},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="mapper")
    parser.add_argument("--maps", type=int, default=12)
    parser.add_argument("--guidance", nargs="*", default=list(GUIDANCE), choices=list(GUIDANCE))
    parser.add_argument("--output", default="acting_probe.parquet")
    args = parser.parse_args()
    torch.set_num_threads(1)
    source = load_checkpoint(args.policy)
    rows = []
    for masked in (False, True):
        model = source.config.model.model_copy(update={"mask_blocked_moves": masked})
        ckpt = dataclasses.replace(source, config=source.config.model_copy(update={"model": model}))
        for name in args.guidance:
            for kind, (spec, agents, dynamic) in KINDS.items():
                start = time.perf_counter()
                for k in range(args.maps):
                    world = {"map": spec.format(seed=seeds.MAP_SEED_DOMAIN | (1000 + k)), "num_agents": agents,
                             "num_dynamic": dynamic, "goal_range": None}
                    env = training_env(source, world=world, guidance=GUIDANCE[name], where="acting probe")
                    controller = policy_controller(ckpt, env, greedy=False)
                    controller.reseed(k)
                    m = play(env, controller, seeds.MAP_SEED_DOMAIN | (5000 + k)).metrics
                    rows.append({"guidance": name, "masked": masked, "kind": kind, "map": k, "steps": m.steps,
                                 "success": m.success_rate, "static": m.collisions_static / agents,
                                 "agent": m.collisions_agent / agents, "dynamic": m.collisions_dynamic / agents})
                frame = pd.DataFrame(rows[-args.maps:])
                print(f"{kind:9s} {name:10s} masked={masked!s:5s}: success {frame.success.mean():.3f}, per agent "
                      f"static {frame.static.mean():5.1f} agent {frame.agent.mean():4.1f} dynamic "
                      f"{frame.dynamic.mean():4.1f}, steps {frame.steps.mean():.0f} "
                      f"({time.perf_counter() - start:.0f} s)", flush=True)
                pd.DataFrame(rows).to_parquet(args.output, index=False)
    summary = pd.DataFrame(rows).groupby(["masked", "guidance", "kind"]).success.mean().unstack()
    print(summary.round(3).to_string())


if __name__ == "__main__":
    main()
