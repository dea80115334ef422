"""``mapper-pbt bench render``: the replay page of one episode, its size and its frame rate in a real headless
Chromium (``requestAnimationFrame``, one step a frame, every layer drawn; :mod:`mapper_pbt.browser`).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

from ...config import env_config_from_kwargs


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

    from ...browser import chromium, console_errors, open_page
    from ...evaluation.episode import load_controller, play
    from ...world.replay import save_replay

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


def main(args: Any) -> int:
    """``mapper-pbt bench render``: the replay page's size and frame rate in headless Chromium."""
    result = bench_render(args.map, args.agents, args.dynamic, args.steps, args.policy, args.seed, args.seconds,
                          args.zoom, args.keep)
    print(format_render(result))
    if args.json:
        print(json.dumps(result))
    return 0
