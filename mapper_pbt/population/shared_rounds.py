"""A member's side of a ``shared`` generation (the paper's population), as a mixin of
:class:`~mapper_pbt.population.member.Member`: the coordinator's driver (``drivers.Shared``) calls these methods,
round after round, on every member's handle.

The coordinator drives a shared generation in rounds (coordinator module doc): a member's worlds hold the agents
of its host set (every member when size <= agents; else the A members of its window on the ring,
population/slots.py), so each round is: every member samples its worlds with its set's published weights
(``shared_sample``, one piece per member of the set), then every member learns from its pieces of the worlds of
every host whose set holds it (``shared_learn``) and publishes its new weights; ``shared_end`` closes the
generation with the report ``run_generation`` would give, ``shared_abort`` rolls a failed attempt back.

The mixin uses the member's learner, rollouts, writer, counters and its row and checkpoint helpers; it holds
one piece of state of its own, ``_generation`` (the generation in progress, None between generations).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

from ..learning import checkpoint
from ..learning.learner import RolloutBatch
from .seam import MemberError, MemberReport, RoundProgress


class SharedRounds:
    """The ``shared_*`` methods of a member (module doc)."""

    def publish(self) -> dict[str, Any]:
        """This member's current weights and their version (its update count), for the others' worlds."""
        return {"member_id": self.member_id, "version": self.learner.updates, "weights": self.get_weights()}

    def shared_begin(self, generation: int, stage_index: int) -> None:
        """Start shared generation ``generation``: its stage, no rows of an earlier attempt, fresh tallies."""
        self._check_can_run(generation)
        if stage_index != self.stage_index:
            self._set_stage(stage_index)
        self._remove_own_rows(generation)
        self._generation = {"generation": generation, "stage": self.config.curriculum[stage_index].name,
                            "stage_index": stage_index, "start": time.perf_counter(), "counted": [],
                            "first": (self.episodes, self.updates, self.env_steps),
                            "timing": {"sample": 0.0, "update": 0.0, "write": 0.0},
                            "round_traffic": (0, 0), "traffic": {"installs": 0, "bytes": 0, "piece_bytes": 0}}
        self.rollouts.worker.forget_versions()

    def shared_members(self) -> tuple[int, ...]:
        """The members whose slots this member's worlds hold (its host set), in the order of its pieces."""
        return tuple(self.rollouts.worker.shared_members)

    def _in_generation(self, generation: int) -> dict[str, Any]:
        state = self._generation
        if state is None or state["generation"] != generation:
            # A member restarted mid-generation lost its tallies: the coordinator rolls the generation back.
            raise MemberError(f"member {self.member_id}: not in shared generation {generation} (restarted "
                              "since it began?)")
        return state

    def shared_sample(self, generation: int, n_steps: int | None, *published: Mapping[str, Any]) -> list[Any]:
        """One rollout of this member's worlds, every slot acting with its member's ``published`` weights
        (those of the other members of the host set; this member's own are the learner's); returns one piece
        ``(batch, episodes, versions, host)`` per member of :meth:`shared_members`, in that order. A weight
        version already installed this generation is not installed again (``updates.weight_installs``)."""
        state = self._in_generation(generation)
        worker = self.rollouts.worker
        t0 = time.perf_counter()
        before = dict(worker.traffic)
        for item in published:
            if item["member_id"] != self.member_id:
                worker.set_member_weights(int(item["member_id"]), item["weights"], int(item["version"]))
        state["round_traffic"] = (worker.traffic["installs"] - before["installs"],
                                  worker.traffic["bytes"] - before["bytes"])
        worker.policy_versions[self.member_id] = self.learner.updates
        versions = dict(worker.policy_versions)
        pieces = [(batch.copy(), rows, versions, self.member_id)
                  for batch, rows in worker.sample_shared(n_steps)]
        state["timing"]["sample"] += time.perf_counter() - t0
        return pieces

    def shared_learn(self, generation: int, wall_time_s: float, *pieces: Any) -> tuple[dict[str, Any], RoundProgress]:
        """Learn from this member's pieces of the worlds of every host whose set holds it (``pieces``: one per
        such host, by host, each ``(batch, episodes, versions, host)``); record the rows; return ``(published
        weights, progress)``. The update row carries this round's traffic: the weights this member's own
        worlds installed (``weight_installs``, ``weight_bytes``) and the bytes of the pieces it got from
        other hosts (``piece_bytes``)."""
        state = self._in_generation(generation)
        t0 = time.perf_counter()
        piece_bytes = sum(piece[0].nbytes for piece in pieces if piece[3] != self.member_id)
        installs, weight_bytes = state["round_traffic"]
        traffic = state["traffic"]
        traffic["installs"] += installs
        traffic["bytes"] += weight_bytes
        traffic["piece_bytes"] += piece_bytes
        batch = RolloutBatch.concat([piece[0] for piece in pieces])
        lag = max(self.learner.updates - int(piece[2][self.member_id]) for piece in pieces)
        stats = self.learner.update(batch)
        t1 = time.perf_counter()
        self.env_steps += batch.horizon * batch.batch_size
        wall = wall_time_s + time.perf_counter() - state["start"]
        rows = []
        interval = self.config.evolution.interval_episodes
        for piece in pieces:
            for row in piece[1]:
                rows.append(self._episode_row(row, generation, state["stage"], wall))
                if len(state["counted"]) < interval:
                    state["counted"].append((row["return"], row["own_success_rate"], row["discounted_return"]))
        if rows:
            self.writer.append("episodes", rows)
        update_row = self._update_row(stats, generation, state["stage"], wall)
        update_row.update(policy_lag=int(lag), weight_installs=int(installs), weight_bytes=int(weight_bytes),
                          piece_bytes=int(piece_bytes))
        self.writer.append("updates", [update_row])
        self.updates += 1
        state["timing"]["update"] += t1 - t0
        state["timing"]["write"] += time.perf_counter() - t1
        return self.publish(), RoundProgress(self.member_id, len(state["counted"]), policy_lag=int(lag),
                                             weight_installs=int(installs), weight_bytes=int(weight_bytes),
                                             piece_bytes=int(piece_bytes))

    def shared_end(self, generation: int, stopped: bool = False) -> MemberReport:
        """Close shared generation ``generation``: flush its rows; the report of :meth:`run_generation`."""
        retried = self._retried_report(generation) if self._generation is None else None
        if retried is not None:
            return retried
        state = self._in_generation(generation)
        t0 = time.perf_counter()
        self.writer.flush()
        self._generation = None
        first_episode, first_update, first_steps = state["first"]
        report = self._report(generation, state["stage_index"], state["counted"], first_episode, first_update,
                              first_steps, time.perf_counter() - state["start"], stopped, state["timing"],
                              state["traffic"])
        if not stopped:  # as run_generation: the trained state (and the report) written before the report returns
            self._save_trained(report)
        report.timings["write"] += time.perf_counter() - t0
        return report

    def shared_abort(self, generation: int) -> int | None:
        """Roll back to the last complete checkpoint (or the initial state) and remove this generation's
        rows, so the generation can run again as if it never started; returns the generation restored."""
        self._generation = None
        self.writer.discard()
        self._remove_own_rows(generation)
        checkpoint.trained_path(self.run_dir, generation, self.member_id).unlink(missing_ok=True)
        return self._roll_back()
