"""``mapper-pbt bench env``: world stepping with uniform random actions, agent-steps/s and the time split by
phase; ``--pogema`` beside POGEMA (in its own virtual environment), ``--against MAP`` beside another map,
alternated (CPU-time medians and their ratio).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ...config import env_config_from_kwargs

POGEMA_SCRIPT = r"""
import json, sys, time
import numpy as np
from pogema import GridConfig, pogema_v0
size, agents, density, seconds, seed = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4]), 0
config = GridConfig(size=size, num_agents=agents, density=density, seed=seed, max_episode_steps=10**9,
                    obs_radius=7, on_target="nothing")
env = pogema_v0(grid_config=config)
env.reset(seed=seed)
rng = np.random.default_rng(seed)
steps = 0
start = time.perf_counter()
while time.perf_counter() - start < seconds:
    env.step(rng.integers(0, 5, size=agents).tolist())
    steps += 1
elapsed = time.perf_counter() - start
print(json.dumps({"agent_steps_per_s": steps * agents / elapsed, "steps": steps}))
"""


def bench_env(map_name: str, agents: int, dynamic: int, seconds: float, worlds: int = 1, seed: int = 0,
              goal_range: int | None = None, pogema_python: str | None = None, **options: Any) -> dict[str, Any]:
    """Step ``worlds`` worlds with uniform random actions for ``seconds`` (after a warm-up that compiles
    the kernels) and report agent-steps/s with the time split by phase."""
    from ...world.batched import BatchedWorld

    config = env_config_from_kwargs(map=map_name, num_agents=agents, num_dynamic=dynamic, goal_range=goal_range,
                                    **options)
    world = BatchedWorld(config, num_worlds=worlds, seed=seed)
    world.reset()
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, 9, size=(64, worlds * agents))
    for step in range(5):  # warm-up: JIT compile (or load from cache)
        world.step(actions[step])
    for key in world.timings:
        world.timings[key] = 0.0
    steps = 0
    start = time.perf_counter()
    while True:
        world.step(actions[steps % 64])
        steps += 1
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            break
    split = {k: v / elapsed for k, v in world.timings.items()}
    split["python_overhead"] = max(0.0, 1.0 - sum(split.values()))
    result: dict[str, Any] = {
        "benchmark": "env", "map": map_name, "height": world.height, "width": world.width, "agents": agents,
        "dynamic": dynamic, "worlds": worlds, "steps": steps, "seconds": elapsed,
        "agent_steps_per_s": steps * worlds * agents / elapsed,
        "world_steps_per_s": steps * worlds / elapsed,
        "time_share": split,
        "episodes_finished": len(world.pop_finished()),
    }
    if pogema_python:
        density = float(np.mean(world.maps[0].obstacles))
        size = max(world.height, world.width)
        result["pogema"] = run_pogema(pogema_python, size, agents, density, seconds)
        peer = result["pogema"].get("agent_steps_per_s")
        if peer:
            result["ratio_vs_pogema"] = result["agent_steps_per_s"] / peer
    return result


def _drawn_options(pool: list[str], map_draw: str) -> dict[str, Any]:
    options: dict[str, Any] = {"map_draw": map_draw} if map_draw != "per_world" else {}
    if pool:
        options["map_pool"] = tuple(pool)
    return options


def _timed(world: Any, actions: np.ndarray, seconds: float) -> dict[str, Any]:
    """Step ``world`` for ``seconds`` of wall time: steps, CPU and wall seconds, the world's time split and the
    per-map work (maps drawn, goal fields computed) of this run alone."""
    before = dict(world.timings)
    drawn, fields = world.map_stats["maps_drawn"], world.map_stats["goal_fields"] + int(world.field_ready.sum())
    world.pop_finished()
    steps, cpu, start = 0, time.process_time(), time.perf_counter()
    while time.perf_counter() - start < seconds:
        world.step(actions[steps % len(actions)])
        steps += 1
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    episodes = len(world.pop_finished())
    fields = world.map_stats["goal_fields"] + int(world.field_ready.sum()) - fields
    return {"steps": steps, "wall_s": wall, "cpu_s": cpu, "episodes": episodes,
            "agent_steps_per_cpu_s": steps * world.num_worlds * world.num_agents / max(cpu, 1e-9),
            "time_share": {k: (world.timings[k] - before[k]) / wall for k in world.timings},
            "maps_drawn": world.map_stats["maps_drawn"] - drawn, "goal_fields": fields}


def bench_pair(first: dict[str, Any], against: dict[str, Any], seconds: float, repeats: int, worlds: int = 1,
               seed: int = 0) -> dict[str, Any]:
    """Two world settings (``env_config_from_kwargs`` options) timed side by side: ``repeats`` alternations of
    ``seconds`` each, after a warm-up of both; CPU-time medians (agent-steps per CPU-second) and their ratio,
    so a loaded machine slows both alike."""
    from ...world import BatchedWorld

    if repeats < 1:
        raise ValueError(f"--repeats {repeats}: expected >= 1")
    settings = {"first": first, "against": against}
    worlds_by = {}
    for name, options in settings.items():
        world = BatchedWorld(env_config_from_kwargs(**options), num_worlds=worlds, seed=seed)
        world.reset()
        actions = np.random.default_rng(seed).integers(0, 9, size=(64, worlds * world.num_agents))
        _timed(world, actions, min(1.0, seconds))  # warm-up: compile or load the kernels, first maps
        worlds_by[name] = (world, actions)
    runs: dict[str, list[dict[str, Any]]] = {name: [] for name in settings}
    for _ in range(repeats):
        for name, (world, actions) in worlds_by.items():
            runs[name].append(_timed(world, actions, seconds))
    out: dict[str, Any] = {"benchmark": "env-pair", "seconds": seconds, "repeats": repeats, "worlds": worlds}
    for name, options in settings.items():
        world = worlds_by[name][0]
        rates = [r["agent_steps_per_cpu_s"] for r in runs[name]]
        episodes = sum(r["episodes"] for r in runs[name])
        total_wall = sum(r["wall_s"] for r in runs[name])
        share = {k: sum(r["time_share"][k] * r["wall_s"] for r in runs[name]) / total_wall
                 for k in runs[name][0]["time_share"]}
        out[name] = {"options": options, "height": world.height, "width": world.width,
                     "agent_steps_per_cpu_s": rates, "median": float(np.median(rates)), "episodes": episodes,
                     "maps_drawn_per_episode": sum(r["maps_drawn"] for r in runs[name]) / max(episodes, 1),
                     "goal_fields_per_episode": sum(r["goal_fields"] for r in runs[name]) / max(episodes, 1),
                     "time_share": share}
    out["ratio"] = out["first"]["median"] / out["against"]["median"]
    return out


def format_pair(result: dict[str, Any]) -> str:
    lines = [f"env bench, side by side: {result['repeats']} alternations of {result['seconds']:.1f} s, "
             f"{result['worlds']} world(s)"]
    for name in ("first", "against"):
        r = result[name]
        o = r["options"]
        where = ", ".join(o["map_pool"]) if o.get("map_pool") else o["map"]
        lines.append(f"  {name:8s} {where} [{o.get('map_draw', 'per_world')}] ({r['height']}x{r['width']}), "
                     f"{o['num_agents']} agents, {o['num_dynamic']} dynamic obstacles")
        lines.append(f"           agent-steps per CPU-second: median {r['median']:,.0f} (runs "
                     + " / ".join(f"{v:,.0f}" for v in r["agent_steps_per_cpu_s"]) + ")")
        lines.append(f"           {r['episodes']} episodes; per episode {r['maps_drawn_per_episode']:.2f} maps "
                     f"drawn, {r['goal_fields_per_episode']:.1f} goal fields computed; time split: "
                     + ", ".join(f"{k} {100 * v:.1f}%" for k, v in r["time_share"].items()))
    lines.append(f"  ratio first / against (CPU-time medians): {result['ratio']:.3f}")
    return "\n".join(lines)


def run_pogema(python: str, size: int, agents: int, density: float, seconds: float) -> dict[str, Any]:
    """Time POGEMA (square map of ``size``, same agent count, 15x15 observations) in its own interpreter.

    POGEMA pins old numpy/pydantic/gymnasium, so it lives in a separate virtual environment
    (``make pogema-venv``) and is never a dependency of this project."""
    if not Path(python).exists():
        return {"error": f"pogema python {python!r} not found; create it with `make pogema-venv`"}
    try:
        out = subprocess.run([python, "-c", POGEMA_SCRIPT, str(size), str(agents), f"{density:.4f}",
                              str(seconds)], capture_output=True, text=True, timeout=seconds * 4 + 120,
                             env={**os.environ, "OMP_NUM_THREADS": "1"})
    except subprocess.TimeoutExpired:
        return {"error": "pogema benchmark timed out"}
    if out.returncode != 0:
        return {"error": out.stderr.strip().splitlines()[-1] if out.stderr.strip() else "pogema failed"}
    return json.loads(out.stdout.strip().splitlines()[-1])


def format_env(result: dict[str, Any]) -> str:
    share = result["time_share"]
    lines = [
        f"env bench: map {result['map']} ({result['height']}x{result['width']}), {result['agents']} agents, "
        f"{result['dynamic']} dynamic obstacles, {result['worlds']} world(s), {result['seconds']:.1f} s",
        f"  agent-steps/s: {result['agent_steps_per_s']:,.0f}   world-steps/s: {result['world_steps_per_s']:,.0f}",
        "  time split: " + ", ".join(f"{k} {100 * v:.1f}%" for k, v in share.items()),
    ]
    if "pogema" in result:
        peer = result["pogema"]
        if "error" in peer:
            lines.append(f"  POGEMA: {peer['error']}")
        else:
            lines.append(f"  POGEMA agent-steps/s (same size and agents, no dynamic obstacles): "
                         f"{peer['agent_steps_per_s']:,.0f}   ratio ours/POGEMA: {result['ratio_vs_pogema']:.2f}")
    return "\n".join(lines)


def default_pogema_python() -> str | None:
    candidate = Path(os.environ.get("MAPPER_POGEMA_PYTHON", ".venv-pogema/bin/python"))
    return str(candidate) if candidate.exists() else None


def main(args: Any) -> int:
    """``mapper-pbt bench env [--map] [--agents] [--dynamic] [--seconds] [--pool] [--against] [--pogema] [--json]``."""
    drawn = _drawn_options(args.pool, args.map_draw)
    if args.against:
        common = {"num_agents": args.agents, "num_dynamic": args.dynamic, "goal_range": args.goal_range}
        result = bench_pair({"map": args.map, **common, **drawn}, {"map": args.against, **common},
                            args.seconds, args.repeats, worlds=args.worlds, seed=args.seed)
        print(format_pair(result))
        if args.json:
            print(json.dumps(result))
        return 0
    pogema = args.pogema_python or (default_pogema_python() if args.pogema else None)
    if args.pogema and pogema is None:
        print("POGEMA venv not found: run `make pogema-venv` or pass --pogema-python PATH", file=sys.stderr)
    result = bench_env(args.map, args.agents, args.dynamic, args.seconds, worlds=args.worlds, seed=args.seed,
                       goal_range=args.goal_range, pogema_python=pogema, **drawn)
    print(format_env(result))
    if args.json:
        print(json.dumps(result))
    return 0
