"""One population member: an A2C learner, its rollouts, its result rows and its checkpoints.

A plain class; ``remote.py`` turns it into a Ray actor. Call sequence (the coordinator's, one generation)::

    member = Member(member_id, config, run_dir, run_id, seed)   # reloads its last complete checkpoint
    member.set_opponent_weights(other.get_weights())            # interaction: mixed only
    report = member.run_generation(generation, stage_index)     # train until K episodes: a seam.MemberReport
    # selection; for a replaced member: member.set_state(winner.get_state())
    member.save_checkpoint(generation)

Training loop of :meth:`Member.run_generation` (paper Algorithm 1, inner loop)::

    while episodes completed this generation < K:
        batch = one n-step rollout from every rollout worker (concatenated along the agents)
        learner.update(batch); push the new weights to the workers
        record finished episodes and the update

With ``asynchronous=True`` (``run.algorithm: a3c``) each worker's batch is applied the moment it arrives and
only that worker gets the fresh weights before it samples again (the A3C pattern, with batches instead
of gradients); the other workers keep sampling meanwhile.

R_i, the accumulated return, is the sum of the per-episode returns (mean over the member's agents) of the
first K episodes completed in the generation. Episodes finishing in the same rollout as the K-th are still
written to the ``episodes`` table (they happened) but do not count towards R_i, so every member is judged
on exactly K episodes.

A replaced member takes the winner's weights and Adam state together (``evolution.reset_optimizer``
gives it fresh Adam state instead); its own counters (episodes, updates, agent-steps) continue.

Rows are written with the member's own :class:`~mapper_pbt.results.tables.ResultWriter` (``writer_id``
``member-<id>``) and flushed when a generation ends, before :meth:`run_generation` returns. A generation
that is run again (the same actor retried after a restart) first removes this member's own files of that
generation, so a row is never written twice.

Restarts at any moment. A member knows which generation its state belongs to (``generation_state``). After
training generation g it writes ``checkpoint.trained_path(g)`` (before returning); :meth:`set_state`
records whose state it took (``checkpoint.replaced_path(g)``); :meth:`save_checkpoint` (g) turns the
trained file into the checkpoint. A restarted actor reloads the newest of its own files (a checkpoint or
trained state of a generation after the latest complete one is its progress in this run; a resume deletes
those first) and re-applies a recorded replacement from the winner's file, so it rejoins in the state the
uninterrupted run would have. The trained file holds the generation's report too: a retried call of the
generation it has just trained (the answer lost with the process) returns that report and trains nothing. It
refuses, with a :class:`MemberError` that the coordinator reports as "left out", to run any other generation
its state does not lead to (its rows there would be written twice), and to save a generation its state is not
that of. The ``shared`` rounds' methods are those of :class:`~mapper_pbt.population.shared_rounds.SharedRounds`.

Frozen (a member that did not answer within ``population.member_timeout_s``: a stopped process, a frozen
node): the coordinator leaves it out of that generation and writes ``checkpoint.fence_path(g)`` before it
selects, removing the rows the member had flushed. When the member wakes and ends generation g, it flushes,
sees the fence, removes its rows of g again (those written since), drops its trained state and rolls back to
its last checkpoint, so no row of it lands in a generation that moved on; a call of a fenced generation (a
retry) is refused, and the next generation starts from the rolled-back state, as for a member left out.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import threading
import time
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from ..config import Config
from ..errors import MapperError
from ..learning import checkpoint
from ..learning.learner import A2CLearner, RolloutBatch
from ..results.files import atomic_write, write_error
from ..results.run_dir import RunDir, RunDirLike
from ..results.storage import Location, StorageUnavailable, replace, set_retry_limit
from ..results.tables import ResultWriter, row_values, writer_has_rows
from ..seeds import member_seed, member_seeds  # noqa: F401 - member_seed: imported from here by callers
from .rollout import LocalRollouts, RolloutWorker
from .seam import MemberError, MemberReport
from .shared_rounds import SharedRounds

_PAGE_BYTES = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096


def concat_batches(batches: list[RolloutBatch]) -> RolloutBatch:
    """Several workers' batches as one batch (:meth:`RolloutBatch.concat`)."""
    return RolloutBatch.concat(batches)


class Member(SharedRounds):
    """One population member (module doc). ``rollouts``: a rollout source (``rollout.LocalRollouts``
    or ``remote.RemoteRollouts``); None builds an in-process worker sharing the learner's network, the
    only choice when ``population.num_rollout_workers`` is 0. ``asynchronous``: A3C-style updates (default:
    ``run.algorithm == 'a3c'``)."""

    def __init__(self, member_id: int, config: Config, run_dir: RunDirLike, run_id: str, seed: int, *,
                 rollouts: Any = None, asynchronous: bool | None = None) -> None:
        if member_id < 0:
            raise MemberError(f"member_id = {member_id!r}: expected an integer >= 0")
        torch.set_num_threads(config.run.torch_threads)
        set_retry_limit(config.run.storage_retry_s)  # this process's object-store outages (results.storage)
        self.member_id = int(member_id)
        self.config = config
        self.run_dir = RunDir.of(run_dir)
        self.run_id = run_id
        self.seed = int(seed)
        self.asynchronous = config.asynchronous if asynchronous is None else bool(asynchronous)
        learner_seed, rollout_seed = member_seeds(seed)
        image_shape = config.env.observation.image_shape
        # population.member_gpus > 0: the learner on the GPU Ray gave this actor (CUDA_VISIBLE_DEVICES).
        device = "cuda" if config.population.member_gpus > 0 else "cpu"
        try:
            reward = config.env.reward
            self.learner = A2CLearner(config.model, config.a2c, image_shape, seed=learner_seed, device=device,
                                      world_penalties=(reward.collision_static, reward.collision_agent,
                                                       reward.collision_dynamic))
        except MapperError as error:
            raise MemberError(f"member {member_id}: population.member_gpus = {config.population.member_gpus:g}: "
                              f"{error}") from None
        if self.learner.bf16_fallback:
            print(f"warning: member {member_id}: a2c.bf16 = true, but this CPU has no native bf16 (AMX or "
                  "AVX512-BF16): training in fp32 ('auto' takes bf16 only where it is native)",
                  file=sys.stderr, flush=True)
        self.stage_index = 0
        self.shared_interaction = config.effective_interaction == "shared"
        if rollouts is None:
            mixed = config.effective_mixed_share
            shared = (self.member_id, config.population.size) if self.shared_interaction else None
            # rollout_device 'learner' (or a CPU learner): inference shares the learner's network; 'cpu' with
            # a GPU learner: the worker keeps a CPU copy, refreshed after every update.
            # (shared: a member's own slots always act with the learner's network, on its device.)
            on_learner = config.population.rollout_device == "learner" or device == "cpu" or self.shared_interaction
            worker = RolloutWorker(config.stage_env(0), config.population.worlds_per_worker, rollout_seed,
                                   config.model, config.a2c, policy=self.learner.policy if on_learner else None,
                                   mixed_share=mixed, torch_threads=config.run.torch_threads, shared=shared,
                                   draw_seed=config.run.seed)
            rollouts = LocalRollouts(worker, shared=on_learner)
            if not on_learner:
                rollouts.set_weights(self.learner.get_weights())
        self.rollouts = rollouts
        self.writer = ResultWriter(self.run_dir, run_id, f"member-{self.member_id}")
        self.episodes = 0  # finished episodes over the run
        self.updates = 0  # A2C updates over the run
        self.env_steps = 0  # own agent-steps over the run
        self.restored_generation: int | None = None
        # (g, phase): the generation the state belongs to; phase 'trained' (after run_generation), 'selected'
        # (took a winner's state), 'saved' (checkpointed), 'incomplete' (a replacement could not be re-applied).
        self.generation_state: tuple[int, str] | None = None
        self._stop = threading.Event()
        self._submitted = False  # asynchronous mode: every worker has a rollout in flight
        self._generation: dict[str, Any] | None = None  # shared: the generation in progress
        self._trained_report: MemberReport | None = None  # the report saved with the trained state
        self._restore()
        # what a rollback before the first checkpoint returns to (after --init-from's weights): shared, fenced
        self._initial_state = self.checkpoint_state()

    # ------------------------------------------------------------------ checkpoints
    def _restore(self) -> None:
        found = checkpoint.find_state(self.run_dir, self.member_id)
        if found is None:
            self._load_initial_weights()
            return
        generation, phase, path = found
        state = checkpoint.load_state(path)
        self._load_checkpoint_state(state)
        self.restored_generation = generation
        self.generation_state = (generation, phase)
        if phase == "trained" and state.get("report"):
            self._trained_report = MemberReport(**json.loads(state["report"]))
        replaced = checkpoint.replaced_path(self.run_dir, generation, self.member_id)
        if phase == "trained" and replaced.is_file():
            self._replay_replacement(generation, replaced)

    def _replay_replacement(self, generation: int, marker: Location) -> None:
        # The lost process took the winner's state after training `generation`: the winner was not replaced,
        # so its own file of that generation holds that state.
        try:
            record = json.loads(marker.read_bytes())
            source = int(record["source_member_id"])
            for path in (checkpoint.trained_path(self.run_dir, generation, source),
                         checkpoint.member_path(self.run_dir, generation, source)):
                if path.is_file():
                    self.set_state(checkpoint.load_state(path), bool(record["reset_optimizer"]),
                                   record.get("hyperparameters"))
                    return
        except StorageUnavailable:  # the store away past the limit: the run stops (not "state incomplete")
            raise
        except (OSError, ValueError, KeyError, TypeError, MapperError):
            pass
        self.generation_state = (generation, "incomplete")

    def _load_checkpoint_state(self, state: Mapping[str, Any]) -> None:
        self.learner.load_state_dict(state["learner"])
        counters = state.get("counters", {})
        self.episodes = int(counters.get("episodes", 0))
        self.updates = int(counters.get("updates", 0))
        self.env_steps = int(counters.get("env_steps", 0))
        stage_index = int(state.get("stage_index", 0))
        if stage_index != self.stage_index:
            self._set_stage(stage_index)
        if state.get("rollouts"):
            try:
                self.rollouts.load_state(list(state["rollouts"]))
            except MapperError:
                pass  # a different number of rollout workers now: they start from their own seeds
        self._push_weights()

    def _load_initial_weights(self) -> None:
        # train --init-from: the network starts from these weights, Adam and the counters from scratch.
        path = checkpoint.initial_weights_path(self.run_dir)
        if path.is_file():
            self.learner.set_weights({name: np.asarray(value) for name, value in checkpoint.load_state(path).items()})
            self._push_weights()

    def checkpoint_state(self) -> dict[str, Any]:
        """Everything a restarted member needs: learner (weights + Adam), counters, stage, rollout RNGs."""
        return {"member_id": self.member_id, "learner": self.learner.state_dict(),
                "counters": {"episodes": self.episodes, "updates": self.updates, "env_steps": self.env_steps},
                "stage_index": self.stage_index, "rollouts": self.rollouts.state()}

    def save_checkpoint(self, generation: int) -> str:
        """Write this member's checkpoint of ``generation``; returns its path. Refuses (MemberError) unless
        the state is that of ``generation`` (module doc: a restarted member left out of this checkpoint)."""
        done, phase = self.generation_state or (-1, "none")
        if self._fenced(generation):
            phase = "fenced"
        if done != generation or phase in ("incomplete", "fenced"):
            what = {"incomplete": "its state after selection was lost",
                    "fenced": "the generation went on without it"}.get(phase, f"its state is that of generation {done}")
            raise MemberError(f"member {self.member_id}: cannot save the checkpoint of generation {generation}: "
                              f"{what} (restarted); left out of that checkpoint")
        target = checkpoint.member_path(self.run_dir, generation, self.member_id)
        trained = checkpoint.trained_path(self.run_dir, generation, self.member_id)
        if phase == "trained" and trained.is_file():
            try:  # the state is the trained one, already written and synced: a rename completes it
                replace(trained, target)
            except OSError as error:
                raise write_error(target, error) from None
        elif phase != "saved" or not target.is_file():
            checkpoint.save_member(self.run_dir, generation, self.member_id, self.checkpoint_state())
            trained.unlink(missing_ok=True)  # superseded; only a winner's trained state is read by others
        self.generation_state = (generation, "saved")
        return str(target)

    # ------------------------------------------------------------------ state for selection
    def get_weights(self) -> dict[str, np.ndarray]:
        """The network's weights (numpy), e.g. as another member's opponent snapshot."""
        return self.learner.get_weights()

    def get_state(self) -> dict[str, Any]:
        """Weights and optimiser state, as copied numpy arrays: an in-process receiver never aliases them, and
        Ray's object store moves numpy buffers without pickling (a third of the time of torch tensors)."""
        return {"learner": checkpoint.tensors_to_numpy(self.learner.state_dict()), "member_id": self.member_id}

    def set_state(self, state: Mapping[str, Any], reset_optimizer: bool | None = None,
                  hyperparameters: Mapping[str, float] | None = None) -> None:
        """Take another member's :meth:`get_state` (selection: the winner's weights, Adam state and
        hyperparameters); ``hyperparameters`` (``evolution.explore``): then these instead of the winner's."""
        if "learner" not in state:
            raise MemberError(f"member state: expected a mapping with 'learner', got keys {sorted(state)}")
        updates = self.learner.updates
        self.learner.load_state_dict(checkpoint.numpy_to_tensors(state["learner"]))
        self.learner.updates = updates
        reset = self.config.evolution.reset_optimizer if reset_optimizer is None else reset_optimizer
        if reset:
            self.learner.reset_optimizer()
        if hyperparameters is not None:
            self.learner.set_hyperparameters({k: float(v) for k, v in hyperparameters.items()})
        self._push_weights()
        if self.generation_state is not None and self.generation_state[1] in ("trained", "incomplete") \
                and "member_id" in state:
            generation = self.generation_state[0]
            record = {"source_member_id": int(state["member_id"]), "reset_optimizer": bool(reset)}
            if hyperparameters is not None:
                record["hyperparameters"] = {k: float(v) for k, v in hyperparameters.items()}
            text = json.dumps(record)
            atomic_write(checkpoint.replaced_path(self.run_dir, generation, self.member_id),
                         lambda handle: handle.write(text.encode()))
            self.generation_state = (generation, "selected")

    def set_opponent_weights(self, weights: Mapping[str, np.ndarray]) -> None:
        """The snapshot that drives the other agents of this member's worlds (``interaction: mixed``)."""
        self.rollouts.set_opponent_weights(weights)

    def _push_weights(self, index: int | None = None) -> None:
        if self.rollouts.needs_weights:
            self.rollouts.set_weights(self.learner.get_weights(), index)

    # ------------------------------------------------------------------ control
    def request_stop(self) -> None:
        """Ask a running :meth:`run_generation` to return early (after its current update). The request
        stays until :meth:`clear_stop`, so one that arrives just before a generation starts still counts."""
        self._stop.set()

    def clear_stop(self) -> None:
        self._stop.clear()

    def _set_stage(self, stage_index: int) -> None:
        if not 0 <= stage_index < len(self.config.curriculum):
            raise MemberError(f"stage_index = {stage_index!r}: expected 0..{len(self.config.curriculum) - 1}")
        if self.shared_interaction:  # the stage also picks the ring of worlds that draw their members
            self.rollouts.set_env(self.config.stage_env(stage_index), stage_index)
        else:
            self.rollouts.set_env(self.config.stage_env(stage_index))
        self.stage_index = stage_index

    def _check_can_run(self, generation: int) -> None:
        done = -1 if self.generation_state is None else self.generation_state[0]
        if done >= generation:
            raise MemberError(f"member {self.member_id}: asked to run generation {generation}, but its state is "
                              f"already that of generation {done}; left out of it so that no row is written twice")
        if done < generation - 1:
            # Generations it missed are fine (it was left out); rows of its own there are not: the process
            # that wrote them is gone with its state, and its counters would repeat their ids.
            stale = sorted({g for g in range(done + 1, generation) for table in ("episodes", "updates")
                            if writer_has_rows(self.run_dir, self.writer.writer_id, table, g)})
            if stale:
                raise MemberError(f"member {self.member_id}: restarted with the state of generation {done}, but "
                                  f"its rows of generation(s) {stale} come from the lost process; left out of "
                                  f"generation {generation} so that no row is written twice")

    def _fenced(self, generation: int) -> bool:
        return checkpoint.fence_path(self.run_dir, generation, self.member_id).is_file()

    def _check_fences(self, generation: int) -> None:
        # Frozen (module doc): a generation that went on without this member is not its state's any more.
        if self.generation_state is not None and self.generation_state[1] in ("trained", "selected", "incomplete") \
                and self._fenced(self.generation_state[0]):
            self._roll_back()
        if self._fenced(generation):
            raise MemberError(f"member {self.member_id}: generation {generation} went on without it (no answer "
                              "within population.member_timeout_s); left out of it")

    def _leave_fenced(self, generation: int) -> None:
        # Woken after the coordinator gave up on it: its rows of `generation` are not the run's.
        self.writer.discard()
        self._remove_own_rows(generation)
        checkpoint.trained_path(self.run_dir, generation, self.member_id).unlink(missing_ok=True)
        restored = self._roll_back()
        raise MemberError(f"member {self.member_id}: generation {generation} went on without it (no answer within "
                          f"population.member_timeout_s); its rows of it removed, its state back to generation "
                          f"{restored}")

    def _roll_back(self) -> int | None:
        """Back to the last complete checkpoint (or the initial state); returns the generation restored."""
        restored = checkpoint.find_checkpoint(self.run_dir, self.member_id)
        if restored is None:
            self._load_checkpoint_state(self._initial_state)
            self.generation_state = None
        else:
            self._load_checkpoint_state(checkpoint.load_member(self.run_dir, restored, self.member_id))
            self.generation_state = (restored, "saved")
        return restored

    def _remove_own_rows(self, generation: int) -> None:
        # This writer's rows of this generation: left by an attempt that died or was stopped.
        self.writer.remove_generation(generation, ("episodes", "updates"))

    # ------------------------------------------------------------------ training
    def run_generation(self, generation: int, stage_index: int, wall_time_s: float = 0.0) -> MemberReport:
        """Train until K = ``evolution.interval_episodes`` episodes have completed; write their rows.

        ``wall_time_s``: the run's wall time when the generation started (rows add the time since).
        Returns the generation's :class:`~mapper_pbt.population.seam.MemberReport` (R_i, the means over the K
        episodes, the counters, the timings, the hyperparameters it trained with)."""
        retried = self._retried_report(generation)
        if retried is not None:
            return retried
        self._check_fences(generation)
        self._check_can_run(generation)
        if stage_index != self.stage_index:
            self._set_stage(stage_index)
        self._remove_own_rows(generation)
        stage = self.config.curriculum[stage_index].name
        interval = self.config.evolution.interval_episodes
        n_steps = self.config.a2c.n_steps
        start = time.perf_counter()
        first_episode, first_update, first_steps = self.episodes, self.updates, self.env_steps
        counted: list[tuple[float, float, float]] = []  # (return, success, discounted return) of the first K
        timing = {"sample": 0.0, "update": 0.0, "write": 0.0}

        def now() -> float:
            return wall_time_s + time.perf_counter() - start

        if self.asynchronous and not self._submitted:
            # Every worker keeps one rollout in flight from now on, across generations.
            for index in range(self.rollouts.num_workers):
                self.rollouts.submit(index, n_steps)
            self._submitted = True
        while len(counted) < interval and not self._stop.is_set():
            t0 = time.perf_counter()
            if self.asynchronous:
                index, batch, episodes = self.rollouts.next_ready()
                results = [(batch, episodes)]
            else:
                index = None
                results = self.rollouts.sample_all(n_steps)
                batch = concat_batches([b for b, _ in results])
            t1 = time.perf_counter()
            stats = self.learner.update(batch)
            self._push_weights(index)
            if self.asynchronous:
                self.rollouts.submit(index, n_steps)
            t2 = time.perf_counter()
            self.env_steps += batch.horizon * batch.batch_size
            rows = []
            for _, episodes in results:
                for row in episodes:
                    rows.append(self._episode_row(row, generation, stage, now()))
                    if len(counted) < interval:
                        counted.append((row["return"], row["own_success_rate"], row["discounted_return"]))
            if rows:
                self.writer.append("episodes", rows)
            self.writer.append("updates", [self._update_row(stats, generation, stage, now())])
            self.updates += 1
            timing["sample"] += t1 - t0
            timing["update"] += t2 - t1
            timing["write"] += time.perf_counter() - t2
        t0 = time.perf_counter()
        self.writer.flush()
        if self._fenced(generation):  # after the flush: rows written before the fence are removed here
            self._leave_fenced(generation)
        report = self._report(generation, stage_index, counted, first_episode, first_update, first_steps,
                              time.perf_counter() - start, self._stop.is_set(), timing)
        if not report.stopped:  # a stopped generation is run again after a resume, never saved
            self._save_trained(report)
        report.timings["write"] += time.perf_counter() - t0
        return report

    def _save_trained(self, report: MemberReport) -> None:
        # The report goes into the trained file with the state: a process lost after this write and before its
        # answer reached the coordinator is retried, and the retry returns the same report (_retried_report).
        state = dict(self.checkpoint_state(), report=json.dumps(dataclasses.asdict(report)))
        checkpoint.save_state(checkpoint.trained_path(self.run_dir, report.generation, self.member_id), state)
        self.generation_state = (report.generation, "trained")
        self._trained_report = report

    def _retried_report(self, generation: int) -> MemberReport | None:
        """The report of ``generation`` if this member's state is its trained state, written with it (the call
        retried on a restarted process, or on this one): training it again would write its rows twice."""
        report = self._trained_report
        if report is None or report.generation != generation or self.generation_state != (generation, "trained") \
                or self._fenced(generation):
            return None
        return dataclasses.replace(report, restored_generation=self.restored_generation)

    def _report(self, generation: int, stage_index: int, counted: list[tuple[float, float, float]], first_episode: int,
                 first_update: int, first_steps: int, wall_s: float, stopped: bool,
                 timing: Mapping[str, float], traffic: Mapping[str, int] | None = None) -> MemberReport:
        returns = [r for r, _, _ in counted]
        return MemberReport(
            member_id=self.member_id, generation=generation, stage_index=stage_index,
            accumulated_return=float(np.sum(returns)) if returns else float("nan"),
            mean_return=float(np.mean(returns)) if returns else float("nan"),
            mean_success=float(np.mean([s for _, s, _ in counted])) if counted else float("nan"),
            accumulated_discounted_return=float(np.sum([d for _, _, d in counted])) if counted else float("nan"),
            episodes=self.episodes - first_episode, counted_episodes=len(counted),
            updates=self.updates - first_update, env_steps=self.env_steps - first_steps,
            wall_s=wall_s, stopped=stopped, restored_generation=self.restored_generation, timings=dict(timing),
            hyperparameters=dict(self.learner.hyperparameters),
            traffic=None if traffic is None else dict(traffic))

    def _episode_row(self, row: Mapping[str, Any], generation: int, stage: str, wall: float) -> dict[str, Any]:
        out = {key: value for key, value in row.items() if key not in ("world", "world_episode")}
        out.update(stage=stage, generation=generation, member_id=self.member_id, episode=self.episodes,
                   env_steps=self.env_steps, wall_time_s=wall)
        self.episodes += 1
        return out

    def _update_row(self, stats: Mapping[str, float], generation: int, stage: str, wall: float) -> dict[str, Any]:
        row: dict[str, Any] = row_values("updates", stats)  # the learner's statistics the table keeps
        row["samples"] = int(stats.get("samples", 0))
        row.update(generation=generation, member_id=self.member_id, update=self.updates, stage=stage,
                   env_steps=self.env_steps, wall_time_s=wall)
        return row

    def resident_bytes(self) -> int:
        """This process's resident memory (Linux ``/proc/self/statm``; 0 elsewhere), for bench population."""
        try:
            with open("/proc/self/statm") as handle:
                return int(handle.read().split()[1]) * _PAGE_BYTES
        except (OSError, ValueError, IndexError):
            return 0

    def close(self) -> None:
        """Flush pending rows and release the rollout workers."""
        self.writer.flush()
        close = getattr(self.rollouts, "close", None)
        if close is not None:
            close()
