"""The evaluation of ``mapper-pbt eval`` (:mod:`mapper_pbt.commands.eval`): every method on the same fixed,
seeded test sets; one ``eval`` row per episode.

    suite    = load_suite(FILE)                        (pydantic: frozen, unknown keys are errors)
    methods  = --method ...                            ('random', 'lra_star', a shipped policy name such as
                                                       'mapper', a checkpoint or run dir, NAME=SPEC)
    check every method against every setting           (maps, task sizes, checkpoint compatibility) -- a
                                                       MapperError listing every problem, before anything runs
    chunks   = (method, setting, a few episodes)       (suite.episodes_per_chunk; the largest settings first)
    run the chunks on Ray (embedded local, or --address / RAY_ADDRESS), or in this process (--workers 0),
        with a progress bar on stderr; an episode that raises is recorded with status 'failed' and its
        error, and the suite goes on
    rows  -> <output>/<run_id>/eval/setting=<name>/     (results.EVAL)
        --resume: only the episodes whose rows are not there yet (:func:`remaining`), so an evaluation
        stopped part way (or copied to another machine, or given more --episodes) goes on where it was
    print the mean success per method x setting, and the throughput in agent-steps/s

Fixed test sets: episode e of setting s is played in a fresh one-world BatchedWorld seeded
:func:`episode_seed` (suite seed, s, e), whatever the method. The world draws starts, goals, which
obstacles are non-cooperative and every dynamic obstacle's goals from that seed alone, so every method
meets the same episode. Evaluation seeds carry bit 46 (:data:`EVAL_SEED_DOMAIN`), which no training world
seed has (training seeds are 32-bit draws plus a world index), so no evaluation episode is a training
episode. Learned policies sample their actions, as the paper's stochastic policy does (``acting``
'sampled'); ``--greedy`` takes the argmax instead ('greedy'). Both kinds of rows can share one run
directory: a method is refused only when its rows of the same suite and acting are there already.

The environment of a method in a setting (:func:`method_env`): the setting's world; the observation and
guidance a trained policy was trained with (its run's config; the ablations differ exactly there), or the
defaults for 'lra_star' and 'random'; then the suite's ``observation`` fields, which every method is held to
(the paper's suites pin the 7-cell sensing range, so a policy trained with another view is refused).

A suite file::

    name: table1
    seed: 0                       # base seed of every episode seed
    episodes_per_chunk: 4         # episodes per chunk (one remote call on Ray)
    observation: {view_radius: 7} # optional: observation fields every method must match
    settings:
      - {name: 20x20-15-10, map: '20_20', num_agents: 15, num_dynamic: 10, goal_range: null, episodes: 100}
      - {name: ..., ..., time_limit: 64}     # any other WorldConfig field, given flat
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..config import EnvConfig
from ..errors import MapperError
from ..learning import acting
from ..results.tables import ResultWriter, failed_eval_row
from ..seeds import EVAL_SEED_DOMAIN, evaluation_seed  # noqa: F401 - EVAL_SEED_DOMAIN: part of this API
from ..world.preflight import check_world
from .spec import (  # noqa: F401 - load_suite, parse_method: part of this API (the eval command's, the tests')
    BUILTIN_METHODS,
    EvaluationError,
    Method,
    Suite,
    episode_seed,
    load_suite,
    method_env,
    parse_method,
)


# ---------------------------------------------------------------------- one chunk: a few episodes
@dataclass(frozen=True)
class EvalChunk:
    """A few episodes of one method in one setting; everything a worker needs, picklable."""

    run_id: str
    suite: str
    method: str
    spec: str  # 'lra_star', 'random', or the resolved member checkpoint file
    setting: str
    map: str
    env: EnvConfig
    episodes: tuple[tuple[int, int], ...]  # (episode index, world seed)
    greedy: bool = False
    weights_digest: str | None = None  # a learned policy's parameters (policy_io.weights_digest)
    act: tuple[tuple[str, Any], ...] = ()  # eval --act: the acting override the worker applies
    acting_override: str | None = None  # the `acting_override` column: how it acts otherwise than trained

    @property
    def checkpoint(self) -> str | None:
        return None if self.spec in BUILTIN_METHODS else self.spec

    @property
    def acting(self) -> str | None:
        """The `acting` column: 'sampled' or 'greedy' for a learned policy, None for a planner or random."""
        return None if self.checkpoint is None else ("greedy" if self.greedy else "sampled")


def make_world(env: EnvConfig, seed: int):
    """The one-world BatchedWorld of an evaluation episode, reset (the same for every method)."""
    from .episode import episode_world

    return episode_world(env, seed)


def _base_row(chunk: EvalChunk, episode: int, seed: int) -> dict[str, Any]:
    world = chunk.env.world
    return {"run_id": chunk.run_id, "method": chunk.method, "suite": chunk.suite, "setting": chunk.setting,
            "map": chunk.map, "num_agents": world.num_agents, "num_dynamic": world.num_dynamic, "seed": seed,
            "episode": episode, "checkpoint": chunk.checkpoint, "acting": chunk.acting,
            "weights_digest": chunk.weights_digest, "acting_override": chunk.acting_override}


def _failed_row(chunk: EvalChunk, episode: int, seed: int, error: BaseException) -> dict[str, Any]:
    message = f"{type(error).__name__}: {error}".strip()
    last = traceback.extract_tb(error.__traceback__)[-1:] if error.__traceback__ else []
    where = f" (at {Path(last[0].filename).name}:{last[0].lineno})" if last else ""
    return failed_eval_row(_base_row(chunk, episode, seed), message + where)


def play_episode(env: EnvConfig, controller: Callable[[Any], np.ndarray],
                 seed: int) -> tuple[Any, float, float]:
    """Play episode ``seed`` to its end (``episode.play``); returns (EpisodeMetrics, decision seconds, world
    seconds)."""
    from .episode import play

    played = play(env, controller, seed)
    return played.metrics, played.decide_s, played.world_s


def load_chunk_policy(chunk: EvalChunk) -> Any:
    """A learned method's controller, loaded once per chunk with torch on one thread (as every eval worker
    runs it); None for a planner or random (built per episode by :func:`play_chunk_episode`)."""
    from .episode import load_controller

    if chunk.checkpoint is None:
        return None
    import torch  # only policy chunks pay for torch

    torch.set_num_threads(1)  # parallelism comes from the workers; one thread each on shared cores
    return load_controller(chunk.spec, chunk.env, greedy=chunk.greedy, act=chunk.act)


def play_chunk_episode(chunk: EvalChunk, episode: int, seed: int, policy: Any = None,
                       trajectory: bool = False) -> tuple[dict[str, Any], Any]:
    """Episode ``episode`` (world seed ``seed``) of ``chunk`` as ``eval`` plays it: ``policy``
    (:func:`load_chunk_policy`) reseeded with the world seed, or a planner or random built for it; returns
    its ``eval`` row and the :class:`~mapper_pbt.evaluation.episode.PlayedEpisode` (with its trajectory when
    asked: ``render --from-eval`` replays a row through here)."""
    from .episode import PlayedEpisode, load_controller, play

    if policy is not None:
        policy.reseed(seed)
        act = policy
    else:
        act = load_controller(chunk.spec, chunk.env, seed=seed, greedy=chunk.greedy, act=chunk.act)
    if trajectory:
        played = play(chunk.env, act, seed, trajectory=True)
    else:  # through play_episode, the seam tests/evaluation/test_evaluation.py replaces
        metrics, decide_s, world_s = play_episode(chunk.env, act, seed)
        played = PlayedEpisode(metrics, [], decide_s, world_s)
    metrics = played.metrics
    row = {
        **_base_row(chunk, episode, seed), "status": "ok", "error": None,
        "success_rate": metrics.success_rate, "all_success": metrics.all_success,
        "collision_rate": metrics.collision_rate, "collisions_static": metrics.collisions_static,
        "collisions_agent": metrics.collisions_agent, "collisions_dynamic": metrics.collisions_dynamic,
        "makespan": metrics.makespan if metrics.all_success else None,
        "sum_of_costs": float(metrics.sum_of_costs), "extra_time_ratio": metrics.extra_time_ratio,
        "step_time_ms": 1000.0 * played.decide_s / max(metrics.steps, 1), "steps": metrics.steps}
    return row, played


def run_chunk(chunk: EvalChunk) -> dict[str, Any]:
    """Play the chunk's episodes; returns ``rows`` (one per episode, failed ones included) and the seconds
    spent deciding and stepping. Runs in a Ray worker or in the driver (``--workers 0``)."""
    try:
        policy = load_chunk_policy(chunk)  # a trained policy is loaded once per chunk
    except Exception as error:  # recorded per episode; the suite goes on
        return {"rows": [_failed_row(chunk, e, s, error) for e, s in chunk.episodes], "decide_s": 0.0,
                "world_s": 0.0}
    rows: list[dict[str, Any]] = []
    decide_s = world_s = 0.0
    for episode, seed in chunk.episodes:
        try:
            row, played = play_chunk_episode(chunk, episode, seed, policy)
        except Exception as error:  # recorded as failed; the suite goes on
            rows.append(_failed_row(chunk, episode, seed, error))
            continue
        decide_s += played.decide_s
        world_s += played.world_s
        rows.append(row)
    return {"rows": rows, "decide_s": decide_s, "world_s": world_s}


# ---------------------------------------------------------------------- planning the run
@dataclass(frozen=True)
class Plan:
    suite: Suite
    methods: tuple[Method, ...]
    chunks: tuple[EvalChunk, ...]

    @property
    def episodes(self) -> int:
        return sum(len(t.episodes) for t in self.chunks)


def plan(suite: Suite, methods: Sequence[Method], run_id: str, greedy: bool = False,
         act: tuple[tuple[str, Any], ...] = ()) -> Plan:
    """Check every method against every setting and cut the suite into chunks; EvaluationError listing
    every problem found, before anything runs. ``act``: every learned method acts with this override."""
    from ..learning.policy_io import check_compatible, load_checkpoint, training_env, weights_digest
    from ..world.map_source import MapSource

    names = [m.name for m in methods]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise EvaluationError(f"--method: the name(s) {repeated} are given twice; name checkpoints apart "
                              "with NAME=CHECKPOINT")
    problems: list[str] = []
    sizes: dict[str, int] = {}
    for setting in suite.settings:
        world = setting.world_config()
        try:
            grid = MapSource(world).for_world(0).grid  # the map (a pool: one of its maps) of world seed 0
        except MapperError as error:
            problems.append(f"setting {setting.name!r}: {error}")
            continue
        if world.num_agents + world.num_dynamic > grid.num_free:
            problems.append(f"setting {setting.name!r}: {world.num_agents} agents + {world.num_dynamic} "
                            f"dynamic obstacles do not fit the {grid.num_free} free cells of map "
                            f"{world.map!r}")
        else:
            try:  # the check train makes of its stages (mapper_pbt.world.preflight): a few seeded task draws
                check_world(world, f"setting {setting.name!r}", suite.seed)
            except MapperError as error:
                problems.append(str(error))
        sizes[setting.name] = world.num_agents * (grid.height + grid.width)
    chunks: list[EvalChunk] = []
    for method in methods:
        ckpt = trained = digest = override = None
        spec = method.spec
        if not method.builtin:
            try:
                ckpt = load_checkpoint(method.spec, act)
            except MapperError as error:
                problems.append(f"method {method.name!r}: {error}")
                continue
            trained, spec, digest = training_env(ckpt), str(ckpt.path), weights_digest(ckpt.weights)
            override = acting.label(ckpt.acting_override) or None
        for setting in suite.settings:
            try:
                env = method_env(method, setting, suite, trained)
                if ckpt is not None:
                    check_compatible(ckpt, env)
            except MapperError as error:
                problems.append(f"method {method.name!r}, setting {setting.name!r}: {error}")
                continue
            seeds = [(e, episode_seed(suite.seed, setting.name, e)) for e in range(setting.episodes)]
            for start in range(0, len(seeds), suite.episodes_per_chunk):
                chunks.append(EvalChunk(run_id, suite.name, method.name, spec, setting.name, setting.map, env,
                                       tuple(seeds[start : start + suite.episodes_per_chunk]), greedy, digest,
                                       act if ckpt is not None else (), override))
    if problems:
        raise EvaluationError("the suite cannot start:\n  " + "\n  ".join(problems))
    # Longest first, so the big settings do not straggle at the end.
    chunks.sort(key=lambda t: -sizes.get(t.setting, 0) * len(t.episodes))
    return Plan(suite, tuple(methods), tuple(chunks))


# ---------------------------------------------------------------------- running
class Progress:
    """A progress bar on stderr: redrawn in place on a terminal, a line every 10 % (or 30 s) otherwise."""

    def __init__(self, total: int, label: str = "episodes", stream: Any = None) -> None:
        self.total, self.label, self.done, self.failed = max(total, 1), label, 0, 0
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.start = time.perf_counter()
        self._last_line, self._last_decile = 0.0, -1

    def update(self, done: int, failed: int = 0) -> None:
        self.done += done
        self.failed += failed
        elapsed = time.perf_counter() - self.start
        rate = self.done / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else float("nan")
        width = 30
        filled = int(width * self.done / self.total)
        text = (f"[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} {self.label}"
                f"{f', {self.failed} failed' if self.failed else ''}  {60 * rate:.1f}/min  "
                f"elapsed {elapsed:.0f} s" + (f", left {left:.0f} s" if math.isfinite(left) else ""))
        if self.tty:
            print("\r" + text, end="", file=self.stream, flush=True)
            return
        decile = 10 * self.done // self.total
        if decile != self._last_decile or elapsed - self._last_line > 30 or self.done == self.total:
            print(text, file=self.stream, flush=True)
            self._last_decile, self._last_line = decile, elapsed

    def close(self) -> None:
        if self.tty:
            print(file=self.stream, flush=True)


def _run_local(chunks: Sequence[EvalChunk]) -> Iterator[tuple[EvalChunk, dict[str, Any]]]:
    for chunk in chunks:
        yield chunk, run_chunk(chunk)


def _run_ray(chunks: Sequence[EvalChunk], address: str | None, workers: int | None
             ) -> Iterator[tuple[EvalChunk, dict[str, Any]]]:
    """The chunks on Ray, at most ``workers`` in flight (default: the cluster's CPUs); results as they come.
    A chunk whose worker died is returned as failed episodes."""
    from ..population import remote

    embedded = remote.connect(address, num_cpus=workers)
    try:
        for chunk, outcome in remote.map_unordered(run_chunk, chunks, limit=workers):
            if isinstance(outcome, BaseException):
                outcome = {"rows": [_failed_row(chunk, e, s, outcome) for e, s in chunk.episodes],
                           "decide_s": 0.0, "world_s": 0.0}
            yield chunk, outcome
    finally:
        if embedded:
            remote.disconnect()


def check_fresh(run_dir: Any, suite: str, methods: Sequence[Method], greedy: bool = False) -> None:
    """Refuse methods whose rows of ``suite`` with the same acting are there already (learned policies'
    sampled and greedy rows may share a run directory; a planner's rows appear once)."""
    from ..results.tables import read

    existing = read(run_dir, "eval")
    if not len(existing):
        return
    rows = existing[existing["suite"] == suite]
    acting = rows["acting"].fillna("")
    wanted = "greedy" if greedy else "sampled"
    taken = sorted({m.name for m in methods if m.builtin and (rows["method"] == m.name).any()}
                   | {m.name for m in methods if not m.builtin
                      and ((rows["method"] == m.name) & acting.isin([wanted, ""])).any()})
    if taken:
        raise EvaluationError(f"run directory {str(run_dir)!r} already holds eval rows of suite {suite!r} "
                              f"for method(s) {taken}" + ("" if all(m.builtin for m in methods if m.name in taken)
                                                          else f" acting {wanted}")
                              + "; expected a new --run-id (or another method name)")


def remaining(the_plan: Plan, existing: Any) -> Plan:
    """``eval --resume``: the plan less the episodes whose rows ``existing`` (the run directory's eval rows)
    holds already, ok or failed, each for its method, acting and setting; chunks left empty are dropped. An
    EvaluationError naming the first mismatch when those rows were played otherwise: other weights under the
    same method name (by their digest, wherever the checkpoint now lies; by the checkpoint's path for rows
    written before the digest existed), or another seed for the same episode (the suite file changed)."""
    if not len(existing):
        return the_plan
    rows = existing[existing["suite"] == the_plan.suite.name]

    def column(name: str) -> list[Any]:
        values = rows[name].astype(object)
        return list(values.where(values.notna(), None))

    done = {(m, a, str(s), int(e)): (int(seed), c, d) for m, a, s, e, seed, c, d in zip(
        rows["method"].astype(str), column("acting"), rows["setting"].astype(str), rows["episode"], rows["seed"],
        column("checkpoint"), column("weights_digest"), strict=True)}
    chunks: list[EvalChunk] = []
    for chunk in the_plan.chunks:
        left = []
        for episode, seed in chunk.episodes:
            found = done.get((chunk.method, chunk.acting, chunk.setting, episode))
            if found is None:
                left.append((episode, seed))
                continue
            where = f"method {chunk.method!r}, setting {chunk.setting!r}, episode {episode}"
            played_seed, played_checkpoint, played_digest = found
            if played_digest is not None:
                what, theirs, ours = "weights digest", played_digest, chunk.weights_digest
            else:
                what, theirs, ours = "checkpoint", played_checkpoint, chunk.checkpoint
            if theirs != ours:
                raise EvaluationError(f"--resume: {where} was played by {what} {theirs!r}, this evaluation's is "
                                      f"{ours!r} ({chunk.checkpoint}); expected the same policy (or a new --run-id)")
            if played_seed != seed:
                raise EvaluationError(f"--resume: {where} was played with seed {played_seed}, the suite now gives "
                                      f"{seed}; expected the same suite file (or a new --run-id)")
        if left:
            chunks.append(dataclasses.replace(chunk, episodes=tuple(left)))
    return Plan(the_plan.suite, the_plan.methods, tuple(chunks))


def summarize(rows: Sequence[Mapping[str, Any]], suite: Suite) -> str:
    """The mean success per method (rows) x setting (columns), with failed episodes counted apart."""
    import pandas as pd

    frame = pd.DataFrame(list(rows))
    if frame.empty:
        return "no episodes"
    ok = frame[frame["status"] == "ok"]
    order = [s.name for s in suite.settings if s.name in set(frame["setting"])]
    lines = []
    if len(ok):
        ok = ok.assign(method=[m if not isinstance(a, str) else f"{m} ({a})"
                               for m, a in zip(ok["method"], ok["acting"], strict=True)])
        table = ok.pivot_table(index="method", columns="setting", values="success_rate", aggfunc="mean")
        table = table.reindex(columns=[s for s in order if s in table.columns])
        lines.append("mean success rate (method x setting):")
        lines.append(table.to_string(float_format=lambda v: f"{v:.3f}"))
        step = ok.groupby("method")["step_time_ms"].mean()
        lines.append("decision time per step (ms): " + ", ".join(f"{m} {v:.2f}" for m, v in step.items()))
    failed = frame[frame["status"] != "ok"]
    if len(failed):
        lines.append(f"{len(failed)} episode(s) failed; first error: {failed['error'].iloc[0]}")
    return "\n".join(lines)


def run_plan(the_plan: Plan, writer: ResultWriter, *, address: str | None = None, workers: int | None = None,
             progress: Progress | None = None, flush_every_s: float = 30.0) -> dict[str, Any]:
    """Run every chunk of the plan, writing rows as chunks finish; returns rows and timing totals."""
    chunks = the_plan.chunks
    runner = _run_local(chunks) if workers == 0 else _run_ray(chunks, address, workers)
    rows: list[dict[str, Any]] = []
    decide_s = world_s = 0.0
    start = last_flush = time.perf_counter()
    try:
        for _chunk, outcome in runner:
            writer.append("eval", outcome["rows"])
            rows.extend(outcome["rows"])
            decide_s += outcome["decide_s"]
            world_s += outcome["world_s"]
            if progress is not None:
                progress.update(len(outcome["rows"]), sum(r["status"] != "ok" for r in outcome["rows"]))
            if time.perf_counter() - last_flush > flush_every_s:
                writer.flush()
                last_flush = time.perf_counter()
    finally:
        writer.flush()
        if progress is not None:
            progress.close()
    wall = time.perf_counter() - start
    agent_steps = sum(r["steps"] * r["num_agents"] for r in rows if r["status"] == "ok")
    return {"rows": rows, "wall_s": wall, "agent_steps": agent_steps, "decide_s": decide_s,
            "world_s": world_s}


def warm_kernels() -> None:
    """Compile (or load from the on-disk cache) the world's and D* Lite's kernels once in the driver, so the
    workers of this node find them cached instead of all compiling at once."""
    from ..config import env_config_from_kwargs
    from .lra_star import LRAStarController

    env = env_config_from_kwargs(map="20_20", num_agents=2, num_dynamic=1, goal_range=3, time_limit=2)
    play_episode(env, LRAStarController(env), seed=0)

