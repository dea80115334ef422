"""Which member owns which agent slot of a shared world: the schedule of ``interaction: shared``.

Two schemes, chosen by the population size N against the agents per world A of the stage:

* N <= A (the paper's stage 1 population, exactly as before): every host's worlds hold every member, slot k
  of every world belonging to member k mod N (:func:`fixed_owners`).
* N > A (worlds that draw their members): the members stand on a ring, a seeded permutation of 0..N-1 per
  curriculum stage (``seeds.ring_rng(run.seed, stage)``). Host h's *set* is the window of A members starting
  at h on that ring (:func:`host_sets`); each world episode of host h deals its A slots to the members of that
  set, one slot each, in an order drawn per episode (``seeds.slot_rng(world seed, episode)``,
  :func:`episode_owners`).

What the drawn scheme guarantees (tests/population/test_slots.py, tests/population/test_shared_drawn.py): every
member is in exactly A hosts' sets and owns exactly one slot of every world of those hosts at every step, so each
member plays exactly A x W agent slots at every step (W: worlds per host), the same as with N = A, and the same
number of agent-steps over a generation; no member holds two slots of one world; a host needs the weights of A - 1
other members per round, so the weight traffic of a round is N x (A - 1) installs: linear in N. Members meet
the 2 (A - 1) ring neighbours of their windows within a stage, and a new ring at every stage; selection mixes the
population beyond that (the winner's weights go to every replaced member).

Pure numpy; imports neither torch nor ray.
"""

from __future__ import annotations

import numpy as np

from ..seeds import ring_rng, slot_rng


def draws_members(size: int, agents: int) -> bool:
    """True when a population of ``size`` has more members than a world of ``agents`` has slots."""
    return int(size) > int(agents)


def fixed_owners(size: int, agents: int) -> np.ndarray:
    """N <= A: the owner of each slot of every world, slot k -> member k mod N."""
    return np.arange(int(agents)) % int(size)


def ring(size: int, run_seed: int, stage_index: int) -> np.ndarray:
    """The members in ring order for one curriculum stage."""
    return ring_rng(run_seed, stage_index).permutation(int(size))


def host_sets(size: int, agents: int, run_seed: int, stage_index: int) -> list[tuple[int, ...]]:
    """Host h's set: the A members from h onwards on the stage's ring (h first). Every member is in exactly
    A sets, and no set holds a member twice (A <= N)."""
    order = ring(size, run_seed, stage_index)
    position = np.empty(size, dtype=np.int64)
    position[order] = np.arange(size)
    return [tuple(int(order[(position[h] + j) % size]) for j in range(int(agents))) for h in range(int(size))]


def hosts_of(sets: list[tuple[int, ...]]) -> dict[int, list[tuple[int, int]]]:
    """Member -> ``[(host, index in that host's set), ...]`` over every host whose set holds it, by host."""
    out: dict[int, list[tuple[int, int]]] = {}
    for host, members in enumerate(sets):
        for index, member_id in enumerate(members):
            out.setdefault(member_id, []).append((host, index))
    return out


def episode_owners(members: tuple[int, ...], world_seed: int, episode: int) -> np.ndarray:
    """The owner of each slot of one world episode: the host's set dealt in an order drawn for that episode."""
    return np.asarray(members, dtype=np.int64)[slot_rng(world_seed, episode).permutation(len(members))]


def routes(size: int, agents: int, run_seed: int, stage_index: int) -> tuple[dict, dict]:
    """Who sends what in a shared round: ``needs[h] = (members whose published weights host h is handed,
    members of its worlds in the order of its pieces)`` and ``feeds[m] = [(host, piece index), ...]``, the
    pieces member m learns from, by host. With size <= agents every host is handed every member's weights
    (its own included, as it always was) and holds every member; with more members than slots, host h is
    handed the A - 1 others of its set."""
    members = list(range(int(size)))
    if not draws_members(size, agents):
        return ({h: (members, members) for h in members},
                {m: [(h, m) for h in members] for m in members})
    sets = host_sets(size, agents, run_seed, stage_index)
    return {h: ([j for j in sets[h] if j != h], list(sets[h])) for h in members}, hosts_of(sets)
