"""The selection coordinator: synchronous generations over the population, Algorithm 1's outer loop.

A plain class that drives member *handles*: objects whose methods are called as
``handle.method.remote(*args)`` and return futures (Ray actor handles and ObjectRefs, or the in-process
:class:`LocalHandle` and ``concurrent.futures.Future``). A *runtime* waits on and resolves the futures
(``remote.RayRuntime`` or :class:`LocalRuntime`). A future passed as an argument is resolved by the callee,
so the winner's state travels member to member and never through the coordinator. One generation::

    [mixed] for each member i: i.set_opponent_weights(some other member's get_weights())
    futures = {i: member_i.run_generation.remote(g, stage, wall_time)}
    wait until all are done or population.member_timeout_s passes; a member that raised, died or is late
        is left out of this generation's selection, and the run goes on; a member's failed write
        (files.WriteError: disk full, read-only) stops the run with that error
    selection = select({i: R_i of the members that reported}, eta, rng, fitness=evolution.fitness of them)
    state = member_j.get_state.remote()                                     (j: the best member)
    for each replaced member i: member_i.set_state.remote(state)            (object store to object store)
    write the generation's `selection` rows (selection_s, copy_s); flush
    member_i.save_checkpoint.remote(g) for every member that reported; save the coordinator's state
    (generation, stage, RNG states, wall time); checkpoint.mark_complete(g, members that saved)
    run.compact_results: results.compact(g), one file per table for the generation
    curriculum: next stage after the stage's `generations`, or once the best member's mean success over the
        generation reaches `success_threshold`; after the last stage the run is done
    stop at run.max_generations or run.max_wall_time_s

The selection rows are written before the checkpoint is marked complete: a crash in between leaves the
checkpoint at g - 1, and a resume (results.truncate_after(g - 1)) removes generation g's rows before
running it again, so no row is ever written twice.

When ``evolution.enabled`` is False (and for ``run.algorithm: a3c``) the rows are still written, from
``select`` with eta = 0: p_replace = 0, nobody is replaced.

Imports neither ray nor torch itself (the checkpoint module uses torch.save).
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..config import Config
from ..errors import MapperError
from ..learning import checkpoint
from ..results.files import WriteError, atomic_write
from ..results.storage import location, set_retry_limit
from ..results.tables import ResultWriter, compact, remove_writer_rows
from ..seeds import coordinator_seeds, explore_rng
from .alerts import reward_hacking
from .explore import explore
from .local import LocalRuntime
from .progress import progress_line
from .selection import fitness_values, select
from .slots import routes


class CoordinatorError(MapperError, RuntimeError):
    """The run cannot go on (no member reported for several generations, bad member handles)."""


#: Generations in a row without a single member report after which the run fails.
MAX_EMPTY_GENERATIONS = 3


def _write_error(error: BaseException) -> WriteError | None:
    """The WriteError behind ``error`` (itself, or the ``cause`` of a ``RayTaskError``), else None."""
    for candidate in (getattr(error, "cause", None), error):
        if isinstance(candidate, WriteError):
            return WriteError(str(candidate))
    return None


class Coordinator:
    """Runs generations over ``members`` (``{member_id: handle}``), see the module doc.

    ``runtime``: how to wait on the handles' futures (default :class:`LocalRuntime`). The constructor
    reloads the state of the latest complete checkpoint under ``run_dir`` when there is one, so
    ``generation`` is then the generation after it. ``hooks``: optional callables, for tests and tools:
    ``after_dispatch(coordinator, generation, futures)`` runs once every member's ``run_generation`` has
    been submitted.
    """

    def __init__(self, config: Config, run_dir: str | Path, run_id: str, seed: int,
                 members: Mapping[int, Any] | None = None, runtime: Any = None,
                 hooks: Mapping[str, Callable[..., Any]] | None = None) -> None:
        self.config = config
        set_retry_limit(config.run.storage_retry_s)  # this process's object-store outages (results.storage)
        self.run_dir = location(run_dir)
        self.run_id = run_id
        self.members: dict[int, Any] = dict(members or {})
        self.runtime = runtime if runtime is not None else LocalRuntime()
        self.hooks = dict(hooks or {})
        self.writer = ResultWriter(self.run_dir, run_id, "coordinator")
        selection_seed, opponent_seed = coordinator_seeds(seed)
        self.rng = np.random.default_rng(int(selection_seed))  # the m_i draws of Algorithm 1
        self.explore_seed = int(selection_seed)  # evolution.explore: seeds.explore_rng(it, generation, member)
        self.opponent_rng = np.random.default_rng(int(opponent_seed))  # mixed: who plays whom
        self.generation = 0  # the next generation to run
        self.stage_index = 0
        self.stage_generations = 0  # generations completed in the current stage
        self.elapsed_s = 0.0  # wall time of the completed generations (over restarts and resumes)
        self.done = False
        self.done_reason = ""
        self.curriculum_done = False
        self.empty_generations = 0
        self.late: set[int] = set()  # members that did not answer in time in the last generation
        self.shared_attempts: int | None = None  # shared: attempts the last generation took
        #: shared: the last attempt's rounds, weight installs and bytes moved (weights, pieces), the most lag
        self.shared_traffic: dict[str, int] = {}
        self.agent_steps = 0  # the population's agent-steps over the run (run.max_agent_steps)
        #: (mean return, mean success) per generation of each member and of the population (-1), for the
        #: reward-hacking alert; in the checkpoint, so a resumed run alerts where the uninterrupted one does.
        self.trends: dict[int, list[tuple[float, float]]] = {}
        self.last_alert: dict[int, int] = {}
        self.history: list[dict[str, Any]] = []
        self._stop = threading.Event()
        self._restore()

    # ------------------------------------------------------------------ state
    def state(self) -> dict[str, Any]:
        return {"generation": self.generation, "stage_index": self.stage_index,
                "stage_generations": self.stage_generations, "elapsed_s": self.elapsed_s,
                "rng": self.rng.bit_generator.state, "opponent_rng": self.opponent_rng.bit_generator.state,
                "done": self.done, "done_reason": self.done_reason, "curriculum_done": self.curriculum_done,
                "member_ids": sorted(self.members), "agent_steps": self.agent_steps,
                # what the next generation reads besides the above: the alert windows, who was late
                "trends": {m: [list(p) for p in t] for m, t in self.trends.items()},
                "last_alert": dict(self.last_alert), "late": sorted(self.late),
                "empty_generations": self.empty_generations}

    def _restore(self) -> None:
        latest = checkpoint.latest_complete(self.run_dir)
        if latest is None:
            return
        state = checkpoint.load_coordinator(self.run_dir, latest)
        self.generation = latest + 1  # the state was saved after generation `latest` completed
        self.stage_index = int(state["stage_index"])
        self.stage_generations = int(state["stage_generations"])
        self.elapsed_s = float(state["elapsed_s"])
        self.rng = checkpoint.rng_from_state(state["rng"])
        self.opponent_rng = checkpoint.rng_from_state(state["opponent_rng"])
        self.agent_steps = int(state.get("agent_steps", 0))
        self.trends = {int(m): [(float(r), float(x)) for r, x in t] for m, t in state.get("trends", {}).items()}
        self.last_alert = {int(m): int(g) for m, g in state.get("last_alert", {}).items()}
        self.late = {int(m) for m in state.get("late", [])}
        self.empty_generations = int(state.get("empty_generations", 0))
        # A finished curriculum stays finished; the run's limits are those of the config now (a resume
        # may raise run.max_generations or run.max_wall_time_s).
        self.curriculum_done = bool(state.get("curriculum_done", False))
        if self.curriculum_done:
            self.done, self.done_reason = True, str(state.get("done_reason", ""))
        self._check_limits()

    @property
    def timeout_s(self) -> float:
        return self.config.population.member_timeout_s

    def request_stop(self) -> None:
        """Stop soon: the running generation's members return after their current update; no selection
        or checkpoint is made for that generation (the last complete one stays the resume point)."""
        self._stop.set()
        for handle in self.members.values():
            try:
                handle.request_stop.remote()
            except Exception:  # a dead member cannot be told; it is not running anything either
                pass

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    # ------------------------------------------------------------------ helpers
    def _gather(self, futures: Mapping[int, Any], timeout: float,
                late: set[int] | None = None) -> tuple[dict[int, Any], dict[int, str]]:
        """Results of the futures done within ``timeout``; ``failures`` says why each other one is missing;
        the ids of those not done in time are added to ``late``."""
        ready = self.runtime.wait(futures.values(), timeout) if futures else set()
        results: dict[int, Any] = {}
        failures: dict[int, str] = {}
        for member_id, future in futures.items():
            if future not in ready:
                failures[member_id] = f"no answer within {timeout:g} s"
                if late is not None:
                    late.add(member_id)
                continue
            try:
                results[member_id] = self.runtime.get(future)
            except Exception as error:
                fatal = _write_error(error)
                if fatal is not None:  # a full disk or a read-only output: the run cannot go on
                    raise fatal from None
                failures[member_id] = self.runtime.describe(error)
        return results, failures

    def _fence(self, generation: int, member_ids: Iterable[int]) -> None:
        """A member that did not answer in time has left ``generation``: a fence file that it reads before its
        rows of it count (mapper_pbt.population.member, "Frozen"), and its rows of it so far removed, before
        selection."""
        for member_id in sorted(member_ids):
            text = json.dumps({"generation": generation, "member_id": member_id,
                               "reason": f"no answer within population.member_timeout_s = {self.timeout_s:g} s"})
            atomic_write(checkpoint.fence_path(self.run_dir, generation, member_id),
                         lambda handle, text=text: handle.write(text.encode()))
            remove_writer_rows(self.run_dir, f"member-{member_id}", [generation])

    def _call_all(self, method: str, member_ids: Iterable[int], *args: Any) -> dict[int, Any]:
        futures: dict[int, Any] = {}
        for member_id in member_ids:
            try:
                futures[member_id] = getattr(self.members[member_id], method).remote(*args)
            except Exception:  # a handle that cannot even submit: treated as a failure by the caller
                continue
        return futures

    def _exchange_opponents(self, member_ids: list[int]) -> None:
        # interaction: mixed. Member i's other agents follow a snapshot of a random other member j.
        if len(member_ids) < 2:
            return
        # A late member is still busy with its last generation: asking it for weights would hold up every
        # member that waits for them, so snapshots come from the members that answered in time.
        sources = [j for j in member_ids if j not in self.late] or member_ids
        futures = {}
        weights = {j: self.members[j].get_weights.remote() for j in sources}
        for i in member_ids:
            others = [j for j in sources if j != i] or [j for j in sources]
            j = others[int(self.opponent_rng.integers(len(others)))]
            futures[i] = self.members[i].set_opponent_weights.remote(weights[j])
        self._gather(futures, self.timeout_s)

    # ------------------------------------------------------------------ one generation
    def step(self) -> dict[str, Any]:
        """Run generation ``self.generation``; return its summary (also appended to ``history``), with
        ``progress``, the generation's progress line."""
        summary = self._step()
        summary["progress"] = self.progress_line(summary)
        return summary

    def _step(self) -> dict[str, Any]:
        if self.done:
            return {"generation": self.generation - 1, "done": True, "done_reason": self.done_reason,
                    "stopped": False}
        if not self.members:
            raise CoordinatorError("members: no member handles; expected population.size handles")
        generation, stage_index = self.generation, self.stage_index
        if self._stop.is_set():
            return {"generation": generation, "stage_index": stage_index, "stopped": True, "done": False,
                    "reports": {}, "failures": {}, "replaced": {}, "selection_s": 0.0, "copy_s": 0.0,
                    "wall_s": 0.0}
        stage = self.config.curriculum[stage_index]
        start = time.perf_counter()
        member_ids = sorted(self.members)
        if self.config.effective_interaction == "shared":
            reports, failures = self._run_shared(generation, stage_index, member_ids)
            self.late = set()
        else:
            if self.config.effective_interaction == "mixed":
                self._exchange_opponents(member_ids)
            futures = self._call_all("run_generation", member_ids, generation, stage_index, self.elapsed_s)
            hook = self.hooks.get("after_dispatch")
            if hook is not None:
                hook(self, generation, futures)
            late: set[int] = set()
            reports, failures = self._gather(futures, self.timeout_s, late)
            self._fence(generation, late)
            self.late = late
            for member_id in member_ids:
                if member_id not in futures:
                    failures[member_id] = "could not submit run_generation"
        train_s = time.perf_counter() - start
        stopped = self._stop.is_set() or any(r.get("stopped") for r in reports.values())
        returns = {i: r["accumulated_return"] for i, r in reports.items()
                   if not r.get("stopped") and math.isfinite(r["accumulated_return"])}
        for member_id, report in reports.items():
            if member_id not in returns and not report.get("stopped"):
                failures[member_id] = "no finite accumulated return"
        summary: dict[str, Any] = {
            "generation": generation, "stage_index": stage_index, "stage": stage.name,
            "reports": reports, "failures": failures, "stopped": stopped, "done": False, "replaced": {},
            "selection_s": 0.0, "copy_s": 0.0, "shared_attempts": self.shared_attempts}
        if self.config.effective_interaction == "shared":
            summary["traffic"] = dict(self.shared_traffic)
        if stopped:
            summary["wall_s"] = time.perf_counter() - start
            self.history.append(summary)
            return summary
        if not returns:
            self.empty_generations += 1
            if self.empty_generations >= MAX_EMPTY_GENERATIONS:
                raise CoordinatorError(f"generation {generation}: no member reported for "
                                       f"{self.empty_generations} generations in a row ({failures})")
            summary["wall_s"] = time.perf_counter() - start
            self.generation += 1
            self.elapsed_s += summary["wall_s"]
            self._check_limits()
            summary.update(done=self.done, done_reason=self.done_reason)
            self.history.append(summary)
            return summary
        self.empty_generations = 0

        # Selection: the pure rule on the returns of the members that reported.
        t0 = time.perf_counter()
        evolve = self.config.evolves
        eta = self.config.evolution.eta if evolve else 0.0
        kind = self.config.evolution.fitness
        fitness = fitness_values(kind, returns, {i: reports[i]["mean_success"] for i in returns})
        selection = select(returns, eta, self.rng, fitness=fitness, fitness_kind=kind)
        selection_s = time.perf_counter() - t0

        # Copy: one get_state of the winner, its future handed to every replaced member.
        t0 = time.perf_counter()
        replacements = selection.replacements
        copy_failures: dict[int, str] = {}
        explored = self._explore(generation, selection.best_member_id, replacements, reports)
        if replacements:
            best = selection.best_member_id
            state = self.members[best].get_state.remote()
            if explored:
                futures = {}
                for member_id in replacements:
                    try:
                        futures[member_id] = self.members[member_id].set_state.remote(
                            state, None, explored[member_id][0])
                    except Exception:
                        continue
                _, copy_failures = self._gather(futures, self.timeout_s)
            else:
                _, copy_failures = self._gather(
                    self._call_all("set_state", replacements, state), self.timeout_s)
        copy_s = time.perf_counter() - t0
        summary.update(selection=selection, replaced=replacements, copy_failures=copy_failures,
                       selection_s=selection_s, copy_s=copy_s, best_member_id=selection.best_member_id)

        alerts = self._alerts(generation, {i: reports[i] for i in returns})
        summary["alerts"] = alerts
        if alerts:
            self.writer.append("alerts", [
                {"generation": generation, "member_id": a.member_id, "kind": a.kind, "window": a.window,
                 "return_change": a.return_change, "success_change": a.success_change, "message": a.message}
                for a in alerts])
        rows = []
        for row in selection.to_rows():
            row.update(generation=generation, selection_s=selection_s, copy_s=copy_s, stage=stage.name,
                       eta=eta)
            trained_with = reports[row["member_id"]].get("hyperparameters") or {}
            row.update({f"hp_{name}": float(value) for name, value in trained_with.items()})
            if row["member_id"] in explored:
                row["explore"] = "; ".join(op.describe() for op in explored[row["member_id"]][1])
            rows.append(row)
        self.writer.append("selection", rows)  # last: completed_generations relies on it
        self.writer.flush()
        rows_s = time.perf_counter() - t0 - copy_s

        # Checkpoint: the members that reported, after selection, then the coordinator.
        t0 = time.perf_counter()
        saved, save_failures = self._gather(self._call_all("save_checkpoint", sorted(reports), generation),
                                            self.timeout_s)
        summary["checkpoint_failures"] = save_failures
        checkpoint_s = time.perf_counter() - t0

        best_success = max(reports[i]["mean_success"] for i in returns)
        mean_success = float(np.mean([reports[i]["mean_success"] for i in returns]))
        self.agent_steps += int(sum(r["env_steps"] for r in reports.values()))
        self.generation = generation + 1
        self.stage_generations += 1
        self._advance_curriculum(best_success)
        wall_s = time.perf_counter() - start
        self.elapsed_s += wall_s
        self._check_limits()
        population_alert = next((a for a in alerts if a.member_id < 0), None)
        if population_alert is not None and self.config.run.stop_on_alert and not self.done:
            self.done, self.done_reason = True, f"run.stop_on_alert: {population_alert.message}"
        t0 = time.perf_counter()
        compact_s = 0.0
        if saved:
            checkpoint.save_coordinator(self.run_dir, generation, self.state())
            checkpoint.mark_complete(self.run_dir, generation, sorted(saved))
            checkpoint.prune(self.run_dir, keep=2)
            checkpoint_s += time.perf_counter() - t0
            if self.config.run.compact_results:  # complete: nobody adds rows to it any more
                t1 = time.perf_counter()
                compact(self.run_dir, generation)
                compact_s = time.perf_counter() - t1
        # Where the generation's time went (bench population): training (the members' generation, or the
        # shared rounds), selection, weight copies, the selection rows, checkpoints, compaction.
        summary["phases_s"] = {"train": train_s, "selection": selection_s, "copy": copy_s, "rows": rows_s,
                               "checkpoint": checkpoint_s, "compact": compact_s}
        summary.update(
            wall_s=wall_s, best_success=best_success, mean_success=mean_success,
            mean_return=float(np.mean([reports[i]["mean_return"] for i in returns])),
            agent_steps=int(sum(r["env_steps"] for r in reports.values())),
            done=self.done, done_reason=self.done_reason, next_stage_index=self.stage_index,
            elapsed_s=self.elapsed_s)
        self.history.append(summary)
        return summary

    def _explore(self, generation: int, best: int, replacements: Mapping[int, int],
                 reports: Mapping[int, Mapping[str, Any]]) -> dict[int, tuple[dict[str, float], tuple]]:
        """``evolution.explore``: for each replaced member, the winner's hyperparameters (as it trained with
        them in ``generation``) perturbed, and what was done; empty when explore is off."""
        spec = self.config.evolution.explore
        winner = reports[best].get("hyperparameters") if best in reports else None
        if not spec.enabled or not replacements or not winner:
            return {}
        return {member_id: explore(winner, spec.parameters, spec.bounds, spec.perturbation_factors,
                                   spec.resample_probability, explore_rng(self.explore_seed, generation, member_id))
                for member_id in replacements}

    # ------------------------------------------------------------------ interaction: shared
    def _submit(self, member_id: int, method: str, num_returns: int, *args: Any) -> list[Any]:
        call = getattr(self.members[member_id], method)
        if num_returns == 1:
            return [call.remote(*args)]
        return list(call.options(num_returns=num_returns).remote(*args))

    def _run_shared(self, generation: int, stage_index: int,
                    member_ids: list[int]) -> tuple[dict[int, Any], dict[int, str]]:
        """One shared generation in rounds; on a failure every member rolls back to the last complete
        checkpoint and the generation runs again (at most population.max_restarts + 1 attempts)."""
        attempts = self.config.population.max_restarts + 1
        failures: dict[int, str] = {}
        for attempt in range(attempts):
            self.shared_attempts = attempt + 1
            reports, failures = self._shared_attempt(generation, stage_index, member_ids)
            if not failures:
                return reports, failures
            if self._stop.is_set():
                break
            rollback = self._call_all("shared_abort", member_ids, generation)
            restored, abort_failures = self._gather(rollback, self.timeout_s)
            print(f"generation {generation}: shared attempt {attempt + 1} failed ({failures}); members rolled "
                  f"back to generation {sorted(set(restored.values()), key=str)}"
                  + (f", rollback failed for {abort_failures}" if abort_failures else ""), flush=True)
        return {}, failures

    def _shared_attempt(self, generation: int, stage_index: int,
                        member_ids: list[int]) -> tuple[dict[int, Any], dict[int, str]]:
        """Rounds until every member has counted K episodes (module doc of mapper_pbt.population.member, 'shared')."""
        size = len(member_ids)
        if size != self.config.population.size:
            missing = sorted(set(range(self.config.population.size)) - set(member_ids))
            return {}, {m: "member handle missing: a shared world needs every member" for m in missing}
        self.shared_traffic = {"rounds": 0, "weight_installs": 0, "weight_bytes": 0, "piece_bytes": 0,
                               "max_policy_lag": 0}
        _, failures = self._gather(self._call_all("shared_begin", member_ids, generation, stage_index),
                                   self.timeout_s)
        if failures:
            return {}, failures
        interval = self.config.evolution.interval_episodes
        n_steps = None if self.config.a2c.returns == "monte_carlo" else self.config.a2c.n_steps
        needs, feeds = routes(size, self.config.stage_env(stage_index).world.num_agents, self.config.run.seed,
                              stage_index)  # population/slots.py
        published = {m: self.members[m].publish.remote() for m in member_ids}
        acting = published  # the weights the other members' slots act with (refreshed every R rounds)
        refresh = self.config.population.shared_weight_refresh
        hook = self.hooks.get("after_dispatch")
        first = True
        stopped = False
        round_index = 0
        while True:
            if round_index % refresh == 0:
                acting = published
            round_index += 1
            try:
                pieces = {h: self._submit(h, "shared_sample", len(needs[h][1]), generation, n_steps,
                                          *[acting[j] for j in needs[h][0]]) for h in member_ids}
                outs = {m: self._submit(m, "shared_learn", 2, generation, self.elapsed_s,
                                        *[pieces[h][index] for h, index in feeds[m]])
                        for m in member_ids}
            except Exception as error:  # a handle that cannot even submit
                return {}, {-1: self.runtime.describe(error)}
            published = {m: outs[m][0] for m in member_ids}
            progress_refs = {m: outs[m][1] for m in member_ids}
            if first and hook is not None:
                hook(self, generation, progress_refs)
            first = False
            progress, failures = self._gather(progress_refs, self.timeout_s)
            if failures:
                return {}, failures
            self._count_traffic(progress.values())
            if self._stop.is_set():
                stopped = True
                break
            if all(p["counted"] >= interval for p in progress.values()):
                break
        reports, failures = self._gather(self._call_all("shared_end", member_ids, generation, stopped),
                                         self.timeout_s)
        return reports, failures

    def _count_traffic(self, progress: Iterable[Mapping[str, Any]]) -> None:
        # The generation's weight installs and bytes moved between hosts (the summary's `traffic`).
        rounds = list(progress)
        traffic = self.shared_traffic
        traffic["rounds"] += 1
        for name in ("weight_installs", "weight_bytes", "piece_bytes"):
            traffic[name] += int(sum(p.get(name, 0) for p in rounds))
        traffic["max_policy_lag"] = max([traffic["max_policy_lag"], *(int(p.get("policy_lag", 0)) for p in rounds)])

    def _advance_curriculum(self, best_success: float) -> None:
        stage = self.config.curriculum[self.stage_index]
        by_count = stage.generations is not None and self.stage_generations >= stage.generations
        by_success = stage.success_threshold is not None and best_success >= stage.success_threshold
        if not (by_count or by_success):
            return
        why = (f"{self.stage_generations} generations" if by_count
               else f"best success {best_success:.3f} >= {stage.success_threshold}")
        if self.stage_index + 1 < len(self.config.curriculum):
            self.stage_index += 1
            self.stage_generations = 0
        else:
            self.done, self.done_reason = True, f"curriculum finished (stage {stage.name}: {why})"
            self.curriculum_done = True

    def _check_limits(self) -> None:
        run = self.config.run
        if self.done:
            return
        if run.max_generations is not None and self.generation >= run.max_generations:
            self.done, self.done_reason = True, f"run.max_generations = {run.max_generations} reached"
        elif run.max_wall_time_s is not None and self.elapsed_s >= run.max_wall_time_s:
            self.done, self.done_reason = True, f"run.max_wall_time_s = {run.max_wall_time_s:g} reached"
        elif run.max_agent_steps is not None and self.agent_steps >= run.max_agent_steps:
            self.done, self.done_reason = True, f"run.max_agent_steps = {run.max_agent_steps} reached"

    def _alerts(self, generation: int, reports: Mapping[int, Mapping[str, Any]]) -> list[Any]:
        """The reward-hacking rule (mapper_pbt.population.alerts) on each member's and the population's trend; a
        member alerted once is not alerted again within the same window."""
        window = self.config.run.alert_window
        points = {i: (float(r["mean_return"]), float(r["mean_success"])) for i, r in reports.items()}
        if points:
            points[-1] = (float(np.mean([p[0] for p in points.values()])),
                          float(np.mean([p[1] for p in points.values()])))
        alerts = []
        for member_id, point in sorted(points.items()):
            trend = self.trends.setdefault(member_id, [])
            trend.append(point)
            del trend[:-2 * window]  # the slow rule's window
            alert = reward_hacking(trend, window, member_id)
            if alert is not None and generation - self.last_alert.get(member_id, -(10**9)) >= window:
                self.last_alert[member_id] = generation
                alerts.append(alert)
        return alerts

    # ------------------------------------------------------------------ the whole run
    def run(self, on_generation: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
        """Generations until done or stopped; ``on_generation(summary)`` after each."""
        summary: dict[str, Any] = {"done": self.done, "stopped": False}
        while not self.done and not self._stop.is_set():
            summary = self.step()
            if on_generation is not None:
                on_generation(summary)
            if summary.get("stopped"):
                break
        return {"generation": self.generation, "done": self.done, "done_reason": self.done_reason,
                "stopped": self._stop.is_set() or bool(summary.get("stopped")), "elapsed_s": self.elapsed_s}

    def remaining_generations(self) -> int | None:
        """Generations left by the run's limits and the curriculum's counts; None if unbounded."""
        bounds = []
        if self.config.run.max_generations is not None:
            bounds.append(self.config.run.max_generations - self.generation)
        stages = self.config.curriculum[self.stage_index:]
        if all(s.generations is not None for s in stages):
            bounds.append(sum(s.generations for s in stages) - self.stage_generations)
        return max(0, min(bounds)) if bounds else None

    def time_left_s(self) -> float | None:
        """Estimated seconds left: remaining generations x mean generation time, capped by the wall limit."""
        timed = [h["wall_s"] for h in self.history if "wall_s" in h and not h.get("stopped")]
        estimates = []
        remaining = self.remaining_generations()
        if remaining is not None and timed:
            estimates.append(remaining * float(np.mean(timed[-5:])))
        if self.config.run.max_wall_time_s is not None:
            estimates.append(max(0.0, self.config.run.max_wall_time_s - self.elapsed_s))
        return min(estimates) if estimates else None

    def progress_line(self, summary: Mapping[str, Any]) -> str:
        """One line per generation (:func:`progress.progress_line`)."""
        return progress_line(self.config, summary, self.generation, self.stage_index, self.stage_generations,
                             self.time_left_s())

    def close(self) -> None:
        self.writer.flush()
