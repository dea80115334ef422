"""The one module that imports ray: it turns the plain Member, RolloutWorker and Coordinator into actors.

    connect(address)          None: an embedded local Ray on loopback; else (or RAY_ADDRESS) that cluster
    check_cluster(config)     a GPU asked of an embedded Ray that has none: an error before anything starts
    job = launch(config, run_dir, run_id)
        placement:   one placement group, a bundle per member (member_cpus + num_rollout_workers x worker_cpus
                     CPUs, member_gpus GPUs; strategy SPREAD), reserved before generation 0: while the cluster
                     cannot hold it, a line every 15 s says what is missing, for at most
                     population.placement_timeout_s (then ClusterError); so no generation runs without members
                     that have not started
        members:     population.size actors in their bundles, num_cpus = population.member_cpus, restarted up to
                     population.max_restarts times; a restarted member reloads its last complete checkpoint
                     in its constructor and the interrupted call is retried on it
                     (population.members_per_actor = k > 1: ceil(size / k) host actors instead, each holding k
                     members in one process, population/host.py; a bundle per host of k members' resources,
                     restarted and retried alike; the coordinator gets a HostedMember handle per member)
        rollouts:    population.num_rollout_workers actors per member (owned by the member, so they die
                     with it, in its bundle), num_cpus = population.worker_cpus
        coordinator: num_cpus = 0, pinned to the head node (resource node:__internal_head__)
    summary = job.step(should_stop)    one generation; polls should_stop() and forwards a stop request

Weights move without the driver: a member pushes its weights to its own rollout workers (one ``ray.put``,
then the ObjectRef to each worker), and the coordinator hands the ObjectRef of the winner's ``get_state``
to each replaced member's ``set_state``, so the state goes from one member's object store to the other's.

Members and the coordinator are threaded actors with two concurrency groups: the default one (one call at
a time, in order: training, selection, checkpoints) and ``control`` (``request_stop``), so a stop request
reaches a generation that is running.
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import ray
from ray.exceptions import (
    ActorDiedError,
    ActorUnschedulableError,
    GetTimeoutError,
    OutOfMemoryError,
    RayActorError,
    RayTaskError,
)
from ray.util.placement_group import placement_group, remove_placement_group
from ray.util.scheduling_strategies import PlacementGroupSchedulingStrategy

from ..config import Config, EnvConfig
from ..errors import MapperError
from ..seeds import rollout_worker_seed
from .coordinator import Coordinator
from .host import MemberHost, host_members, hosted_handles
from .member import Member, member_seed
from .rollout import RolloutError, RolloutWorker
from .seam import GenerationSummary

HEAD_RESOURCE = "node:__internal_head__"
_CONTROL = {"control": 1}


class ClusterError(MapperError, RuntimeError):
    """Ray cannot be reached or cannot host the population."""


class ActorDied(ClusterError):
    """An actor the run cannot do without (the coordinator) died; the message says which and why."""


def required_cpus(config: Config) -> float:
    """Logical CPUs the population reserves (the coordinator takes none)."""
    pop = config.population
    return pop.size * (pop.member_cpus + pop.num_rollout_workers * pop.worker_cpus)


def member_bundle(config: Config) -> dict[str, float]:
    """The resources one member holds for the whole run: its own, its rollout workers', its GPU share."""
    pop = config.population
    bundle = {"CPU": pop.member_cpus + pop.num_rollout_workers * pop.worker_cpus}
    if pop.member_gpus > 0:
        bundle["GPU"] = pop.member_gpus
    return bundle


def host_bundles(config: Config) -> list[dict[str, float]]:
    """The placement group's bundles: one per member, or one per host of ``population.members_per_actor``
    members (the members' resources added up)."""
    one = member_bundle(config)
    pop = config.population
    if pop.members_per_actor == 1:
        return [one] * pop.size
    return [{name: amount * len(ids) for name, amount in one.items()}
            for ids in host_members(pop.size, pop.members_per_actor)]


def check_cluster(config: Config) -> None:
    """Refuse what this cluster can never give: GPUs asked (population.member_gpus > 0) of a Ray that has
    none and cannot grow (the embedded local one). A cluster that may grow is waited for in :func:`launch`."""
    pop = config.population
    gpus = float(ray.cluster_resources().get("GPU", 0.0))
    if pop.member_gpus > 0 and gpus == 0 and _embedded:
        raise ClusterError(f"population.member_gpus = {pop.member_gpus:g}: this machine's Ray has no GPU "
                           "(ray.cluster_resources() has GPU = 0); expected member_gpus 0 on a CPU machine, or "
                           "--address of a cluster with GPUs")


_embedded = False


def connect(address: str | None = None, *, num_cpus: float | None = None) -> bool:
    """Connect to Ray; returns True when it started an embedded local instance (shut it down with
    :func:`disconnect`). ``address`` None and no ``RAY_ADDRESS``: ``ray.init`` on loopback with
    ``num_cpus`` logical CPUs (default: the machine's; they are scheduling tokens, so a population larger
    than the machine may oversubscribe it)."""
    global _embedded
    if ray.is_initialized():
        return False
    address = address or os.environ.get("RAY_ADDRESS") or None
    _embedded = address is None
    if address is not None and address.startswith(("http://", "https://")):
        raise ClusterError(f"address = {address!r}: that is a dashboard (job API) address; use it with "
                           "`ray job submit --address ...`, or give the cluster's GCS address host:port here")
    try:
        if address is not None:
            ray.init(address=address, logging_level="warning")
            return False
        cpus = max(os.cpu_count() or 1, math.ceil(num_cpus or 0))
        # address="local": always a new instance; a bare ray.init() would join any `ray start` cluster
        # already running on this machine (another user's, say).
        for attempt in (1, 2):  # Ray waits 30 s for its raylet; on an overloaded machine, once more
            try:
                ray.init(address="local", num_cpus=cpus, include_dashboard=False, _node_ip_address="127.0.0.1",
                         logging_level="warning")
                break
            except Exception as error:
                if attempt == 2 or "timed out during startup" not in str(error):
                    raise
                ray.shutdown()
    except ConnectionError as error:
        raise ClusterError(f"address = {address!r}: cannot connect to Ray ({error})") from None
    except Exception as error:  # the embedded instance did not come up (an overloaded machine): one line
        if address is not None or ray.is_initialized():
            raise
        reason = " ".join(str(error).split())[:300]
        raise ClusterError(f"cannot start an embedded local Ray ({type(error).__name__}: {reason})") from None
    return True


def map_unordered(function: Callable[[Any], Any], items: Any, limit: int | None = None):
    """Run ``function(item)`` as remote calls (Ray remote functions, 1 CPU each, one retry), at most ``limit``
    in flight (default: the cluster's CPUs); yield ``(item, result)`` as they finish, the result being the
    exception when the call or its worker failed."""
    from collections import deque

    from ray.exceptions import RayError

    remote_function = ray.remote(num_cpus=1, max_retries=1)(function)
    limit = limit or max(1, int(cluster_cpus() or 1))
    queue = deque(items)
    pending: dict[Any, Any] = {}
    while queue or pending:
        while queue and len(pending) < limit:
            item = queue.popleft()
            pending[remote_function.remote(item)] = item
        ready, _ = ray.wait(list(pending), num_returns=1)
        for ref in ready:
            item = pending.pop(ref)
            try:
                result = ray.get(ref)
            except RayError as error:
                result = error
            yield item, result


def disconnect() -> None:
    if ray.is_initialized():
        ray.shutdown()


def cluster_cpus() -> float:
    return float(ray.cluster_resources().get("CPU", 0.0))


class RayRuntime:
    """Waits on and resolves ObjectRefs for the :class:`~mapper_pbt.population.coordinator.Coordinator`.

    ``reviver(member_id) -> handle``: a fresh member actor for one whose actor is gone for good (:meth:`gone`:
    dead past its restarts, killed for good, or unschedulable because Ray lost its placement-group bundle, as
    when several nodes holding one group die at once); None: such a member stays left out."""

    def __init__(self, reviver: Callable[[int], Any] | None = None) -> None:
        self.reviver = reviver

    @staticmethod
    def gone(error: BaseException, handle: Any) -> bool:
        """The call on ``handle`` failed because that actor will never run again: the error names it (not an
        input's actor: a shared piece of a member that died), and Ray's actor table says DEAD (not RESTARTING)."""
        if not isinstance(error, ActorDiedError | ActorUnschedulableError):
            return False
        try:
            actor_id = handle._actor_id.hex()
        except AttributeError:  # not an actor handle (a host's member handle): not revived
            return False
        if getattr(error, "actor_id", None) not in (None, actor_id):
            return False
        try:
            state = ray._private.state.state.actor_table(actor_id).get("State")
        except Exception:  # the table cannot be read: do not guess
            return False
        return state == "DEAD"

    def revive(self, member_id: int) -> Any:
        if self.reviver is None:
            raise ClusterError(f"member {member_id}: its actor is gone and this runtime cannot start another")
        return self.reviver(member_id)

    def wait(self, refs: Any, timeout: float | None) -> set[Any]:
        refs = list(refs)
        if not refs:
            return set()
        ready, _ = ray.wait(refs, num_returns=len(refs), timeout=timeout)
        return set(ready)

    def get(self, ref: Any, timeout: float | None = None) -> Any:
        return ray.get(ref, timeout=timeout)

    def describe(self, error: BaseException) -> str:
        text = str(error).strip().splitlines()
        return f"{type(error).__name__}: {text[-1] if text else ''}"[:500]


class RemoteRollouts:
    """The rollout-source interface of :mod:`mapper_pbt.population.rollout` over RolloutWorker actors.

    A worker that died is restarted by Ray (its constructor builds stage-0 worlds with random weights),
    so before it samples again it is sent the current environment, weights and opponent snapshot."""

    needs_weights = True

    def __init__(self, handles: list[Any]) -> None:
        if not handles:
            raise RolloutError("rollout workers: none; expected population.num_rollout_workers >= 1")
        self.handles = list(handles)
        self.num_workers = len(handles)
        self._pending: dict[Any, int] = {}
        self._n_steps: dict[int, int] = {}
        self._env: EnvConfig | None = None
        self._weights: Any = None
        self._opponent: Any = None

    def _recover(self, index: int) -> None:
        handle = self.handles[index]
        if self._env is not None:
            handle.set_env.remote(self._env)
        if self._weights is not None:
            handle.set_weights.remote(self._weights)
        if self._opponent is not None:
            handle.set_opponent_weights.remote(self._opponent)

    def _get_sample(self, index: int, ref: Any, n_steps: int) -> Any:
        try:
            return ray.get(ref)
        except RayActorError:
            self._recover(index)  # calls queue until the restarted actor is up
            return ray.get(self.handles[index].sample.remote(n_steps))

    def sample_all(self, n_steps: int) -> list[Any]:
        refs = [handle.sample.remote(n_steps) for handle in self.handles]
        return [self._get_sample(index, ref, n_steps) for index, ref in enumerate(refs)]

    def submit(self, index: int, n_steps: int) -> None:
        self._pending[self.handles[index].sample.remote(n_steps)] = index
        self._n_steps[index] = n_steps

    def pending(self) -> int:
        return len(self._pending)

    def next_ready(self) -> tuple[int, Any, list[dict[str, Any]]]:
        if not self._pending:
            raise RolloutError("next_ready: nothing submitted; call submit(index, n_steps) first")
        ready, _ = ray.wait(list(self._pending), num_returns=1)
        index = self._pending.pop(ready[0])
        batch, episodes = self._get_sample(index, ready[0], self._n_steps[index])
        return index, batch, episodes

    def set_weights(self, weights: Mapping[str, np.ndarray], index: int | None = None) -> None:
        self._weights = ray.put(dict(weights))  # once; every worker reads the same object
        targets = self.handles if index is None else [self.handles[index]]
        for handle in targets:
            handle.set_weights.remote(self._weights)

    def set_opponent_weights(self, weights: Mapping[str, np.ndarray]) -> None:
        self._opponent = ray.put(dict(weights))
        for handle in self.handles:
            handle.set_opponent_weights.remote(self._opponent)

    def set_env(self, env_config: EnvConfig) -> None:
        self._env = env_config
        ray.get([handle.set_env.remote(env_config) for handle in self.handles])

    def state(self) -> list[dict[str, Any]]:
        return ray.get([handle.get_state.remote() for handle in self.handles])

    def load_state(self, states: list[Mapping[str, Any]]) -> None:
        if len(states) != self.num_workers:
            raise RolloutError(f"rollout state: {len(states)} worker states for {self.num_workers} workers")
        ray.get([handle.set_state.remote(state) for handle, state in zip(self.handles, states, strict=True)])

    def timings(self) -> dict[str, float]:
        total: dict[str, float] = {}
        for timing in ray.get([handle.get_timings.remote() for handle in self.handles]):
            for key, value in timing.items():
                total[key] = total.get(key, 0.0) + value
        return total

    def close(self) -> None:
        for handle in self.handles:
            ray.kill(handle)


def make_rollout_workers(config: Config, member_seed: int, stage_index: int = 0,
                         bundle_index: int | None = None) -> list[Any]:
    """``population.num_rollout_workers`` RolloutWorker actors for one member (created by the member,
    which owns them), in the member's bundle when it runs in the run's placement group. Calls to them are
    not retried by Ray: :class:`RemoteRollouts` resends the state a restarted worker lacks and asks again."""
    pop = config.population
    mixed = config.effective_mixed_share
    options: dict[str, Any] = {}
    group = ray.util.get_current_placement_group()
    if group is not None and bundle_index is not None:
        options["scheduling_strategy"] = PlacementGroupSchedulingStrategy(
            group, placement_group_bundle_index=bundle_index)
    actor = ray.remote(RolloutWorker).options(num_cpus=pop.worker_cpus, max_restarts=pop.max_restarts,
                                              max_task_retries=0, **options)
    return [actor.remote(config.stage_env(stage_index), pop.worlds_per_worker,
                         rollout_worker_seed(member_seed, index), config.model, config.a2c,
                         mixed_share=mixed, torch_threads=config.run.torch_threads)
            for index in range(pop.num_rollout_workers)]


class MemberActor(Member):
    """:class:`~mapper_pbt.population.member.Member` as a Ray actor, with its rollout-worker actors when
    ``population.num_rollout_workers`` > 0."""

    def __init__(self, member_id: int, config: Config, run_dir: str, run_id: str, seed: int) -> None:
        rollouts = None
        if config.population.num_rollout_workers > 0:
            rollouts = RemoteRollouts(make_rollout_workers(config, seed, bundle_index=member_id))
        super().__init__(member_id, config, run_dir, run_id, seed, rollouts=rollouts)

    @ray.method(concurrency_group="control")
    def request_stop(self) -> None:
        super().request_stop()

    def pid(self) -> int:
        return os.getpid()

    def node_id(self) -> str:
        return ray.get_runtime_context().get_node_id()


class CoordinatorActor(Coordinator):
    """:class:`~mapper_pbt.population.coordinator.Coordinator` as a Ray actor over member actor handles."""

    def __init__(self, config: Config, run_dir: str, run_id: str, seed: int, members: Mapping[int, Any],
                 hooks: Mapping[str, Callable[..., Any]] | None = None) -> None:
        # A member whose actor is gone for good is started again outside the placement group (whose bundle Ray
        # may have lost), owned by this actor; hosts of several members are not (population/host.py).
        reviver = ((lambda member_id: start_member(config, run_dir, run_id, member_id))
                   if config.population.members_per_actor == 1 else None)
        super().__init__(config, run_dir, run_id, seed, members=members, runtime=RayRuntime(reviver), hooks=hooks)

    @ray.method(concurrency_group="control")
    def request_stop(self) -> None:
        super().request_stop()

    def node_id(self) -> str:
        return ray.get_runtime_context().get_node_id()


class HostActor(MemberHost):
    """:class:`~mapper_pbt.population.host.MemberHost` as a Ray actor: ``population.members_per_actor``
    members in one process (no rollout-worker actors: refused at load with members_per_actor > 1)."""

    @ray.method(concurrency_group="control")
    def call_control(self, member_id: int, method: str, *args: Any) -> Any:
        return super().call_control(member_id, method, *args)

    def node_id(self) -> str:
        return ray.get_runtime_context().get_node_id()


_MemberRemote = ray.remote(concurrency_groups=_CONTROL)(MemberActor)
_HostRemote = ray.remote(concurrency_groups=_CONTROL)(HostActor)
_CoordinatorRemote = ray.remote(concurrency_groups=_CONTROL)(CoordinatorActor)


def start_member(config: Config, run_dir: str | Path, run_id: str, member_id: int, group: Any = None) -> Any:
    pop = config.population
    options: dict[str, Any] = {}
    if group is not None:
        options["scheduling_strategy"] = PlacementGroupSchedulingStrategy(group, placement_group_bundle_index=member_id)
    if pop.member_gpus > 0:
        options["num_gpus"] = pop.member_gpus
    return _MemberRemote.options(num_cpus=pop.member_cpus, max_restarts=pop.max_restarts,
                                 max_task_retries=pop.max_restarts, **options).remote(
        member_id, config, str(run_dir), run_id, member_seed(config.run.seed, member_id))


def start_host(config: Config, run_dir: str | Path, run_id: str, host_index: int, member_ids: list[int],
               group: Any = None) -> Any:
    """One host actor of ``member_ids`` (population/host.py) in bundle ``host_index``, reserving their
    CPUs and GPUs together; restarted and its calls retried as a member actor's."""
    pop = config.population
    options: dict[str, Any] = {}
    if group is not None:
        options["scheduling_strategy"] = PlacementGroupSchedulingStrategy(group,
                                                                          placement_group_bundle_index=host_index)
    if pop.member_gpus > 0:
        options["num_gpus"] = pop.member_gpus * len(member_ids)
    return _HostRemote.options(num_cpus=pop.member_cpus * len(member_ids), max_restarts=pop.max_restarts,
                               max_task_retries=pop.max_restarts, **options).remote(
        list(member_ids), config, str(run_dir), run_id)


def _missing(config: Config) -> str:
    """What the cluster lacks for the population, from its total and available resources now."""
    bundles = host_bundles(config)
    bundle = {name: max(b[name] for b in bundles) for name in bundles[0]}  # the largest actor's
    per = "member" if config.population.members_per_actor == 1 else "actor"
    total, free = ray.cluster_resources(), ray.available_resources()
    parts = []
    for name in bundle:
        needed = sum(b[name] for b in bundles)
        have = float(total.get(name, 0.0))
        parts.append(f"{name} {needed:g} needed, {have:g} in the cluster ({float(free.get(name, 0.0)):g} free)")
    largest = {name: max((float(n.get("Resources", {}).get(name, 0.0)) for n in ray.nodes() if n.get("Alive")),
                         default=0.0) for name in bundle}
    small = [f"{name} {amount:g} per {per} but the largest node has {largest[name]:g}"
             for name, amount in bundle.items() if amount > largest[name] + 1e-9]
    return "; ".join(parts + small)


def reserve(config: Config, timeout_s: float | None, poll_s: float = 15.0,
            say: Callable[[str], None] | None = None) -> Any:
    """A placement group holding every member's bundle (module doc), once the cluster can hold it; while it
    cannot, ``say`` a line of what is missing every ``poll_s``; ClusterError after ``timeout_s``."""
    say = say or (lambda text: print(text, file=sys.stderr, flush=True))
    size = config.population.size
    group = placement_group(host_bundles(config), strategy="SPREAD", name="")
    start = time.monotonic()
    while True:
        left = None if timeout_s is None else timeout_s - (time.monotonic() - start)
        wait = poll_s if left is None else max(0.0, min(poll_s, left))
        try:
            ray.get(group.ready(), timeout=wait)
            return group
        except GetTimeoutError:
            pass
        waited = time.monotonic() - start
        if left is not None and waited >= timeout_s:
            missing = _missing(config)
            remove_placement_group(group)
            raise ClusterError(f"population.size = {size}: the cluster could not hold the population within "
                               f"population.placement_timeout_s = {timeout_s:g} s ({missing}); expected a "
                               "cluster that grows to it, a smaller population, or a longer timeout")
        per_actor = config.population.members_per_actor
        hosting = f" ({per_actor} per actor)" if per_actor > 1 else ""
        say(f"waiting for the cluster to hold population {size} x {member_bundle(config)}{hosting} ({waited:.0f} s): "
            f"{_missing(config)}")


class RayJob:
    """The actors of one training run, as :func:`launch` made them (and their placement group)."""

    def __init__(self, coordinator: Any, members: dict[int, Any], group: Any = None,
                 hosts: list[Any] | None = None) -> None:
        self.coordinator = coordinator
        self.members = members  # {member id: handle}: a member actor, or a HostedMember on one of `hosts`
        self.group = group
        self.hosts = list(hosts or [])  # population.members_per_actor > 1: the host actors

    def step(self, should_stop: Callable[[], bool] = lambda: False, poll_s: float = 0.5) -> GenerationSummary:
        """Run one generation on the coordinator; a True ``should_stop()`` is forwarded as a stop request."""
        ref = self.coordinator.step.remote()
        asked = False
        while True:
            ready, _ = ray.wait([ref], timeout=poll_s)
            if ready:
                return self._result(ref)
            if not asked and should_stop():
                self.coordinator.request_stop.remote()
                asked = True

    @staticmethod
    def _result(ref: Any) -> GenerationSummary:
        # One line instead of Ray's 30-100: the project's own error as it was raised, or what died.
        try:
            return ray.get(ref)
        except RayTaskError as error:
            if isinstance(error.cause, MapperError):
                raise error.cause from None
            raise
        except (RayActorError, OutOfMemoryError) as error:  # OutOfMemoryError: Ray's memory monitor killed it
            lines = [line.strip() for line in str(error).splitlines() if line.strip()]
            reason = next((line for line in lines if "died" in line or "killed" in line), lines[0] if lines else "")
            raise ActorDied(f"the coordinator actor died ({type(error).__name__}: {reason[:300]})") from None

    def request_stop(self) -> None:
        ray.get(self.coordinator.request_stop.remote())

    def placement(self, timeout_s: float | None = None) -> dict[str, list[int]]:
        """``{node id: [member ids]}``: where the members run (their constructors done)."""
        ids = dict(zip(self.members, ray.get([m.node_id.remote() for m in self.members.values()],
                                             timeout=timeout_s), strict=True))
        nodes: dict[str, list[int]] = {}
        for member_id, node in sorted(ids.items()):
            nodes.setdefault(node, []).append(member_id)
        return nodes

    def close(self, timeout_s: float = 30.0) -> None:
        """Flush the coordinator and the members (their rows), then end the actors."""
        refs = [self.coordinator.close.remote()] + [m.close.remote() for m in self.members.values()]
        ray.wait(refs, num_returns=len(refs), timeout=timeout_s)
        actors = [self.coordinator, *(self.hosts or self.members.values())]
        for handle in actors:
            try:
                ray.kill(handle)
            except Exception:  # already gone
                pass
        if self.group is not None:
            try:
                remove_placement_group(self.group)
            except Exception:  # the cluster is gone
                pass


def launch(config: Config, run_dir: str | Path, run_id: str,
           hooks: Mapping[str, Callable[..., Any]] | None = None, say: Callable[[str], None] | None = None) -> RayJob:
    """Reserve the population's placement group (waiting for the cluster to hold it, see the module doc),
    then start the members in it and the coordinator on the head node."""
    group = reserve(config, config.population.placement_timeout_s, say=say)
    pop = config.population
    hosts: list[Any] = []
    try:
        if pop.members_per_actor == 1:
            members = {i: start_member(config, run_dir, run_id, i, group) for i in range(pop.size)}
        else:
            layout = host_members(pop.size, pop.members_per_actor)
            hosts = [start_host(config, run_dir, run_id, index, ids, group) for index, ids in enumerate(layout)]
            members = hosted_handles(zip(layout, hosts, strict=True))
        coordinator = _CoordinatorRemote.options(num_cpus=0, resources={HEAD_RESOURCE: 0.001},
                                                 max_restarts=0).remote(
            config, str(run_dir), run_id, config.run.seed, members, hooks)
    except BaseException:
        remove_placement_group(group)
        raise
    return RayJob(coordinator, members, group, hosts)
