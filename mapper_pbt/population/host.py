"""Several population members in one process (``population.members_per_actor``, issue 26).

A :class:`MemberHost` holds k :class:`~mapper_pbt.population.member.Member` objects, each exactly the member
it would be alone in its own actor: its own learner, worlds, seeds, rows (``member-<id>`` writer), checkpoints
and fences. What the k members share is the process (one Python, one torch, one Ray worker: the resident
memory a member actor spends before its first weight), not their state. ``remote.py`` turns the host into
one Ray actor; the in-process :class:`~mapper_pbt.population.local.LocalHandle` runs it on one thread.

The coordinator and the drivers still address *members*: :class:`HostedMember` is a member handle over the
host's handle, so ``hosted.method.remote(*args)`` (and ``.options(num_returns=n)``) is
``host.call.remote(member_id, "method", *args)``. Selection, weight copies, checkpoints, resume, fences and
the shared rounds are the same calls on the same members, so the rows are those of one member per actor
(tested with members_per_actor 1 and 2, in process and on Ray). Futures passed as arguments stay top-level
arguments of ``call`` and are resolved by the host, as by a member actor.

Order. The host runs one call at a time, in the order the calls were submitted (an actor's queue): the k
members' generations of ``self`` and ``mixed`` run one after the other in the process, and a shared round
(every ``shared_sample`` submitted before any ``shared_learn``) cannot wait on itself. Stop requests go
through ``call_control`` (the ``control`` concurrency group / the handle's second thread).

No batched forward across members: one ``torch.func.vmap`` over the stacked weights of k members (what a
host could run per step in place of k forwards) measured 0.49-0.91 x the speed of the k forwards on this
project's 2-core EPYC (docs/experiments/population_scale/vmap_forward.py), so each member runs its own
forwards and updates, as in its own actor.

A killed host loses its k members at once: Ray restarts the actor, whose constructor builds the k members,
each reloading its newest state from its own files (``checkpoint.find_state``), and the calls that were queued
or running are retried on it, as for a member actor (tested: the values of a control run).

Imports neither ray nor anything of Ray's.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from ..config import Config
from .local import LocalHandle
from .member import Member, MemberError, member_seed

#: Member-handle methods a host answers itself (the process's, not one member's): pid, node, memory.
HOST_METHODS = frozenset({"pid", "node_id", "resident_bytes"})
#: Member methods sent through the host's control path (they reach a generation that is running).
CONTROL_METHODS = frozenset({"request_stop"})


def host_members(size: int, members_per_actor: int) -> list[list[int]]:
    """The member ids of each host: consecutive runs of ``members_per_actor`` (the last one shorter when it
    does not divide ``size``): ``host_members(5, 2) == [[0, 1], [2, 3], [4]]``."""
    if size < 1 or members_per_actor < 1:
        raise MemberError(f"hosts: size = {size}, members_per_actor = {members_per_actor}; expected both >= 1")
    return [list(range(start, min(start + members_per_actor, size))) for start in range(0, size, members_per_actor)]


MakeMember = Callable[[int, Config, str | Path, str, int], Member]


class MemberHost:
    """The members ``member_ids`` of one run in this process (module doc). ``make_member(member_id, config,
    run_dir, run_id, seed)`` builds each (default :class:`Member`), in id order, each with its own
    ``member_seed(run.seed, id)``, as one member per actor has it."""

    def __init__(self, member_ids: Iterable[int], config: Config, run_dir: str | Path, run_id: str,
                 make_member: MakeMember | None = None) -> None:
        make = make_member or Member
        ids = [int(i) for i in member_ids]
        if not ids or len(set(ids)) != len(ids):
            raise MemberError(f"host: member ids {ids}; expected one or more distinct ids")
        self.member_ids = tuple(ids)
        self.members: dict[int, Member] = {}
        for member_id in ids:
            self.members[member_id] = make(member_id, config, run_dir, run_id, member_seed(config.run.seed, member_id))

    def _member(self, member_id: int) -> Member:
        try:
            return self.members[int(member_id)]
        except KeyError:
            raise MemberError(f"host of members {list(self.member_ids)}: no member {member_id}") from None

    def call(self, member_id: int, method: str, *args: Any, **kwargs: Any) -> Any:
        """``method(*args, **kwargs)`` on member ``member_id`` (what :class:`HostedMember` sends)."""
        if method.startswith("_"):
            raise MemberError(f"host: method {method!r}; expected a public member method")
        return getattr(self._member(member_id), method)(*args, **kwargs)

    def call_control(self, member_id: int, method: str, *args: Any) -> Any:
        """As :meth:`call`, for :data:`CONTROL_METHODS` (beside a running call)."""
        if method not in CONTROL_METHODS:
            raise MemberError(f"host: {method!r} is not a control method; expected one of {sorted(CONTROL_METHODS)}")
        return getattr(self._member(member_id), method)(*args)

    def pid(self) -> int:
        return os.getpid()

    def resident_bytes(self) -> int:
        """The process's resident memory (all its members together)."""
        return self.members[self.member_ids[0]].resident_bytes()

    def close(self) -> None:
        """Flush every member's rows and release what it holds."""
        for member in self.members.values():
            member.close()


class _HostedMethod:
    def __init__(self, host: Any, member_id: int, name: str, num_returns: int = 1) -> None:
        self._host, self._member_id, self._name, self._num_returns = host, member_id, name, num_returns

    def options(self, num_returns: int = 1) -> _HostedMethod:
        """As an actor method's ``options(num_returns=n)``: ``remote`` returns n futures."""
        return _HostedMethod(self._host, self._member_id, self._name, num_returns)

    def remote(self, *args: Any, **kwargs: Any) -> Any:
        if self._name in HOST_METHODS:
            return getattr(self._host, self._name).remote(*args, **kwargs)
        target = self._host.call_control if self._name in CONTROL_METHODS else self._host.call
        if self._num_returns != 1:
            target = target.options(num_returns=self._num_returns)
        return target.remote(self._member_id, self._name, *args, **kwargs)


class HostedMember:
    """A member handle (``handle.method.remote(*args)`` -> a future) for member ``member_id`` of the host
    whose handle is ``host`` (a Ray actor handle or a ``LocalHandle`` over a :class:`MemberHost`)."""

    def __init__(self, host: Any, member_id: int) -> None:
        self.host = host
        self.member_id = int(member_id)

    def __getattr__(self, name: str) -> _HostedMethod:
        if name.startswith("_") or name in ("host", "member_id"):  # pickling, and before __init__ ran
            raise AttributeError(name)
        return _HostedMethod(self.host, self.member_id, name)

    def __repr__(self) -> str:
        return f"HostedMember({self.member_id} on {self.host!r})"


def hosted_handles(hosts: Iterable[tuple[Iterable[int], Any]]) -> dict[int, HostedMember]:
    """``{member_id: HostedMember}`` of every member of ``(member ids, host handle)`` pairs."""
    return {member_id: HostedMember(host, member_id) for ids, host in hosts for member_id in ids}


def local_population(config: Config, run_dir: str | Path, run_id: str) -> tuple[dict[int, Any], list[LocalHandle]]:
    """The population in this process, as ``launch`` lays it out on Ray: ``({member_id: handle}, the local
    handles to shut down)``; one ``LocalHandle`` (one thread) per member with ``members_per_actor`` 1, else
    one per :class:`MemberHost` and a :class:`HostedMember` per member."""
    pop = config.population
    if pop.members_per_actor == 1:
        handles = {i: LocalHandle(Member(i, config, run_dir, run_id, member_seed(config.run.seed, i)), f"member-{i}")
                   for i in range(pop.size)}
        return dict(handles), list(handles.values())
    layout = host_members(pop.size, pop.members_per_actor)
    hosts = [LocalHandle(MemberHost(ids, config, run_dir, run_id), f"host-{index}") for index, ids in enumerate(layout)]
    return hosted_handles(zip(layout, hosts, strict=True)), hosts


__all__ = ["CONTROL_METHODS", "HOST_METHODS", "HostedMember", "MemberHost", "hosted_handles", "host_members",
           "local_population"]
