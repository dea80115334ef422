"""The schedule of shared worlds (population/slots.py): who owns which slot, as pure functions."""

from collections import Counter

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mapper_pbt.population.slots import draws_members, episode_owners, fixed_owners, host_sets, hosts_of


def test_at_most_as_many_members_as_slots_keeps_slot_k_for_member_k_mod_n():
    assert not draws_members(4, 4) and draws_members(5, 4)
    assert fixed_owners(2, 4).tolist() == [0, 1, 0, 1]
    assert fixed_owners(4, 4).tolist() == [0, 1, 2, 3]


@settings(max_examples=60, deadline=None)
@given(size=st.integers(2, 70), agents=st.integers(1, 20), seed=st.integers(0, 2**40), stage=st.integers(0, 3))
def test_every_member_is_in_exactly_agents_host_sets_and_never_twice_in_one(size, agents, seed, stage):
    agents = min(agents, size)
    sets = host_sets(size, agents, seed, stage)
    assert len(sets) == size
    for host, members in enumerate(sets):
        assert members[0] == host  # a host's own member plays in its own worlds
        assert len(set(members)) == agents  # no member twice in one world
    counts = Counter(m for members in sets for m in members)
    assert set(counts.values()) == {agents} and sorted(counts) == list(range(size))
    feeds = hosts_of(sets)
    assert all(sets[h][i] == m for m, routes in feeds.items() for h, i in routes)
    assert all(len(routes) == agents for routes in feeds.values())


def test_the_ring_is_seeded_and_redrawn_per_stage_and_slots_per_episode():
    assert host_sets(16, 4, 7, 0) == host_sets(16, 4, 7, 0)
    assert host_sets(16, 4, 7, 0) != host_sets(16, 4, 7, 1) != host_sets(16, 4, 8, 0)
    members = (3, 9, 1, 12)
    deals = [tuple(episode_owners(members, 1234, e)) for e in range(40)]
    assert all(sorted(d) == sorted(members) for d in deals)
    assert deals[5] == tuple(episode_owners(members, 1234, 5))  # a function of (world seed, episode) alone
    assert len(set(deals)) > 10  # the order is redrawn per episode
    # Over many episodes each member takes each slot about equally often.
    slots = np.array([[d.index(m) for m in members] for d in deals])
    assert all(len(set(slots[:, j])) == 4 for j in range(4))
