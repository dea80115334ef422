"""Every seed derivation lives in mapper_pbt.seeds and gives the numbers the code it replaced gave (recorded
on main at 86169e7 from the functions then in member.py, remote.py, rollout.py, coordinator.py, evaluation.py,
world.py, lra_star.py and policy_io.py), so runs, checkpoints and evaluation suites stay reproducible."""

from __future__ import annotations

from mapper_pbt import seeds


def test_derived_seeds_are_those_of_the_code_they_replaced():
    member = seeds.member_seed(12345, 3)
    assert member == 675357438
    assert seeds.member_seeds(member) == (406816063, 2482115301)
    assert seeds.rollout_worker_seed(member, 1) == 4143970274
    assert seeds.rollout_seeds(member) == (406816063, 2482115301)
    assert seeds.coordinator_seeds(7) == (3257897437, 2670021180)
    assert seeds.evaluation_seed(0, "20x20-15-10", 4) == 140386626587779


def test_derived_generators_are_those_of_the_code_they_replaced():
    assert seeds.episode_rng(2**50 + 5, 3).integers(0, 2**63) == 6565425562101193970
    assert seeds.lra_star_rng(2**40 + 9, 2**50 + 5, 2).integers(0, 2**63) == 515860984325320447
    assert seeds.action_rng(2**64 + 11).integers(0, 2**63) == 1185850812994184743


def test_evaluation_seeds_carry_their_domain_bit_and_training_seeds_do_not():
    assert seeds.evaluation_seed(3, "s", 9) & seeds.EVAL_SEED_DOMAIN
    assert seeds.evaluation_seed(3, "s", 9) < 2 * seeds.EVAL_SEED_DOMAIN
    world_seed, _ = seeds.rollout_seeds(seeds.member_seeds(seeds.member_seed(2**62 + 7, 5))[1])
    assert world_seed < 2**32  # plus a world index: below the domain bit


def test_map_draws_are_pinned():
    """The per-episode map draw (issue 12) is part of every drawn-map run's reproducibility: pinned here."""
    assert seeds.episode_map(2**50 + 5, 3, 4) == (3, 49390166824519)
    assert seeds.episode_map(seeds.EVAL_SEED_DOMAIN + 7, 0, 2) == (1, 137693306018944)
    assert seeds.world_map_entry(2**50 + 5, 3) == 0 and seeds.world_map_entry(9, 1) == 0
    assert seeds.drawn_map_pool_rng("generate:rooms?seed=3").integers(0, 2**63) == 1967001766678839301


def test_map_seeds_keep_their_domain_bits():
    _, training = seeds.episode_map(2**32 + 17, 8, 3)
    assert training & seeds.MAP_SEED_DOMAIN and not training & seeds.EVAL_SEED_DOMAIN
    _, evaluation = seeds.episode_map(seeds.evaluation_seed(0, "s", 1), 8, 3)
    assert evaluation & seeds.MAP_SEED_DOMAIN and evaluation & seeds.EVAL_SEED_DOMAIN
