"""How a generation is driven over the members, one driver per ``population.interaction`` (issue 27, step 1).

Every driver has one method, ``drive(generation, stage_index, member_ids, elapsed_s, late) -> Drive``: it runs
the generation's training on the members and brings back their :class:`~.seam.MemberReport` s, why each other
member is missing, and who did not answer in time. Selection, copies, rows and checkpoints are the
coordinator's (``Coordinator._step``); a driver only trains.

- :class:`SelfPlay` (``self``): each member's own worlds, all its agents; ``run_generation`` on every member at
  once, then wait up to ``population.member_timeout_s``; a member late is fenced out of the generation.
- :class:`Mixed` (``mixed``): the same, after each member's other agents are given a snapshot of another
  member's weights (drawn with the coordinator's opponent RNG, from the members that answered last time).
- :class:`Shared` (``shared``, the paper's scheme): the generation in rounds. Every member samples its worlds
  with the published weights of the members that hold slots there (``shared_sample``, one piece per slot
  owner), then learns from its pieces of every host's worlds (``shared_learn``) and publishes its new weights;
  rounds go on until every member has counted K episodes (``shared_end``). On any failure every member rolls
  back to the last complete checkpoint (``shared_abort``) and the generation runs again, at most
  ``population.max_restarts + 1`` attempts (module doc of :mod:`mapper_pbt.population.member`, "shared").

:class:`MemberCalls` is the coordinator's side of the seam the drivers use: submit a method on members'
handles, wait for the futures within the timeout, fence the late. Imports neither ray nor torch.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from ..config import Config
from ..learning import checkpoint
from ..results.files import WriteError, atomic_write
from ..results.tables import remove_writer_rows
from .seam import MemberReport, RoundProgress, traffic_of
from .slots import routes


def _write_error(error: BaseException) -> WriteError | None:
    """The WriteError behind ``error`` (itself, or the ``cause`` of a ``RayTaskError``), else None."""
    for candidate in (getattr(error, "cause", None), error):
        if isinstance(candidate, WriteError):
            return WriteError(str(candidate))
    return None


class MemberCalls:
    """Calls on the members' handles (``handle.method.remote(*args)`` -> a future), waited on by ``runtime``
    (``remote.RayRuntime`` or ``local.LocalRuntime``), each wait at most ``timeout_s``."""

    def __init__(self, members: Mapping[int, Any], runtime: Any, timeout_s: float, run_dir: Any) -> None:
        self.members = members  # the coordinator's dict itself
        self.runtime = runtime
        self.timeout_s = timeout_s
        self.run_dir = run_dir
        self.gone: set[int] = set()  # members whose actor will never answer again (runtime.gone), to revive

    def revive_gone(self, generation: int) -> list[int]:
        """A fresh actor for every member whose actor is gone for good, where the runtime can start one (its
        constructor reloads the member's newest state, as a restart's does); returns those revived."""
        revived = []
        for member_id in sorted(self.gone):
            try:
                self.members[member_id] = self.runtime.revive(member_id)
            except Exception as error:
                print(f"note: generation {generation}: member {member_id}'s actor is gone and was not started "
                      f"again ({error})", flush=True)
                continue
            revived.append(member_id)
            print(f"note: generation {generation}: member {member_id}'s actor was gone for good; started again",
                  flush=True)
        self.gone.clear()
        return revived

    def call_all(self, method: str, member_ids: Iterable[int], *args: Any) -> dict[int, Any]:
        """``{member: future}`` of ``method(*args)`` on each member; a handle that cannot even submit is left
        out (the caller counts it as failed)."""
        futures: dict[int, Any] = {}
        for member_id in member_ids:
            try:
                futures[member_id] = getattr(self.members[member_id], method).remote(*args)
            except Exception:
                continue
        return futures

    def submit(self, member_id: int, method: str, num_returns: int, *args: Any) -> list[Any]:
        """``method(*args)`` on one member, its ``num_returns`` futures."""
        call = getattr(self.members[member_id], method)
        if num_returns == 1:
            return [call.remote(*args)]
        return list(call.options(num_returns=num_returns).remote(*args))

    def gather(self, futures: Mapping[int, Any],
               late: set[int] | None = None) -> tuple[dict[int, Any], dict[int, str]]:
        """Results of the futures done within the timeout; ``failures`` says why each other one is missing;
        the ids of those not done in time are added to ``late``. A member's failed write (a full disk, a
        read-only output) stops the run: it is raised."""
        ready = self.runtime.wait(futures.values(), self.timeout_s) if futures else set()
        results: dict[int, Any] = {}
        failures: dict[int, str] = {}
        for member_id, future in futures.items():
            if future not in ready:
                failures[member_id] = f"no answer within {self.timeout_s:g} s"
                if late is not None:
                    late.add(member_id)
                continue
            try:
                results[member_id] = self.runtime.get(future)
            except Exception as error:
                fatal = _write_error(error)
                if fatal is not None:
                    raise fatal from None
                failures[member_id] = self.runtime.describe(error)
                if self.runtime.gone(error, self.members[member_id]):
                    self.gone.add(member_id)
        return results, failures

    def fence(self, generation: int, member_ids: Iterable[int]) -> None:
        """A member that did not answer in time has left ``generation``: a fence file that it reads before its
        rows of it count (mapper_pbt.population.member, "Frozen"), and its rows of it so far removed, before
        selection."""
        for member_id in sorted(member_ids):
            text = json.dumps({"generation": generation, "member_id": member_id,
                               "reason": f"no answer within population.member_timeout_s = {self.timeout_s:g} s"})
            atomic_write(checkpoint.fence_path(self.run_dir, generation, member_id),
                         lambda handle, text=text: handle.write(text.encode()))
            remove_writer_rows(self.run_dir, f"member-{member_id}", [generation])


@dataclass
class Drive:
    """What a driver brings back from one generation's training."""

    reports: dict[int, MemberReport]
    failures: dict[int, str]
    late: set[int] = field(default_factory=set)  # did not answer in time (self, mixed)
    attempts: int | None = None  # shared: attempts it took
    traffic: dict[str, int] | None = None  # shared: the last attempt's traffic (seam.traffic_of)


class Driver(Protocol):
    def drive(self, generation: int, stage_index: int, member_ids: list[int], elapsed_s: float,
              late: set[int]) -> Drive:
        """Train generation ``generation`` on ``member_ids``; ``late``: who did not answer last time."""
        ...


#: ``on_dispatch(generation, futures)``: called once the generation's first calls are out (the coordinator's
#: ``after_dispatch`` hook, for fault tests).
OnDispatch = Callable[[int, Mapping[int, Any]], None]


class SelfPlay:
    """``interaction: self``: every member trains alone in its worlds, all at once."""

    def __init__(self, calls: MemberCalls, on_dispatch: OnDispatch) -> None:
        self.calls = calls
        self.on_dispatch = on_dispatch

    def drive(self, generation: int, stage_index: int, member_ids: list[int], elapsed_s: float,
              late: set[int]) -> Drive:
        futures = self.calls.call_all("run_generation", member_ids, generation, stage_index, elapsed_s)
        self.on_dispatch(generation, futures)
        now_late: set[int] = set()
        reports, failures = self.calls.gather(futures, now_late)
        # A member whose actor is gone for good: a fresh actor, which reloads its state, runs the generation
        # again (its own rows of it are removed first, as on a restart), so selection sees every member.
        revived = [m for m in self.calls.revive_gone(generation) if m in failures]
        if revived:
            again, still = self.calls.gather(self.calls.call_all("run_generation", revived, generation, stage_index,
                                                                 elapsed_s), now_late)
            for member_id in revived:
                failures.pop(member_id, None)
            reports.update(again)
            failures.update(still)
        self.calls.fence(generation, now_late)
        for member_id in member_ids:
            if member_id not in futures:
                failures[member_id] = "could not submit run_generation"
        return Drive(reports, failures, now_late)


class Mixed(SelfPlay):
    """``interaction: mixed``: as :class:`SelfPlay`, each member's other agents following a snapshot of a
    random other member's weights, drawn with ``opponent_rng()`` (the coordinator's, in its checkpoint)."""

    def __init__(self, calls: MemberCalls, on_dispatch: OnDispatch,
                 opponent_rng: Callable[[], np.random.Generator]) -> None:
        super().__init__(calls, on_dispatch)
        self.opponent_rng = opponent_rng

    def drive(self, generation: int, stage_index: int, member_ids: list[int], elapsed_s: float,
              late: set[int]) -> Drive:
        self._exchange_opponents(member_ids, late)
        return super().drive(generation, stage_index, member_ids, elapsed_s, late)

    def _exchange_opponents(self, member_ids: list[int], late: set[int]) -> None:
        if len(member_ids) < 2:
            return
        # A late member is still busy with its last generation: asking it for weights would hold up every
        # member that waits for them, so snapshots come from the members that answered in time.
        members = self.calls.members
        sources = [j for j in member_ids if j not in late] or member_ids
        weights = {j: members[j].get_weights.remote() for j in sources}
        rng = self.opponent_rng()
        futures = {}
        for i in member_ids:
            others = [j for j in sources if j != i] or [j for j in sources]
            j = others[int(rng.integers(len(others)))]
            futures[i] = members[i].set_opponent_weights.remote(weights[j])
        self.calls.gather(futures)


class Shared:
    """``interaction: shared`` (the paper's scheme): the members' agents share the worlds; module doc."""

    def __init__(self, calls: MemberCalls, on_dispatch: OnDispatch, config: Config,
                 stopping: Callable[[], bool]) -> None:
        self.calls = calls
        self.on_dispatch = on_dispatch
        self.config = config
        self.stopping = stopping

    def drive(self, generation: int, stage_index: int, member_ids: list[int], elapsed_s: float,
              late: set[int]) -> Drive:
        """Attempts until one has no failure; after a failed one every member rolls back and it runs again."""
        attempts = self.config.population.max_restarts + 1
        failures: dict[int, str] = {}
        traffic: dict[str, int] | None = None
        for attempt in range(attempts):
            reports, failures, traffic = self._attempt(generation, stage_index, member_ids, elapsed_s)
            if not failures:
                return Drive(reports, failures, attempts=attempt + 1, traffic=traffic)
            if self.stopping():
                break
            self.calls.revive_gone(generation)  # a fresh actor for a member gone for good, rolled back with the rest
            restored, abort_failures = self.calls.gather(self.calls.call_all("shared_abort", member_ids, generation))
            print(f"generation {generation}: shared attempt {attempt + 1} failed ({failures}); members rolled "
                  f"back to generation {sorted(set(restored.values()), key=str)}"
                  + (f", rollback failed for {abort_failures}" if abort_failures else ""), flush=True)
        return Drive({}, failures, attempts=attempt + 1, traffic=traffic)

    def _attempt(self, generation: int, stage_index: int, member_ids: list[int],
                 elapsed_s: float) -> tuple[dict[int, MemberReport], dict[int, str], dict[str, int]]:
        """Rounds until every member has counted K episodes; the reports, the failures and the traffic."""
        calls, config = self.calls, self.config
        size = len(member_ids)
        rounds: list[list[RoundProgress]] = []
        if size != config.population.size:
            missing = sorted(set(range(config.population.size)) - set(member_ids))
            return {}, {m: "member handle missing: a shared world needs every member" for m in missing}, \
                traffic_of(rounds)
        _, failures = calls.gather(calls.call_all("shared_begin", member_ids, generation, stage_index))
        if failures:
            return {}, failures, traffic_of(rounds)
        interval = config.evolution.interval_episodes
        n_steps = None if config.a2c.returns == "monte_carlo" else config.a2c.n_steps
        needs, feeds = routes(size, config.stage_env(stage_index).world.num_agents, config.run.seed,
                              stage_index)  # population/slots.py
        published = {m: calls.members[m].publish.remote() for m in member_ids}
        acting = published  # the weights the other members' slots act with (refreshed every R rounds)
        refresh = config.population.shared_weight_refresh
        first = True
        stopped = False
        round_index = 0
        while True:
            if round_index % refresh == 0:
                acting = published
            round_index += 1
            try:
                pieces = {h: calls.submit(h, "shared_sample", len(needs[h][1]), generation, n_steps,
                                          *[acting[j] for j in needs[h][0]]) for h in member_ids}
                outs = {m: calls.submit(m, "shared_learn", 2, generation, elapsed_s,
                                        *[pieces[h][index] for h, index in feeds[m]])
                        for m in member_ids}
            except Exception as error:  # a handle that cannot even submit
                return {}, {-1: calls.runtime.describe(error)}, traffic_of(rounds)
            published = {m: outs[m][0] for m in member_ids}
            progress_refs = {m: outs[m][1] for m in member_ids}
            if first:
                self.on_dispatch(generation, progress_refs)
            first = False
            progress, failures = calls.gather(progress_refs)
            if failures:
                return {}, failures, traffic_of(rounds)
            rounds.append(list(progress.values()))
            if self.stopping():
                stopped = True
                break
            if all(p.counted >= interval for p in progress.values()):
                break
        reports, failures = calls.gather(calls.call_all("shared_end", member_ids, generation, stopped))
        return reports, failures, traffic_of(rounds)


def driver_for(config: Config, calls: MemberCalls, on_dispatch: OnDispatch, stopping: Callable[[], bool],
               opponent_rng: Callable[[], np.random.Generator]) -> Driver:
    """The driver of ``config.effective_interaction``."""
    interaction = config.effective_interaction
    if interaction == "shared":
        return Shared(calls, on_dispatch, config, stopping)
    if interaction == "mixed":
        return Mixed(calls, on_dispatch, opponent_rng)
    return SelfPlay(calls, on_dispatch)


__all__ = ["Drive", "Driver", "MemberCalls", "Mixed", "SelfPlay", "Shared", "driver_for"]
