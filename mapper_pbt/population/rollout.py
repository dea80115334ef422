"""The runner of one population member: it owns worlds and samples n-step rollouts from them.

A :class:`RolloutWorker` steps a :class:`~mapper_pbt.world.BatchedWorld` of ``num_worlds`` worlds with an
inference :class:`~mapper_pbt.learning.learner.Policy`, one batched forward per step over all the agents it controls
in all its worlds (agents are the batch dimension; no per-agent Python loop)::

    worker = RolloutWorker(env_config, num_worlds, seed, model_cfg, a2c_cfg)
    worker.set_weights(learner.get_weights())      # or policy=learner.policy: share the network in-process
    loop:
        batch, episodes = worker.sample(a2c_cfg.n_steps)   # RolloutBatch [T, B], finished episodes
        learner.update(batch)
        worker.set_weights(learner.get_weights())

``interaction: mixed``: the last ``round(mixed_share * N)`` agents of every world (at most N - 1) are driven
by a frozen snapshot of another member's policy (:meth:`RolloutWorker.set_opponent_weights`; until one
arrives, by this worker's own policy). They take part in the world (they move, block and collide) but are
left out of the batch: ``B`` counts only the agents this member controls, so none of their samples can
reach this member's loss. Episode returns are then the mean over this member's own agents; success and
collision rates stay world-level (the team's), as the task is shared.

:class:`LocalRollouts` adapts an in-process worker to the rollout-source interface a
:class:`~mapper_pbt.population.member.Member` drives (``remote.RemoteRollouts`` is the Ray version)::

    sample_all(n_steps) -> [(batch, episodes), ...]      one rollout from every worker (synchronous A2C)
    submit(index, n_steps); next_ready() -> (index, batch, episodes)   asynchronous (A3C)
    set_weights(weights, index=None); set_opponent_weights(weights); set_env(env_config)
    state() -> list; load_state(list); timings() -> dict

Imports torch (through the learner's Policy), never ray.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from ..config import A2CConfig, EnvConfig, ModelConfig
from ..errors import MapperError
from ..learning.learner import Policy, RolloutBatch
from ..seeds import rollout_seeds
from ..world.batched import BatchedWorld
from ..world.views import EpisodeMetrics
from .slots import draws_members, episode_owners, fixed_owners, host_sets


class RolloutError(MapperError, ValueError):
    """A rollout worker was asked for something it cannot do (bad n_steps, mismatched shapes, state)."""


def opponent_count(num_agents: int, mixed_share: float) -> int:
    """Agents per world driven by another member's snapshot: round(share x N), leaving at least one own."""
    if mixed_share <= 0.0:
        return 0
    return max(0, min(num_agents - 1, int(round(mixed_share * num_agents))))


def _writable(weights: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    # Arrays from Ray's object store are read-only views, and torch.as_tensor warns on those (a copy of
    # ~0.5 MB per refresh costs nothing next to a rollout).
    return {name: value if getattr(value, "flags", None) is None or value.flags.writeable else np.array(value)
            for name, value in weights.items()}


@dataclass
class _Group:
    """The agent slots one policy drives, as flat indices into the [B*N] agent axis (world-major).

    ``member_id`` None: the slots of another member's frozen snapshot (``mixed``), stepped but not
    recorded. ``slots`` are the slot numbers within one world (the same in every world); with ``dealt``
    (shared worlds that draw their members, ``population/slots.py``) ``slots[b]`` is the member's one slot
    in world b's episode in progress, re-dealt when that world starts an episode, and ``index`` follows it."""

    member_id: int | None
    index: np.ndarray
    slots: np.ndarray
    dealt: bool = False

    @property
    def recorded(self) -> bool:
        return self.member_id is not None

    def slots_in(self, world: int) -> np.ndarray:
        """The group's slots in world ``world`` (its episode in progress)."""
        return self.slots[world:world + 1] if self.dealt else self.slots


class RolloutWorker:
    """Owns a BatchedWorld and inference policies; :meth:`sample` returns n-step batches.

    ``seed`` derives the worlds' seeds and the action-sampling generator. ``policy``: use this Policy
    (e.g. ``learner.policy``, which shares the learner's parameters) instead of building a private copy.
    ``mixed_share`` > 0 turns on mixed interaction (module doc). ``shared = (member_id, size)`` turns on
    shared interaction: with size <= agents, slot k of every world belongs to member ``k mod size``; with
    size > agents, this worker's worlds draw their members (``population/slots.py``: the host set of
    ``member_id`` on the ring of ``draw_seed`` and the stage ``stage_index``, one slot each per world
    episode). ``policy`` drives this worker's own member's slots and :meth:`set_member_weights` loads the
    others'; :meth:`sample_shared` returns one batch per member of :attr:`shared_members`.
    ``episodic``: every :meth:`sample` plays one whole episode in every world
    (``a2c.returns = 'monte_carlo'``, module doc).

    The arrays of the returned batch are this worker's buffers, allocated once per ``n_steps`` and
    overwritten by the next :meth:`sample`: consume (or copy) a batch before sampling again. Through Ray
    a batch is serialised on return, so remote callers always hold their own copy.
    """

    def __init__(self, env_config: EnvConfig, num_worlds: int, seed: int, model_cfg: ModelConfig,
                 a2c_cfg: A2CConfig, *, policy: Policy | None = None, mixed_share: float = 0.0,
                 torch_threads: int = 1, shared: tuple[int, int] | None = None,
                 episodic: bool | None = None, draw_seed: int = 0, stage_index: int = 0) -> None:
        if num_worlds < 1:
            raise RolloutError(f"num_worlds = {num_worlds!r}: expected an integer >= 1")
        if not 0.0 <= mixed_share < 1.0:
            raise RolloutError(f"mixed_share = {mixed_share!r}: expected 0 <= mixed_share < 1")
        if shared is not None:
            member_id, size = (int(v) for v in shared)
            if size < 1 or not 0 <= member_id < size:
                raise RolloutError(f"shared = {shared!r}: expected (member_id, size) with 0 <= member_id < size")
            if mixed_share > 0.0:
                raise RolloutError("shared and mixed_share > 0: expected one interaction")
            shared = (member_id, size)
        torch.set_num_threads(torch_threads)
        self.num_worlds = int(num_worlds)
        self.model_cfg = model_cfg
        self.a2c_cfg = a2c_cfg
        self.mixed_share = float(mixed_share)
        self.shared = shared
        self.draw_seed = int(draw_seed)
        self.stage_index = int(stage_index)
        #: shared: the members whose slots this worker's worlds hold, in the order of :meth:`sample_shared`'s
        #: batches (every member, or this host's set when the worlds draw their members).
        self.shared_members: tuple[int, ...] = ()
        #: weights of other members installed (a new version) and their bytes, over the worker's life.
        self.traffic = {"installs": 0, "bytes": 0}
        self.episodic = a2c_cfg.returns == "monte_carlo" if episodic is None else bool(episodic)
        # BatchedWorld seeds world b with seed + b; 32 bits keep every seed below its 48-bit mask.
        self.world_seed, act_seed = rollout_seeds(seed)
        self.rng = np.random.default_rng(act_seed)
        image_shape = env_config.observation.image_shape
        self.policy = policy if policy is not None else Policy(
            model_cfg, image_shape, channels_last=a2c_cfg.channels_last, bf16=a2c_cfg.bf16)
        self.opponent: Policy | None = None
        #: shared: the policy of every member (this worker's own member's is ``self.policy``) and the update
        #: count of the weights each holds (``policy_versions``), so a learner can tell how stale they were.
        self.policies: dict[int, Policy] = {}
        self.policy_versions: dict[int, int] = {}
        self.timings = {"inference": 0.0, "env": 0.0, "copy": 0.0}
        self.agent_steps = 0  # own agent slots stepped, over the worker's life
        self._buffers: dict[int | None, RolloutBatch] = {}  # a group's (member id's) buffer
        self._build(env_config, episode_index=None)

    # ------------------------------------------------------------------ set-up
    def _build(self, env_config: EnvConfig, episode_index: np.ndarray | None) -> None:
        if tuple(env_config.observation.image_shape) != tuple(self.policy.image_shape):
            raise RolloutError(f"env observation image_shape {env_config.observation.image_shape}: expected "
                               f"{self.policy.image_shape}, the policy's input")
        self.env_config = env_config
        self.world = BatchedWorld(env_config, num_worlds=self.num_worlds, seed=self.world_seed,
                                  auto_reset=not self.episodic, discount=self.a2c_cfg.gamma)
        if episode_index is not None:
            # Continue the episode counters, so a rebuilt world never replays an episode it already ran.
            self.world.episode_index[:] = episode_index
        agents = self.world.num_agents
        self.dealt = False
        if self.shared is not None:
            member_id, size = self.shared
            if draws_members(size, agents):
                # One slot per member of the host set in every world; which one is dealt per episode (_deal).
                self.dealt = True
                self.shared_members = host_sets(size, agents, self.draw_seed, self.stage_index)[member_id]
                self.groups = [_Group(m, np.arange(self.num_worlds, dtype=np.int64) * agents,
                                      np.zeros(self.num_worlds, dtype=np.int64), dealt=True)
                               for m in self.shared_members]
                own_slots = np.zeros(1, dtype=np.int64)  # one slot per world, wherever it was dealt
                keep = set(self.shared_members)
                self.policies = {m: p for m, p in self.policies.items() if m in keep}
                self.policy_versions = {m: v for m, v in self.policy_versions.items() if m in keep}
            else:
                owner = fixed_owners(size, agents)
                self.shared_members = tuple(range(size))
                self.groups = [self._group(m, np.flatnonzero(owner == m)) for m in range(size)]
                own_slots = self.groups[member_id].slots
        else:
            others = opponent_count(agents, self.mixed_share)
            own_slots = np.arange(agents - others)
            self.groups = [self._group(0, own_slots)]
            if others:
                self.groups.append(self._group(None, np.arange(agents - others, agents)))
        own = np.zeros((self.num_worlds, agents), dtype=bool)
        own[:, own_slots] = True
        self.own_mask = own.reshape(-1)
        self.own_index = np.flatnonzero(self.own_mask)
        self.other_index = np.flatnonzero(~self.own_mask)
        self.own_per_world = int(own_slots.size)
        self.batch_size = int(self.own_index.size)
        self._actions = np.zeros(self.num_worlds * agents, dtype=np.int64)
        self._buffers.clear()
        self._started = False

    def _group(self, member_id: int | None, slots: np.ndarray) -> _Group:
        agents = self.world.num_agents
        index = (np.arange(self.num_worlds)[:, None] * agents + slots[None, :]).reshape(-1)
        return _Group(member_id, index.astype(np.int64), slots.astype(np.int64))

    def set_env(self, env_config: EnvConfig, stage_index: int | None = None) -> None:
        """Switch to another environment (a curriculum stage ``stage_index``, which also picks the ring of
        worlds that draw their members): new worlds, episode counters continue."""
        if stage_index is not None:
            self.stage_index = int(stage_index)
        self._build(env_config, episode_index=self.world.episode_index.copy())

    def _deal(self, worlds: Any = None) -> None:
        """Worlds that draw their members: give the members of the host set their slots of the episode each
        of ``worlds`` (default: all) is starting (``slots.episode_owners``)."""
        if not self.dealt:
            return
        agents = self.world.num_agents
        position = {m: j for j, m in enumerate(self.shared_members)}
        for b in range(self.num_worlds) if worlds is None else worlds:
            owners = episode_owners(self.shared_members, self.world.seeds[b], int(self.world.episode_index[b]))
            for slot, member_id in enumerate(owners.tolist()):
                group = self.groups[position[member_id]]
                group.slots[b] = slot
                group.index[b] = b * agents + slot

    def set_weights(self, weights: Mapping[str, np.ndarray]) -> None:
        """Load the member's latest weights into the inference policy."""
        self.policy.set_weights(_writable(weights))

    def set_opponent_weights(self, weights: Mapping[str, np.ndarray]) -> None:
        """Load the frozen snapshot that drives the other agents (``interaction: mixed``)."""
        if self.opponent is None:
            self.opponent = self._new_policy()
        self.opponent.set_weights(_writable(weights))

    def set_member_weights(self, member_id: int, weights: Mapping[str, np.ndarray], version: int = -1) -> None:
        """``interaction: shared``: load member ``member_id``'s current weights (after its update number
        ``version``) for its slots. This worker's own member shares the learner's network: skipped."""
        if self.shared is None:
            raise RolloutError("set_member_weights: this worker is not shared (interaction 'shared')")
        if not 0 <= member_id < self.shared[1]:
            raise RolloutError(f"member_id = {member_id}: expected 0..{self.shared[1] - 1}")
        if member_id not in self.shared_members:
            raise RolloutError(f"member_id = {member_id}: not in this host's set {list(self.shared_members)} "
                               "(its worlds hold no slot of it)")
        if member_id != self.shared[0]:
            if member_id not in self.policies:
                self.policies[member_id] = self._new_policy()
            if self.policy_versions.get(member_id) != int(version) or int(version) < 0:
                # A version already installed in this generation is these very weights (forget_versions).
                self.policies[member_id].set_weights(_writable(weights))
                self.traffic["installs"] += 1
                self.traffic["bytes"] += int(sum(getattr(v, "nbytes", 0) for v in weights.values()))
        self.policy_versions[member_id] = int(version)

    def forget_versions(self) -> None:
        """Shared: the other members' installed versions are not to be trusted any more (a new generation:
        a selection copy gives a member other weights under the same update count)."""
        own = self.shared[0] if self.shared is not None else None
        self.policy_versions = {m: v for m, v in self.policy_versions.items() if m == own}

    def _new_policy(self) -> Policy:
        return Policy(self.model_cfg, self.policy.image_shape, channels_last=self.a2c_cfg.channels_last,
                      bf16=self.a2c_cfg.bf16)

    def _driver(self, group: _Group) -> Policy:
        if group.member_id is None:  # mixed: the snapshot, or this worker's own policy until one arrives
            return self.opponent if self.opponent is not None else self.policy
        if self.shared is None or group.member_id == self.shared[0]:
            return self.policy
        policy = self.policies.get(group.member_id)
        if policy is None:
            raise RolloutError(f"member {group.member_id}: no weights yet; call set_member_weights first")
        return policy

    # ------------------------------------------------------------------ sampling
    def _buffer(self, key: int | None, length: int, size: int) -> RolloutBatch:
        """The group's reusable buffer, at least ``length`` steps long: one per group, grown when a longer
        episode comes (whole episodes on maps drawn per episode differ in length every time; a buffer per
        length kept them all, gigabytes per member after an hour). A rollout returns the steps it took."""
        batch = self._buffers.get(key)
        if batch is None or batch.horizon < length or batch.batch_size != size:
            batch = RolloutBatch.zeros(length, size, self.policy.image_shape, self.world.vectors.shape[1])
            self._buffers[key] = batch
        return batch

    def sample(self, n_steps: int | None) -> tuple[RolloutBatch, list[dict[str, Any]]]:
        """Step every world ``n_steps`` times (None, or an episodic worker: one whole episode of every
        world); return the batch of this member's agents and the metrics of the episodes that finished
        meanwhile (dicts, see :meth:`episode_row`). Worlds reset themselves when an episode ends; the
        first call resets them all."""
        if self.shared is not None:
            raise RolloutError("sample: a shared worker samples every member's batch; call sample_shared")
        return self._rollout(n_steps)[0]

    def sample_shared(self, n_steps: int | None) -> list[tuple[RolloutBatch, list[dict[str, Any]]]]:
        """``interaction: shared``: step the worlds as :meth:`sample` does, every member's slots acting
        with that member's policy; return ``(batch, episodes)`` per member, in member order. Episode rows
        carry the return of that member's own slots and the policy version its slots acted with."""
        if self.shared is None:
            raise RolloutError("sample_shared: this worker is not shared (interaction 'shared')")
        return self._rollout(n_steps)

    def _rollout(self, n_steps: int | None) -> list[tuple[RolloutBatch, list[dict[str, Any]]]]:
        episodic = self.episodic or n_steps is None
        if not episodic and (not isinstance(n_steps, int | np.integer) or n_steps < 1):
            raise RolloutError(f"n_steps = {n_steps!r}: expected an integer >= 1")
        world = self.world
        if episodic:
            # One whole episode in every world: all start together; a world that ended waits (its slots
            # inactive) until the slowest ends. The worker built its worlds without auto-reset.
            world.reset()
            self._deal()
            self._started = True
            length = int(world.time_limit.max())
        else:
            length = int(n_steps)
            if not self._started:
                world.reset()
                self._deal()
                self._started = True
        recorded = [g for g in self.groups if g.recorded]
        batches = [self._buffer(g.member_id, length, g.index.size) for g in recorded]
        finished: list[list[dict[str, Any]]] = [[] for _ in recorded]
        ended = np.zeros(self.num_worlds, dtype=bool)
        agents = world.num_agents
        clock = time.perf_counter
        inference = env = copy = 0.0
        steps = 0
        buffer_of = [batches[recorded.index(g)] if g.recorded else None for g in self.groups]
        actions = self._actions
        for t in range(length):
            for group, batch in zip(self.groups, buffer_of, strict=True):
                t0 = clock()
                if batch is not None:
                    images, vectors = batch.images[t], batch.vectors[t]
                    np.take(world.images, group.index, axis=0, out=images)
                    np.take(world.vectors, group.index, axis=0, out=vectors)
                else:
                    images, vectors = world.images[group.index], world.vectors[group.index]
                t1 = clock()
                # Agents resting on their goal get no forward: the world ignores their action and the loss
                # their sample (the same draws are taken, so the acting agents' actions do not change).
                acting = None if self.a2c_cfg.infer_resting else ~world.agent_done.reshape(-1)[group.index]
                group_actions, _ = self._driver(group).act(images, vectors, self.rng, rows=acting)
                if batch is not None:
                    batch.actions[t] = group_actions
                actions[group.index] = group_actions
                copy += t1 - t0
                inference += clock() - t1
            t2 = clock()
            result = world.step(actions)
            t3 = clock()
            metrics = world.pop_finished()
            if episodic:
                waiting = np.repeat(ended, agents)  # worlds whose episode ended before this step
            for group, batch in zip(recorded, batches, strict=True):
                np.take(result.reward, group.index, out=batch.rewards[t])
                np.take(result.done, group.index, out=batch.dones[t])
                # acted = not done before this step: agents resting on their goal take no part in the loss.
                np.take(result.acted, group.index, out=batch.active[t])
                np.take(result.collision, group.index, out=batch.collisions[t])
                if episodic:
                    idle = waiting[group.index]
                    batch.active[t][idle] = False
                    batch.rewards[t][idle] = 0.0
                    batch.collisions[t][idle] = 0
            for m in metrics:
                if episodic and ended[m.world]:
                    continue  # a waiting world reports its ended episode again; counted once
                for rows, group in zip(finished, recorded, strict=True):
                    rows.append(self.episode_row(m, group))
                if episodic:
                    ended[m.world] = True
            if self.dealt and metrics and not episodic:
                self._deal([m.world for m in metrics])  # auto-reset worlds started their next episode
            t4 = clock()
            copy += t4 - t3
            env += t3 - t2
            steps += 1
            if episodic and ended.all():
                break
        t0 = clock()
        out = []
        for group, batch, rows in zip(recorded, batches, finished, strict=True):
            if episodic:
                batch.bootstrap_images[:] = 0.0
                batch.bootstrap_vectors[:] = 0.0
                batch.bootstrap_active[:] = False  # the episode is over: Monte-Carlo returns, no bootstrap
                if steps < batch.horizon:
                    batch = batch.truncated(steps)
            else:
                np.take(world.images, group.index, axis=0, out=batch.bootstrap_images)
                np.take(world.vectors, group.index, axis=0, out=batch.bootstrap_vectors)
                # The agents that will act in the next step: not resting on their goal (a freshly reset
                # world's agents all act; the done flag of the step before already stops the return).
                np.take(~world.agent_done.reshape(-1), group.index, out=batch.bootstrap_active)
                if steps < batch.horizon:  # a buffer grown by a whole episode before
                    batch = batch.truncated(steps)
            out.append((batch, rows))
        self.timings["copy"] += copy + clock() - t0
        self.timings["inference"] += inference
        self.timings["env"] += env
        self.agent_steps += steps * self.batch_size
        return out

    def episode_row(self, metrics: EpisodeMetrics, group: _Group | None = None) -> dict[str, Any]:
        """One finished episode as a dict named like the ``episodes`` table (member, generation and
        counters are the member's to add). ``return`` is the mean over the group's (by default this
        member's own) agents; success and collisions are the world's."""
        slots = group.slots_in(metrics.world) if group is not None else np.arange(self.own_per_world)
        own = metrics.returns[slots]
        extra = metrics.extra_time_ratio
        return {
            "world": int(metrics.world), "world_episode": int(metrics.episode),
            "return": float(np.mean(own)), "success_rate": float(metrics.success_rate),
            "discounted_return": float("nan") if metrics.discounted_returns is None
            else float(np.mean(metrics.discounted_returns[slots])),
            "all_success": bool(metrics.all_success), "collision_rate": float(metrics.collision_rate),
            "steps": int(metrics.steps), "reached_goal": int(metrics.reached),
            "collisions_static": int(metrics.collisions_static),
            "collisions_agent": int(metrics.collisions_agent),
            "collisions_dynamic": int(metrics.collisions_dynamic),
            "makespan": int(metrics.makespan) if metrics.all_success else None,
            "extra_time_ratio": None if extra is None or math.isnan(extra) else float(extra),
            "num_agents": int(metrics.num_agents), "num_dynamic": int(self.world.num_dynamic),
            "map": self.world.episode_map_name(metrics), "own_success_rate": float(np.mean(metrics.done[slots])),
            "dynamic_stuck": int(metrics.dynamic_stuck),
        }

    # ------------------------------------------------------------------ state
    def get_state(self) -> dict[str, Any]:
        """What a checkpoint needs to continue exactly: the sampling RNG, the worlds' episode counters, the
        agent-step count and the worlds themselves (``world``: the episodes in progress, see
        ``BatchedWorld.get_state``), so a restored worker plays the steps the uninterrupted one plays."""
        return {"rng": self.rng.bit_generator.state, "episode_index": self.world.episode_index.tolist(),
                "agent_steps": int(self.agent_steps), "world": self.world.get_state(),
                "started": bool(self._started)}

    def set_state(self, state: Mapping[str, Any]) -> None:
        try:
            bit_generator = getattr(np.random, state["rng"]["bit_generator"])()
            bit_generator.state = dict(state["rng"])
            episode_index = np.asarray(state["episode_index"], dtype=np.int64)
        except (AttributeError, KeyError, TypeError, ValueError) as error:
            raise RolloutError(f"rollout worker state: cannot restore ({error})") from None
        if episode_index.shape != (self.num_worlds,):
            raise RolloutError(f"rollout worker state: episode_index has shape {episode_index.shape}, "
                               f"expected ({self.num_worlds},)")
        self.rng = np.random.Generator(bit_generator)
        self.world.episode_index[:] = episode_index
        self.agent_steps = int(state.get("agent_steps", 0))
        self._started = False  # without the worlds: the next sample starts fresh episodes at these counters
        world = state.get("world")
        if world is not None and bool(state.get("started", True)):
            try:
                self.world.set_state(world)
                self._deal()
                self._started = True
            except ValueError:  # another world configuration now (a resume with other settings)
                self.world.episode_index[:] = episode_index

    def get_timings(self) -> dict[str, float]:
        return dict(self.timings)




class LocalRollouts:
    """The rollout-source interface (module doc) over one in-process :class:`RolloutWorker`.

    With ``shared=True`` the worker's policy is the learner's own network, so :meth:`set_weights` has
    nothing to copy. The asynchronous calls degenerate to synchronous ones: :meth:`next_ready` samples
    the oldest submitted request on the spot.
    """

    def __init__(self, worker: RolloutWorker, shared: bool = True) -> None:
        self.worker = worker
        self.shared = shared
        self.needs_weights = not shared  # a shared policy is the learner's network: nothing to push
        self.num_workers = 1
        self._pending: deque[tuple[int, int]] = deque()

    @property
    def batch_size(self) -> int:
        return self.worker.batch_size

    def sample_all(self, n_steps: int) -> list[tuple[RolloutBatch, list[dict[str, Any]]]]:
        return [self.worker.sample(n_steps)]

    def submit(self, index: int, n_steps: int) -> None:
        self._pending.append((index, n_steps))

    def pending(self) -> int:
        return len(self._pending)

    def next_ready(self) -> tuple[int, RolloutBatch, list[dict[str, Any]]]:
        if not self._pending:
            raise RolloutError("next_ready: nothing submitted; call submit(index, n_steps) first")
        index, n_steps = self._pending.popleft()
        batch, episodes = self.worker.sample(n_steps)
        return index, batch, episodes

    def set_weights(self, weights: Mapping[str, np.ndarray] | None, index: int | None = None) -> None:
        if not self.shared and weights is not None:
            self.worker.set_weights(weights)

    def set_opponent_weights(self, weights: Mapping[str, np.ndarray]) -> None:
        self.worker.set_opponent_weights(weights)

    def set_env(self, env_config: EnvConfig, stage_index: int | None = None) -> None:
        self.worker.set_env(env_config, stage_index)

    def state(self) -> list[dict[str, Any]]:
        return [self.worker.get_state()]

    def load_state(self, states: list[Mapping[str, Any]]) -> None:
        if len(states) != 1:
            raise RolloutError(f"rollout state: {len(states)} worker states for 1 in-process worker")
        self.worker.set_state(states[0])
        self._pending.clear()

    def timings(self) -> dict[str, float]:
        return self.worker.get_timings()

    def close(self) -> None:
        self._pending.clear()
