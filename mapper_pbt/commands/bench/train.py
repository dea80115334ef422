"""``mapper-pbt bench train``: what the network allows per agent-step, against what one member achieves.

Both figures come from the same run on the same machine (a shared machine is noisy; the ratio is what
carries over):

1. The network bound. On synthetic data of the rollout's shapes (B = worlds_per_worker x own agents per
   world, T = a2c.n_steps): the batched inference forward at batch B, and the learner's update (bootstrap
   forward, forward, backward, Adam step) on a [T, B] batch with every sample active. Each agent-step needs
   one of each, so the bound is 1 / (1 / inference + 1 / training) samples/s.
2. End to end: one in-process Member (rollout worker, real worlds, A2C updates, result rows) training for
   the remaining time; agent-steps/s = the rollouts' agent-steps over the wall time. Agents resting on
   their goal are stepped but not trained on (``active_share`` says how many were), so where many arrive
   the ratio can exceed 1. ``cpu_us_per_agent_step``: this process's CPU time (all its threads) over the
   same agent-steps, the figure that carries over between a busy and an idle machine better than wall time.

``--init-from POLICY_OR_RUN`` starts the end-to-end member (every member, for ``shared``) from trained weights
instead of a fresh network, as ``train --init-from`` does (a shipped policy, a run directory's best member of its
latest complete generation, or a member checkpoint, checked against the config's network): agents then reach
their goals as in a run's later generations, and the resting ones are stepped but not trained on. The bound
does not depend on the weights (synthetic data).

The last line (with ``--json``) is one JSON object with ``learner_bound_samples_per_s``,
``end_to_end_agent_steps_per_s`` and ``ratio`` (end to end / bound), plus the phase split (and, with
``--init-from``, ``init_from``: where the weights came from, as a run's manifest records it).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import threading
import time
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from ...config import Config, load_config
from ...learning import checkpoint
from ...learning.learner import A2CLearner, Policy, RolloutBatch
from ...population.member import Member, member_seed
from ...population.rollout import opponent_count
from ...population.slots import draws_members, routes
from ...population.train import initial_weights
from ...results import tables as results
from ...results.run_dir import RunDir


def _synthetic_batch(config: Config, horizon: int, batch: int, rng: np.random.Generator) -> RolloutBatch:
    image = config.env.observation.image_shape
    # Values in the observation's range (-1..1); the network's cost does not depend on them.
    return RolloutBatch(
        images=rng.uniform(-1, 1, (horizon, batch, *image)).astype(np.float32),
        vectors=rng.uniform(-1, 1, (horizon, batch, 3)).astype(np.float32),
        actions=rng.integers(0, 9, (horizon, batch)).astype(np.int64),
        rewards=rng.normal(-0.3, 1.0, (horizon, batch)).astype(np.float32),
        dones=np.zeros((horizon, batch), dtype=bool),
        active=np.ones((horizon, batch), dtype=bool),
        bootstrap_images=rng.uniform(-1, 1, (batch, *image)).astype(np.float32),
        bootstrap_vectors=rng.uniform(-1, 1, (batch, 3)).astype(np.float32),
        bootstrap_active=np.ones(batch, dtype=bool))


def _timed(function: Any, seconds: float, warmup: int = 3) -> tuple[int, float]:
    for _ in range(warmup):
        function()
    calls, start = 0, time.perf_counter()
    while True:
        function()
        calls += 1
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return calls, elapsed


def _install_initial_weights(run_dir: RunDir, weights: Mapping[str, np.ndarray] | None) -> None:
    """``--init-from``: the weights every member of ``run_dir`` without a checkpoint starts from (as train's)."""
    if weights is not None:
        tensors = {name: torch.from_numpy(np.array(value)) for name, value in weights.items()}
        checkpoint.save_state(run_dir.initial_weights, tensors)


def network_bound(config: Config, seconds: float, seed: int = 0) -> dict[str, Any]:
    """Inference and training samples/s on synthetic data at the rollout's shapes (module doc, 1)."""
    stage = config.stage_env(0)
    agents = stage.world.num_agents
    pop = config.population
    if config.effective_interaction == "shared":
        # A member's batch: its own slots of every member's worlds (slot k belongs to member k mod N), or,
        # when the worlds draw their members, one slot of every world of each of the A hosts that hold it.
        own = (agents if draws_members(pop.size, agents)
               else len([k for k in range(agents) if k % pop.size == 0]) * pop.size)
    else:
        own = agents - (opponent_count(agents, config.effective_mixed_share) if config.effective_mixed_share else 0)
    batch = pop.worlds_per_worker * own
    horizon = config.a2c.n_steps
    rng = np.random.default_rng(seed)
    data = _synthetic_batch(config, horizon, batch, rng)
    policy = Policy(config.model, stage.observation.image_shape, channels_last=config.a2c.channels_last,
                    bf16=config.a2c.bf16)
    act_rng = np.random.default_rng(seed)
    calls, elapsed = _timed(lambda: policy.act(data.images[0], data.vectors[0], act_rng), seconds / 2)
    inference = calls * batch / elapsed
    learner = A2CLearner(config.model, config.a2c, stage.observation.image_shape, seed=seed)
    calls, elapsed = _timed(lambda: learner.update(data), seconds / 2, warmup=2)
    training = calls * horizon * batch / elapsed
    return {"batch_size": batch, "n_steps": horizon, "inference_samples_per_s": inference,
            "training_samples_per_s": training,
            "learner_bound_samples_per_s": 1.0 / (1.0 / inference + 1.0 / training),
            "bf16": bool(policy.bf16), "channels_last": bool(config.a2c.channels_last)}


def end_to_end_shared(config: Config, seconds: float, seed: int = 0,
                      init: Mapping[str, np.ndarray] | None = None) -> dict[str, Any]:
    """``interaction: shared``: the whole population in this one process, driven in rounds as the
    coordinator drives it (every member samples its worlds, then every member learns from its pieces);
    agent-steps/s are the population's, so the figure compares with one member of ``self``. ``init``: the
    weights every member starts from (``--init-from``)."""
    size = config.population.size
    n_steps = None if config.a2c.returns == "monte_carlo" else config.a2c.n_steps
    with tempfile.TemporaryDirectory(prefix="mapper-bench-") as tmp:
        run_dir = RunDir(tmp)
        _install_initial_weights(run_dir, init)
        members = [Member(i, config, run_dir, "bench", member_seed(seed, i)) for i in range(size)]
        for member in members:
            member.shared_begin(0, 0)
        published = [member.publish() for member in members]
        needs, feeds = routes(size, config.stage_env(0).world.num_agents, config.run.seed, 0)

        def one_round() -> int:
            nonlocal published
            pieces = [member.shared_sample(0, n_steps, *[published[j] for j in needs[h][0]])
                      for h, member in enumerate(members)]
            outs = [member.shared_learn(0, 0.0, *[pieces[h][index] for h, index in feeds[i]])
                    for i, member in enumerate(members)]
            published = [out[0] for out in outs]
            return sum(piece[0].horizon * piece[0].batch_size for host in pieces for piece in host)

        warm_until = time.perf_counter() + min(2.0, seconds / 4)
        while time.perf_counter() < warm_until:
            one_round()
        before = [dict(m._generation["timing"]) for m in members]
        steps, start, cpu = 0, time.perf_counter(), time.process_time()
        while time.perf_counter() - start < seconds:
            steps += one_round()
        wall = time.perf_counter() - start
        cpu = time.process_time() - cpu
        timing = {k: sum(m._generation["timing"][k] - b[k] for m, b in zip(members, before, strict=True))
                  for k in ("sample", "update", "write")}
        summaries = [member.shared_end(0) for member in members]
        updates = results.read(run_dir, "updates")
    phases = {k: v / wall for k, v in timing.items()}
    phases["other"] = max(0.0, 1.0 - sum(phases.values()))
    episodes = sum(s.episodes for s in summaries)
    return {"end_to_end_agent_steps_per_s": steps / wall, "updates": int(len(updates)), "episodes": episodes,
            "seconds": wall, "cpu_seconds": cpu, "cpu_us_per_agent_step": 1e6 * cpu / max(1, steps),
            "time_share": phases,
            "active_share": float(updates.samples.sum()) / max(1, sum(s.env_steps for s in summaries)),
            "mean_success": float(np.mean([s.mean_success for s in summaries]))}


def end_to_end(config: Config, seconds: float, seed: int = 0,
               init: Mapping[str, np.ndarray] | None = None) -> dict[str, Any]:
    """Agent-steps/s of one in-process member training on the real worlds (module doc, 2), from the weights
    ``init`` when given (``--init-from``), else a fresh network."""
    if config.effective_interaction == "shared":
        return end_to_end_shared(config, seconds, seed, init)
    config = config.model_copy(update={
        "evolution": config.evolution.model_copy(update={"interval_episodes": 10**9}),
        "population": config.population.model_copy(update={"num_rollout_workers": 0})})
    with tempfile.TemporaryDirectory(prefix="mapper-bench-") as tmp:
        run_dir = RunDir(tmp)
        _install_initial_weights(run_dir, init)
        member = Member(0, config, run_dir, "bench", seed)
        # Warm-up: kernels from the on-disk cache, torch's first passes, the first world resets.
        warmup = threading.Timer(min(2.0, seconds / 4), member.request_stop)
        warmup.start()
        member.run_generation(0, 0)
        warmup.join()
        member.clear_stop()
        before = member.rollouts.timings()
        timer = threading.Timer(seconds, member.request_stop)
        cpu = time.process_time()
        timer.start()
        # Generation 0 again: a stopped generation is never saved, so the member runs it once more (its
        # warm-up rows are removed first) where a generation 1 would be refused as not following its state.
        summary = member.run_generation(0, 0)
        timer.join()
        cpu = time.process_time() - cpu
        after = member.rollouts.timings()
        updates = results.read(run_dir, "updates")
        trained = int(updates.loc[updates.generation == 0, "samples"].sum())
    wall = summary.wall_s
    phases = {f"rollout_{k}": (after[k] - before.get(k, 0.0)) / wall for k in after}
    phases.update({k: v / wall for k, v in summary.timings.items() if k != "sample"})
    phases["other"] = max(0.0, 1.0 - sum(phases.values()))
    return {"end_to_end_agent_steps_per_s": summary.env_steps / wall, "updates": summary.updates,
            "episodes": summary.episodes, "seconds": wall, "cpu_seconds": cpu,
            "cpu_us_per_agent_step": 1e6 * cpu / max(1, summary.env_steps), "time_share": phases,
            # Agents resting on their goal are stepped but not trained on: the learner's share of the work.
            "active_share": trained / summary.env_steps if summary.env_steps else float("nan"),
            "mean_success": summary.mean_success}


def bench_train(config: Config, seconds: float = 20.0, seed: int = 0,
                init: Mapping[str, np.ndarray] | None = None) -> dict[str, Any]:
    """The network bound (40 % of ``seconds``) and the end-to-end loop (60 %), from ``init`` when given."""
    torch.set_num_threads(config.run.torch_threads)
    bound = network_bound(config, seconds * 0.4, seed)
    e2e = end_to_end(config, seconds * 0.6, seed, init)
    ratio = e2e["end_to_end_agent_steps_per_s"] / bound["learner_bound_samples_per_s"]
    stage = config.stage_env(0).world
    maps = ", ".join(stage.map_pool) if stage.map_pool else stage.map  # a pool: its entries
    return {"benchmark": "train", "map": maps, "map_draw": stage.map_draw, "agents": stage.num_agents,
            "dynamic": stage.num_dynamic, "worlds": config.population.worlds_per_worker,
            "torch_threads": config.run.torch_threads, **bound, **e2e, "ratio": ratio}


def main(args: argparse.Namespace) -> int:
    """``mapper-pbt bench train [--config] [--set] [--seconds] [--init-from POLICY_OR_RUN] [--json]``."""
    config = load_config(args.config, args.overrides)
    init_from = getattr(args, "init_from", None)
    weights, record = initial_weights(init_from, config) if init_from else (None, None)
    result = bench_train(config, args.seconds, init=weights)
    if record is not None:
        result["init_from"] = record
    print(f"train bench: {result['map']}, {result['agents']} agents, {result['dynamic']} dynamic, "
          f"{result['worlds']} worlds -> batch {result['batch_size']} x {result['n_steps']} steps, "
          f"{result['torch_threads']} torch thread(s), bf16 {result['bf16']}")
    if record is not None:
        source = record["name"] or record["path"]
        print(f"initial weights: {record['kind']} {source} (generation {record['generation']}, member "
              f"{record['member_id']}); mean success end to end {result['mean_success']:.2f}")
    print(f"network bound: inference {result['inference_samples_per_s']:9.0f} samples/s, training "
          f"{result['training_samples_per_s']:9.0f} samples/s -> bound "
          f"{result['learner_bound_samples_per_s']:9.0f} samples/s")
    shares = ", ".join(f"{k} {100 * v:.0f}%" for k, v in result["time_share"].items())
    print(f"end to end:    {result['end_to_end_agent_steps_per_s']:9.0f} agent-steps/s over "
          f"{result['seconds']:.1f} s, {result['cpu_us_per_agent_step']:.0f} CPU-us per agent-step "
          f"({result['updates']} updates, {100 * result['active_share']:.0f}% of "
          f"agent-steps active; time: {shares})")
    print(f"ratio end-to-end / bound: {100 * result['ratio']:.0f}%")
    if args.json:
        print(json.dumps(result))
    return 0
