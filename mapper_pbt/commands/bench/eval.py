"""``mapper-pbt bench eval``: a learned policy's evaluation episodes played by the evaluation controller and by
an earlier path (``--before``: the network in NCHW memory format, or a forward over every agent), alternated;
agent-steps per CPU-second, their ratio, and whether both played the same episodes.
"""

from __future__ import annotations

import json
import time
from typing import Any

import numpy as np

#: ``before``'s paths: the controller's options that differ from the evaluation's default (both on is the default)
EVAL_PATHS = {"nchw": {"channels_last": False}, "full-forward": {"infer_resting": True}}
_EVAL_LABELS = {"nchw": "network in NCHW memory format (before)",
                "full-forward": "forward over every agent, resting ones too (before)"}


def bench_eval(method: str, world: dict[str, Any], episodes: int, repeats: int, greedy: bool = False,
               seed: int = 0, before: str = "nchw") -> dict[str, Any]:
    """A learned policy's evaluation episodes (seeds ``seed`` .. ``seed + episodes - 1``) played by the
    evaluation controller (channels_last network, no forward for agents resting on their goal) and by an
    earlier path (``before``: :data:`EVAL_PATHS`), alternated ``repeats`` times after a warm-up of both:
    agent-steps per CPU-second (controller plus world), CPU-time medians and their ratio, and whether the two
    played the same episodes."""
    from ...errors import ConfigError

    for flag, value in (("--episodes", episodes), ("--repeats", repeats)):
        if value < 1:
            raise ConfigError(f"{flag} {value}: expected an integer >= 1")
    if before not in EVAL_PATHS:
        raise ConfigError(f"--before {before!r}: expected one of {sorted(EVAL_PATHS)}")
    import dataclasses

    import torch

    from ...evaluation.episode import play
    from ...learning.policy_io import policy_controller, training_env

    torch.set_num_threads(1)
    env = training_env(method, world=world, where="bench eval world options")
    paths = {"default": {}, "before": EVAL_PATHS[before]}
    controllers = {name: policy_controller(method, env, greedy=greedy, **options) for name, options in paths.items()}

    def episodes_of(controller: Any) -> dict[str, Any]:
        played, cpu, wall, agent_steps, decide = [], time.process_time(), time.perf_counter(), 0, 0.0
        for s in range(seed, seed + episodes):
            controller.reseed(s)
            episode = play(env, controller, s)
            played.append(episode.metrics)
            agent_steps += (episode.metrics.steps if episode.metrics else 0) * env.world.num_agents
            decide += episode.decide_s
        cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
        return {"metrics": played, "cpu_s": cpu, "wall_s": wall, "decide_s": decide, "agent_steps": agent_steps,
                "agent_steps_per_cpu_s": agent_steps / max(cpu, 1e-9)}

    def same(a: list[Any], b: list[Any]) -> bool:
        for x, y in zip(a, b, strict=True):
            if (x is None) != (y is None):
                return False
            if x is not None and not all(np.array_equal(getattr(x, f.name), getattr(y, f.name))
                                         for f in dataclasses.fields(x)):
                return False
        return True

    warm = {name: episodes_of(c) for name, c in controllers.items()}  # warm-up: kernels, first allocations
    runs: dict[str, list[dict[str, Any]]] = {name: [] for name in paths}
    for _ in range(repeats):
        for name, controller in controllers.items():
            runs[name].append(episodes_of(controller))
    metrics = warm["default"]["metrics"]
    out: dict[str, Any] = {
        "benchmark": "eval", "method": method, "world": dict(world), "acting": "greedy" if greedy else "sampled",
        "episodes": episodes, "repeats": repeats, "seed": seed, "against": before,
        "steps_per_episode": [m.steps if m else None for m in metrics],
        "success_rate": float(np.mean([m.success_rate for m in metrics if m])) if any(metrics) else None,
        "same_episodes": same(warm["default"]["metrics"], warm["before"]["metrics"])}
    for name in paths:
        rates = [r["agent_steps_per_cpu_s"] for r in runs[name]]
        out[name] = {"agent_steps_per_cpu_s": rates, "median": float(np.median(rates)),
                     "decide_share": float(sum(r["decide_s"] for r in runs[name])
                                           / max(sum(r["wall_s"] for r in runs[name]), 1e-9))}
    out["ratio"] = out["default"]["median"] / out["before"]["median"]
    return out


def format_eval(result: dict[str, Any]) -> str:
    w = result["world"]
    lines = [f"eval bench: {result['method']} ({result['acting']}) on {w.get('map')}, {w.get('num_agents')} agents, "
             f"{w.get('num_dynamic')} dynamic obstacles; {result['episodes']} episodes x {result['repeats']} "
             f"alternations; steps per episode {result['steps_per_episode']}, success {result['success_rate']:.3f}"]
    for name, label in (("default", "evaluation controller (default)"), ("before", _EVAL_LABELS[result["against"]])):
        r = result[name]
        lines.append(f"  {label}: agent-steps per CPU-second median {r['median']:,.0f} (runs "
                     + " / ".join(f"{v:,.0f}" for v in r["agent_steps_per_cpu_s"])
                     + f"); controller {100 * r['decide_share']:.0f}% of the wall time")
    lines.append(f"  ratio default / before (CPU-time medians): {result['ratio']:.3f}; "
                 f"same episodes: {'yes' if result['same_episodes'] else 'NO'}")
    return "\n".join(lines)


def main(args: Any) -> int:
    """``mapper-pbt bench eval``: a learned policy's evaluation episodes, the default controller vs ``--before``."""
    world: dict[str, Any] = {"map": args.map, "num_agents": args.agents, "num_dynamic": args.dynamic,
                             "goal_range": args.goal_range}
    if args.time_limit is not None:
        world["time_limit"] = args.time_limit
    result = bench_eval(args.method, world, args.episodes, args.repeats, greedy=args.greedy, seed=args.seed,
                        before=getattr(args, "before", "nchw"))
    print(format_eval(result))
    if args.json:
        print(json.dumps(result))
    return 0
