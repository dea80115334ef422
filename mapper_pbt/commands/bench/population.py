"""``mapper-pbt bench population``: what a generation costs as the population grows.

For each size N of ``--sizes`` one short run of the paper's scheme (``interaction: shared``; with N larger
than the agents per world the worlds draw their members, ``population/slots.py``) on small worlds, a few
generations, the first one a warm-up left out of the figures::

    for N in sizes:
        config = the bench's small worlds + --config/--set, population.size = N, run.max_generations = G
        members: Ray actors (the embedded Ray, or the cluster at --address), or --local: LocalHandles in this
                 process (no process per member: the algorithm's own cost, without Ray);
                 --members-per-actor k (population.members_per_actor): k members per actor process
                 (population/host.py), ceil(N / k) processes
        coordinator.step() G times; per generation after the first:
            wall time, split into rollout, learn and the members' row writes (the shared rounds, divided as
            the members' own sample / update / write times divide), selection, weight copies, selection
            rows, checkpoints, compaction (coordinator summary ``phases_s``)
            bytes through the object store: the weights the hosts installed and the pieces the learners took
            from other hosts (``traffic``); weight installs
            resident memory per member (each process's /proc/self/statm shared out over the members it
            holds: per member actor, per host of k members, or the one process with --local), agent-steps/s
            and agent-steps/s per core

Agent-steps/s per core divides by the cores the run could use: min(N x member_cpus, the machine's or
cluster's CPUs). A loaded machine lowers every figure alike; the lines say the machine and its load.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from typing import Any

import numpy as np

from ...config import Config, load_config
from ...population.coordinator import Coordinator
from ...population.host import local_population
from ...population.slots import draws_members
from ...results.run_dir import RunDir

#: Small worlds: a generation of a few seconds per member on one core.
SMALL_WORLDS = ["population.interaction=shared", "population.worlds_per_worker=2", "a2c.n_steps=16",
                "evolution.interval_episodes=8", "env.world.time_limit=32", "run.compact_results=true",
                'curriculum=[{name: bench, world: {map: "20_20", num_agents: 4, num_dynamic: 4, goal_range: 5}}]']


def bench_config(config_path: str | None, overrides: list[str], size: int, generations: int,
                 cores: float, members_per_actor: int | None = None) -> Config:
    hosting = [] if members_per_actor is None else [f"population.members_per_actor={min(members_per_actor, size)}"]
    base = load_config(config_path, [*SMALL_WORLDS, *overrides])
    # The machine's cores shared out: N actors on a small machine each reserve a share (a scheduling token).
    member_cpus = min(base.population.member_cpus, max(0.01, cores / size))
    return load_config(config_path, [*SMALL_WORLDS, *overrides, f"population.size={size}",
                                     f"run.max_generations={generations}", f"population.member_cpus={member_cpus:g}",
                                     *hosting])


def per_member(pids: list[int], resident: list[int]) -> list[int]:
    """Each member's share of its process's resident bytes (``pids[i]``, ``resident[i]``: member i's process
    and that process's RSS): a process of k members counts RSS / k for each."""
    count = {pid: pids.count(pid) for pid in pids}
    return [int(r) // count[pid] for pid, r in zip(pids, resident, strict=True)]


def _machine() -> dict[str, Any]:
    model = ""
    try:
        with open("/proc/cpuinfo") as handle:
            model = next((line.split(":", 1)[1].strip() for line in handle if line.startswith("model name")), "")
    except OSError:
        pass
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return {"cpu_model": model or platform.processor(), "cpus": os.cpu_count() or 1, "load_1min": load}


def _run(config: Config, run_dir: RunDir, local: bool) -> tuple[list[dict[str, Any]], list[int], float]:
    """Every generation's summary, each member's resident bytes at the end, and the cores available."""
    size = config.population.size
    if local:
        handles, threads = local_population(config, run_dir, "bench")
        coordinator = Coordinator(config, run_dir, "bench", config.run.seed, members=handles)
        try:
            summaries = [coordinator.step() for _ in range(config.run.max_generations)]
            resident = [handles[0].resident_bytes.remote().result() // size] * size  # one process: its share
        finally:
            for handle in threads:
                handle.shutdown()
            coordinator.close()
        return summaries, resident, 1.0  # one Python process: the GIL lets it use about one core
    import ray

    from ...population import remote

    job = remote.launch(config, run_dir, run_dir.name)
    try:
        summaries = []
        while not summaries or not summaries[-1].done:
            summaries.append(job.step())
        handles = list(job.members.values())
        resident = per_member(ray.get([handle.pid.remote() for handle in handles]),
                              ray.get([handle.resident_bytes.remote() for handle in handles]))
    finally:
        job.close()
    return summaries, resident, min(size * config.population.member_cpus, remote.cluster_cpus())


def measure(config: Config, local: bool) -> dict[str, Any]:
    """One size's figures (module doc), the mean over the generations after the first."""
    with tempfile.TemporaryDirectory(prefix="mapper-bench-population-") as tmp:
        run_dir = RunDir.under(tmp, f"bench-n{config.population.size}")
        summaries, resident, cores = _run(config, run_dir, local)
    timed = [s for s in summaries[1:] if s.phases_s] or [s for s in summaries if s.phases_s]
    size = config.population.size
    per_generation: dict[str, list[float]] = {}
    for s in timed:
        phases = s.phases_s
        member_times = {k: sum(r.timings[k] for r in s.reports.values())
                        for k in ("sample", "update", "write")}
        total = sum(member_times.values()) or 1.0
        rounds = phases["train"]
        traffic = s.traffic or {}
        values = {
            "wall_s": sum(phases.values()),  # the generation end to end, compaction included
            "rollout_s": rounds * member_times["sample"] / total,
            "learn_s": rounds * member_times["update"] / total,
            "writing_s": rounds * member_times["write"] / total + phases["rows"] + phases["compact"],
            "selection_s": phases["selection"], "copy_s": phases["copy"], "checkpoint_s": phases["checkpoint"],
            "agent_steps": s.agent_steps, "weight_installs": traffic.get("weight_installs", 0),
            "weight_bytes": traffic.get("weight_bytes", 0), "piece_bytes": traffic.get("piece_bytes", 0),
            "rounds": traffic.get("rounds", 0), "max_policy_lag": traffic.get("max_policy_lag", 0),
        }
        for key, value in values.items():
            per_generation.setdefault(key, []).append(float(value))
    mean = {key: float(np.mean(v)) for key, v in per_generation.items()}
    wall = mean["wall_s"]
    agents = config.stage_env(0).world.num_agents
    overhead = mean["selection_s"] + mean["copy_s"] + mean["checkpoint_s"] + mean["writing_s"]
    return {
        "size": size, "agents_per_world": agents, "draws_members": draws_members(size, agents),
        "worlds_per_member": config.population.worlds_per_worker, "generations": len(timed),
        "mode": "local" if local else "ray", "members_per_actor": config.population.members_per_actor,
        "cores": cores, **mean,
        "bytes_per_generation": mean["weight_bytes"] + mean["piece_bytes"],
        "agent_steps_per_s": mean["agent_steps"] / wall,
        "agent_steps_per_s_per_core": mean["agent_steps"] / wall / cores,
        "overhead_share": overhead / wall,
        "resident_mb_per_member": float(np.mean(resident)) / 2**20 if resident else float("nan"),
        "installs_per_round": mean["weight_installs"] / max(1.0, mean["rounds"]),
    }


def line(result: dict[str, Any]) -> str:
    r = result
    scheme = "drawn" if r["draws_members"] else "all"
    hosted = f", {r['members_per_actor']}/actor" if r.get("members_per_actor", 1) > 1 else ""
    return (f"N {r['size']:3d} ({scheme}, {r['mode']}{hosted}) | gen {r['wall_s']:6.2f} s: "
            f"rollout {r['rollout_s']:5.2f} learn {r['learn_s']:5.2f} selection {r['selection_s']:.3f} copies "
            f"{r['copy_s']:.3f} checkpoint {r['checkpoint_s']:.3f} writing {r['writing_s']:.3f} "
            f"({100 * r['overhead_share']:.1f}% outside rollout+learn) | "
            f"{r['bytes_per_generation'] / 2**20:7.1f} MB/gen "
            f"({r['installs_per_round']:.0f} installs/round, lag {r['max_policy_lag']:.0f}) | "
            f"{r['resident_mb_per_member']:5.0f} MB/member | {r['agent_steps_per_s']:6.0f} agent-steps/s, "
            f"{r['agent_steps_per_s_per_core']:6.0f} per core ({r['cores']:g} cores)")


def main(args: argparse.Namespace) -> int:
    """``mapper-pbt bench population --sizes 4,8,16,32 [--generations G] [--members-per-actor K,...] [--local]
    [--address A] [--json]``: every size with every K of ``--members-per-actor`` (default: the config's)."""
    sizes = [int(v) for v in str(args.sizes).split(",") if v.strip()]
    chosen = getattr(args, "members_per_actor", None)
    hostings = [None] if not chosen else [int(v) for v in str(chosen).split(",") if v.strip()]
    machine = _machine()
    print(f"population bench: {machine['cpu_model']}, {machine['cpus']} CPUs, load {machine['load_1min']:.1f} "
          f"(1 min) at the start; {args.generations} generations per size, the first a warm-up", flush=True)
    connected = False
    if not args.local:
        from ...population import remote

        connected = remote.connect(args.address, num_cpus=os.cpu_count())
    results = []
    try:
        for size in sizes:
            for hosting in hostings:
                cores = float(os.cpu_count() or 1)
                if not args.local:
                    from ...population import remote

                    cores = remote.cluster_cpus()
                config = bench_config(args.config, args.overrides, size, args.generations, cores, hosting)
                start = time.perf_counter()
                result = measure(config, args.local)
                result["bench_s"] = time.perf_counter() - start
                result["load_1min"] = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
                results.append(result)
                print(line(result), flush=True)
    finally:
        if connected:
            from ...population import remote

            remote.disconnect()
    if args.json:
        print(json.dumps({"benchmark": "population", "machine": machine, "results": results}))
    return 0
