"""The selection coordinator: synchronous generations over the population, Algorithm 1's outer loop.

A plain class that drives member *handles*: objects whose methods are called as
``handle.method.remote(*args)`` and return futures (Ray actor handles and ObjectRefs, or the in-process
:class:`LocalHandle` and ``concurrent.futures.Future``). A *runtime* waits on and resolves the futures
(``remote.RayRuntime`` or :class:`LocalRuntime`). A future passed as an argument is resolved by the callee,
so the winner's state travels member to member and never through the coordinator. One generation
(``Coordinator._step``: drive, select and copy, record, checkpoint, advance)::

    drive: the interaction's driver (population/drivers.py) trains every member for the generation and
        brings back their seam.MemberReport s: [self] futures = {i: member_i.run_generation.remote(g, stage,
        wall_time)}, [mixed] the same after each member's opponents get another member's weights, [shared]
        rounds of shared_sample / shared_learn; it waits until all are done or population.member_timeout_s
        passes; a member that raised, died or is late is left out of this generation's selection, and the
        run goes on; a member's failed write (files.WriteError: disk full, read-only) stops the run with it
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

import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from ..config import Config
from ..errors import MapperError
from ..learning import checkpoint
from ..results.run_dir import RunDir, RunDirLike
from ..results.storage import set_retry_limit
from ..results.tables import ResultWriter, compact
from ..seeds import coordinator_seeds, explore_rng
from .alerts import reward_hacking
from .drivers import MemberCalls, driver_for
from .explore import explore
from .local import LocalRuntime
from .progress import progress_line
from .seam import GenerationSummary, MemberReport
from .selection import fitness_values, select


class CoordinatorError(MapperError, RuntimeError):
    """The run cannot go on (no member reported for several generations, bad member handles)."""


#: Generations in a row without a single member report after which the run fails.
MAX_EMPTY_GENERATIONS = 3


class Coordinator:
    """Runs generations over ``members`` (``{member_id: handle}``), see the module doc.

    ``runtime``: how to wait on the handles' futures (default :class:`LocalRuntime`). The constructor
    reloads the state of the latest complete checkpoint under ``run_dir`` when there is one, so
    ``generation`` is then the generation after it. ``hooks``: optional callables, for tests and tools:
    ``after_dispatch(coordinator, generation, futures)`` runs once every member's ``run_generation`` has
    been submitted.
    """

    def __init__(self, config: Config, run_dir: RunDirLike, run_id: str, seed: int,
                 members: Mapping[int, Any] | None = None, runtime: Any = None,
                 hooks: Mapping[str, Callable[..., Any]] | None = None) -> None:
        self.config = config
        set_retry_limit(config.run.storage_retry_s)  # this process's object-store outages (results.storage)
        self.run_dir = RunDir.of(run_dir)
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
        self.agent_steps = 0  # the population's agent-steps over the run (run.max_agent_steps)
        #: (mean return, mean success) per generation of each member and of the population (-1), for the
        #: reward-hacking alert; in the checkpoint, so a resumed run alerts where the uninterrupted one does.
        self.trends: dict[int, list[tuple[float, float]]] = {}
        self.last_alert: dict[int, int] = {}
        self.history: list[GenerationSummary] = []
        self._stop = threading.Event()
        self._restore()
        # After _restore: the driver draws with the opponent RNG the checkpoint gave back.
        self.calls = MemberCalls(self.members, self.runtime, self.timeout_s, self.run_dir)
        self.driver = driver_for(config, self.calls, self._dispatched, self._stop.is_set, lambda: self.opponent_rng)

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

    def _dispatched(self, generation: int, futures: Mapping[int, Any]) -> None:
        hook = self.hooks.get("after_dispatch")
        if hook is not None:
            hook(self, generation, futures)

    # ------------------------------------------------------------------ one generation
    def step(self) -> GenerationSummary:
        """Run generation ``self.generation``; return its summary (also appended to ``history``), with
        ``progress``, the generation's progress line."""
        summary = self._step()
        summary.progress = self.progress_line(summary)
        return summary

    def _step(self) -> GenerationSummary:
        """Drive, select, copy, record, checkpoint, advance."""
        if self.done:
            return GenerationSummary(generation=self.generation - 1, done=True, done_reason=self.done_reason,
                                     already_done=True)
        if not self.members:
            raise CoordinatorError("members: no member handles; expected population.size handles")
        generation, stage_index = self.generation, self.stage_index
        if self._stop.is_set():
            return GenerationSummary(generation=generation, stage_index=stage_index, stopped=True)
        stage = self.config.curriculum[stage_index]
        start = time.perf_counter()
        drive = self.driver.drive(generation, stage_index, sorted(self.members), self.elapsed_s, self.late)
        self.late = drive.late
        train_s = time.perf_counter() - start
        reports, failures = drive.reports, drive.failures
        summary = GenerationSummary(generation=generation, stage_index=stage_index, stage=stage.name,
                                    reports=reports, failures=failures, shared_attempts=drive.attempts,
                                    traffic=drive.traffic)
        summary.stopped = self._stop.is_set() or any(r.stopped for r in reports.values())
        returns = {i: r.accumulated_return for i, r in reports.items() if r.selectable}
        for member_id, report in reports.items():
            if member_id not in returns and not report.stopped:
                failures[member_id] = "no finite accumulated return"
        if summary.stopped:
            summary.wall_s = time.perf_counter() - start
            self.history.append(summary)
            return summary
        if not returns:
            return self._without_reports(summary, start)
        self.empty_generations = 0

        explored = self._select_and_copy(summary, returns)
        t0 = time.perf_counter()
        self._record(summary, returns, explored)
        rows_s = time.perf_counter() - t0

        # Checkpoint: the members that reported, after selection, then the coordinator (below).
        t0 = time.perf_counter()
        saved, summary.checkpoint_failures = self.calls.gather(
            self.calls.call_all("save_checkpoint", sorted(reports), generation))
        checkpoint_s = time.perf_counter() - t0

        summary.best_success = max(reports[i].mean_success for i in returns)
        summary.mean_success = float(np.mean([reports[i].mean_success for i in returns]))
        summary.mean_return = float(np.mean([reports[i].mean_return for i in returns]))
        summary.agent_steps = int(sum(r.env_steps for r in reports.values()))
        self._advance(generation, summary)
        summary.wall_s = time.perf_counter() - start
        self.elapsed_s += summary.wall_s
        self._check_limits()
        population_alert = next((a for a in summary.alerts if a.member_id < 0), None)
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
        summary.phases_s = {"train": train_s, "selection": summary.selection_s, "copy": summary.copy_s,
                            "rows": rows_s,
                            "checkpoint": checkpoint_s, "compact": compact_s}
        summary.done, summary.done_reason = self.done, self.done_reason
        summary.next_stage_index, summary.elapsed_s = self.stage_index, self.elapsed_s
        self.history.append(summary)
        return summary

    def _without_reports(self, summary: GenerationSummary, start: float) -> GenerationSummary:
        """A generation in which no member reported: counted, and the run fails after a few in a row."""
        self.empty_generations += 1
        if self.empty_generations >= MAX_EMPTY_GENERATIONS:
            raise CoordinatorError(f"generation {summary.generation}: no member reported for "
                                   f"{self.empty_generations} generations in a row ({summary.failures})")
        summary.wall_s = time.perf_counter() - start
        self.generation += 1
        self.elapsed_s += summary.wall_s
        self._check_limits()
        summary.done, summary.done_reason = self.done, self.done_reason
        self.history.append(summary)
        return summary

    def _select_and_copy(self, summary: GenerationSummary,
                         returns: Mapping[int, float]) -> dict[int, tuple[dict[str, float], tuple]]:
        """Selection, the pure rule on the returns of the members that reported; then one ``get_state`` of
        the winner, its future handed to every replaced member (with its explored hyperparameters). Sets
        the summary's selection, replacements and their seconds; returns the explore steps (member -> what)."""
        t0 = time.perf_counter()
        reports = summary.reports
        eta = self.config.evolution.eta if self.config.evolves else 0.0
        kind = self.config.evolution.fitness
        fitness = fitness_values(kind, returns, {i: reports[i].mean_success for i in returns},
                                 {i: reports[i].accumulated_discounted_return for i in returns})
        selection = select(returns, eta, self.rng, fitness=fitness, fitness_kind=kind)
        selection_s = time.perf_counter() - t0
        replacements = selection.replacements
        explored = self._explore(summary.generation, selection.best_member_id, replacements, reports)
        if replacements:
            state = self.members[selection.best_member_id].get_state.remote()
            if explored:
                futures = {}
                for member_id in replacements:
                    try:
                        futures[member_id] = self.members[member_id].set_state.remote(
                            state, None, explored[member_id][0])
                    except Exception:
                        continue
                _, summary.copy_failures = self.calls.gather(futures)
            else:
                _, summary.copy_failures = self.calls.gather(self.calls.call_all("set_state", replacements, state))
        summary.selection, summary.replaced, summary.best_member_id = selection, replacements, selection.best_member_id
        summary.selection_s = selection_s
        summary.copy_s = time.perf_counter() - t0 - selection_s
        return explored

    def _record(self, summary: GenerationSummary, returns: Mapping[int, float],
                explored: Mapping[int, tuple[dict[str, float], tuple]]) -> None:
        """The reward-hacking alerts and the generation's ``selection`` rows (last: completed_generations
        relies on them), flushed."""
        generation, reports = summary.generation, summary.reports
        summary.alerts = alerts = self._alerts(generation, {i: reports[i] for i in returns})
        if alerts:
            self.writer.append("alerts", [
                {"generation": generation, "member_id": a.member_id, "kind": a.kind, "window": a.window,
                 "return_change": a.return_change, "success_change": a.success_change, "message": a.message}
                for a in alerts])
        eta = self.config.evolution.eta if self.config.evolves else 0.0
        rows = []
        for row in summary.selection.to_rows():
            row.update(generation=generation, selection_s=summary.selection_s, copy_s=summary.copy_s,
                       stage=summary.stage, eta=eta)
            trained_with = reports[row["member_id"]].hyperparameters or {}
            row.update({f"hp_{name}": float(value) for name, value in trained_with.items()})
            if row["member_id"] in explored:
                row["explore"] = "; ".join(op.describe() for op in explored[row["member_id"]][1])
            rows.append(row)
        self.writer.append("selection", rows)
        self.writer.flush()

    def _advance(self, generation: int, summary: GenerationSummary) -> None:
        self.agent_steps += summary.agent_steps
        self.generation = generation + 1
        self.stage_generations += 1
        self._advance_curriculum(summary.best_success)

    def _explore(self, generation: int, best: int, replacements: Mapping[int, int],
                 reports: Mapping[int, MemberReport]) -> dict[int, tuple[dict[str, float], tuple]]:
        """``evolution.explore``: for each replaced member, the winner's hyperparameters (as it trained with
        them in ``generation``) perturbed, and what was done; empty when explore is off."""
        spec = self.config.evolution.explore
        winner = reports[best].hyperparameters if best in reports else None
        if not spec.enabled or not replacements or not winner:
            return {}
        return {member_id: explore(winner, spec.parameters, spec.bounds, spec.perturbation_factors,
                                   spec.resample_probability, explore_rng(self.explore_seed, generation, member_id))
                for member_id in replacements}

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

    def _alerts(self, generation: int, reports: Mapping[int, MemberReport]) -> list[Any]:
        """The reward-hacking rule (mapper_pbt.population.alerts) on each member's and the population's trend; a
        member alerted once is not alerted again within the same window."""
        window = self.config.run.alert_window
        points = {i: (float(r.mean_return), float(r.mean_success)) for i, r in reports.items()}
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
    def run(self, on_generation: Callable[[GenerationSummary], None] | None = None) -> dict[str, Any]:
        """Generations until done or stopped; ``on_generation(summary)`` after each."""
        stopped = False
        while not self.done and not self._stop.is_set():
            summary = self.step()
            if on_generation is not None:
                on_generation(summary)
            if summary.stopped:
                stopped = True
                break
        return {"generation": self.generation, "done": self.done, "done_reason": self.done_reason,
                "stopped": self._stop.is_set() or stopped, "elapsed_s": self.elapsed_s}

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
        timed = [h.wall_s for h in self.history if not h.stopped]
        estimates = []
        remaining = self.remaining_generations()
        if remaining is not None and timed:
            estimates.append(remaining * float(np.mean(timed[-5:])))
        if self.config.run.max_wall_time_s is not None:
            estimates.append(max(0.0, self.config.run.max_wall_time_s - self.elapsed_s))
        return min(estimates) if estimates else None

    def progress_line(self, summary: GenerationSummary) -> str:
        """One line per generation (:func:`progress.progress_line`)."""
        return progress_line(self.config, summary, self.generation, self.stage_index, self.stage_generations,
                             self.time_left_s())

    def close(self) -> None:
        self.writer.flush()
