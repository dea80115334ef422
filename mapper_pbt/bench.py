"""Benchmarks users can run: ``mapper-pbt bench env`` (world stepping), ``mapper-pbt bench train`` and
``mapper-pbt bench eval`` (a learned policy's evaluation episodes).

Machines are shared and noisy, so a benchmark reports ratios against a peer measured in the same run
(POGEMA for the world, the network's own bound for training), never a bare absolute.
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

from .config import env_config_from_kwargs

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
    from .world.batched import BatchedWorld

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
    from .world import BatchedWorld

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


def main_env(args: Any) -> int:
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
    from .errors import ConfigError

    for flag, value in (("--episodes", episodes), ("--repeats", repeats)):
        if value < 1:
            raise ConfigError(f"{flag} {value}: expected an integer >= 1")
    if before not in EVAL_PATHS:
        raise ConfigError(f"--before {before!r}: expected one of {sorted(EVAL_PATHS)}")
    import dataclasses

    import torch

    from .evaluation.episode import play
    from .learning.policy_io import policy_controller, training_env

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


def main_eval(args: Any) -> int:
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


def main_population(args: Any) -> int:
    """``mapper-pbt bench population``: a generation's cost as the population grows (population/popbench)."""
    from .population.popbench import main as run

    return run(args)


def main_train(args: Any) -> int:
    """``mapper-pbt bench train``: the network bound against end-to-end A2C agent-steps/s (trainbench)."""
    from .population.trainbench import main_train as run

    return run(args)


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform

    return platform.processor() or "unknown"


def bench_render(map_name: str = "120_130", agents: int = 150, dynamic: int = 40, steps: int = 512,
                 policy: str = "random", seed: int = 0, seconds: float = 5.0, zoom: int = 1,
                 keep: str | None = None) -> dict[str, Any]:
    """The replay page of one ``steps``-step episode (the world's time limit set to ``steps``, so it plays all
    of them): its size in bytes, and its frame rate in a real headless Chromium drawing one step per
    ``requestAnimationFrame`` with every layer on (``window.replay.benchmark``), at ``zoom``."""
    import tempfile

    from .browser import chromium, console_errors, open_page
    from .evaluation.episode import load_controller, play
    from .world.replay import save_replay

    env = env_config_from_kwargs(map=map_name, num_agents=agents, num_dynamic=dynamic, goal_range=None,
                                 time_limit=steps)
    started = time.perf_counter()
    played = play(env, load_controller(policy, env, seed=seed), seed=seed, max_steps=steps, trajectory=True)
    play_s = time.perf_counter() - started
    with tempfile.TemporaryDirectory(prefix="mapper-bench-render-") as folder:
        page = Path(keep) if keep else Path(folder) / "episode.html"
        started = time.perf_counter()
        save_replay(played.trajectory, page, title=f"bench render: {policy} on {map_name}")
        write_s = time.perf_counter() - started
        size = page.stat().st_size
        with chromium() as driver:
            started = time.perf_counter()
            open_page(driver, page)
            load_s = time.perf_counter() - started
            driver.execute_script("window.replay.select(0)")  # the selected agent's path and trail drawn too
            if zoom != 1:
                driver.execute_script(f"const z = document.getElementById('zoom'); z.value = '{zoom}'; "
                                      "z.dispatchEvent(new Event('change'))")
            frames = driver.execute_async_script(
                "const done = arguments[arguments.length - 1]; window.replay.benchmark(arguments[0]).then(done)",
                int(1000 * seconds))
            errors = console_errors(driver)
            version = driver.capabilities.get("browserVersion", "?")
    trajectory = played.trajectory
    return {"map": map_name, "agents": agents, "dynamic": dynamic, "steps": trajectory.steps, "policy": policy,
            "collisions": int(len(trajectory.collisions)), "path_versions": len(trajectory.paths),
            "page_bytes": size, "play_s": play_s, "write_s": write_s, "load_s": load_s, "fps": frames["fps"],
            "frames": frames["frames"], "draw_ms_mean": frames["drawMsMean"], "canvas": frames["canvas"],
            "zoom": zoom, "console_errors": errors, "chromium": version, "cpu": _cpu_model(),
            "cpus": os.cpu_count()}


def format_render(result: dict[str, Any]) -> str:
    return (f"render bench: {result['policy']} on {result['map']}, {result['agents']} agents, {result['dynamic']} "
            f"dynamic obstacles, {result['steps']} steps ({result['collisions']} collisions, "
            f"{result['path_versions']} path versions)\n"
            f"  page: {result['page_bytes'] / 1e6:.2f} MB ({result['page_bytes']:,} bytes), written in "
            f"{result['write_s']:.2f} s, ready in Chromium {result['chromium']} after {result['load_s']:.2f} s\n"
            f"  frame rate: {result['fps']:.1f} fps over {result['frames']} requestAnimationFrame frames, one step "
            f"each (draw {result['draw_ms_mean']:.2f} ms mean), canvas {result['canvas'][0]}x{result['canvas'][1]} "
            f"(zoom {result['zoom']}x), headless, --disable-gpu\n"
            f"  machine: {result['cpu']} ({result['cpus']} CPUs); console errors: {len(result['console_errors'])}")


def main_render(args: Any) -> int:
    """``mapper-pbt bench render``: the replay page's size and frame rate in headless Chromium."""
    result = bench_render(args.map, args.agents, args.dynamic, args.steps, args.policy, args.seed, args.seconds,
                          args.zoom, args.keep)
    print(format_render(result))
    if args.json:
        print(json.dumps(result))
    return 0
