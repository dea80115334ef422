"""Every seed derivation of the project, in one place: which stream follows from which seed.

    run.seed ──member_seed(run.seed, i)──> member i's seed
        member seed ──member_seeds──> (learner seed, rollout seed)
            rollout seed ──rollout_worker_seed(member seed, j)──> remote rollout worker j's seed
            a worker's seed ──rollout_seeds──> (first world seed, action-sampling seed); world b: + b
    coordinator seed ──coordinator_seeds──> (selection seed: Algorithm 1's m_i draws, opponent seed: mixed play)
    world seed, episode index ──episode_rng──> the episode's task, priority and obstacle-goal streams
    world seed ──goal_pool_rng──> which free cells make a large map's dynamic-obstacle goal pool
    world seed ──world_map_entry──> which world.map_pool entry a world keeps (map_draw per_world)
    world seed, episode index ──episode_map──> (pool entry, map seed) of an episode's map (map_draw
        per_episode; bit 45 set: MAP_SEED_DOMAIN, and bit 46 only where the world seed has it)
    map identity ──drawn_map_pool_rng──> which free cells make a drawn map's goal pool
    suite seed, setting, episode ──evaluation_seed──> an evaluation world seed (bit 46 set: EVAL_SEED_DOMAIN)
    controller seed, world seed, episode index ──lra_star_rng──> LRA*'s priority ties and side-steps
    a seed ──action_rng──> a policy's action sampling (PolicyController, shipped policies)
    coordinator seed, generation, member ──explore_rng──> evolution.explore's perturbation of a replaced member
    run.seed, stage ──ring_rng──> shared with size > agents: the ring of members whose windows are the hosts' sets
    world seed, episode index ──slot_rng──> which of its host's members takes which slot of a world's episode

Seeds are integers of any size; each derivation masks them to what its generator takes (63 bits for a
``SeedSequence`` entry, 48 bits of a world seed, 32 of a controller seed), exactly as the code it replaced, so
every derived number is bit-identical to the earlier versions (tests/world/test_golden_episodes.py). Evaluation
seeds carry bit 46, which no training world seed has (training world seeds are 32-bit draws plus a world
index, below 2**33), so no evaluation episode is a training episode. A generated map's seed is its world's
seed (``map_draw: per_world``) or an ``episode_map`` draw, which keeps the world seed's bit 46 and sets bit 45
(``MAP_SEED_DOMAIN``), so a training map seed never has bit 46 and an evaluation map seed always does: no
training layout is one an evaluation suite plays on (tests/world/test_map_source.py). This module imports numpy
only.
"""

from __future__ import annotations

import hashlib

import numpy as np

_U63 = 2**63 - 1
_WORLD_BITS = 0xFFFFFFFFFFFF  # a world seed's 48 bits that reach its episode streams
_CONTROLLER_BITS = 0xFFFFFFFF

#: Bit 46 of every evaluation world seed (module doc).
EVAL_SEED_DOMAIN = 1 << 46

#: Bit 45 of every map seed drawn per episode (module doc): apart from every world seed (below 2**33 in
#: training) that names a map drawn per world.
MAP_SEED_DOMAIN = 1 << 45

#: Mixed into an episode's map draw so that it is not the episode's own stream (``episode_rng``).
_MAP_SALT = 0x3A9D7A11

#: Mixed into the coordinator's root so that its streams differ from a member's of the same seed.
_COORDINATOR_SALT = 0x5E1EC7


def member_seed(run_seed: int, member_id: int) -> int:
    """Member ``member_id``'s seed, derived from ``run.seed`` (every draw of the member follows from it)."""
    return int(np.random.SeedSequence([int(run_seed) & _U63, int(member_id)]).generate_state(1)[0])


def member_seeds(seed: int) -> tuple[int, int]:
    """(learner seed, rollout seed) from a member's seed."""
    learner_seed, rollout_seed = np.random.SeedSequence(int(seed) & _U63).generate_state(2)
    return int(learner_seed), int(rollout_seed)


def rollout_worker_seed(member_seed: int, index: int) -> int:
    """The seed of a member's remote rollout worker ``index``."""
    return int(np.random.SeedSequence([member_seeds(member_seed)[1], index]).generate_state(1)[0])


def rollout_seeds(seed: int) -> tuple[int, int]:
    """(first world seed, action-sampling seed) of a rollout worker: 32-bit draws, so the world seeds
    ``first + b`` stay below the 48 bits a world uses."""
    world_seed, act_seed = np.random.SeedSequence(int(seed) & _U63).generate_state(2)
    return int(world_seed), int(act_seed)


def coordinator_seeds(seed: int) -> tuple[int, int]:
    """(selection seed, opponent seed) of the coordinator."""
    selection_seed, opponent_seed = np.random.SeedSequence([int(seed) & _U63, _COORDINATOR_SALT]).generate_state(2)
    return int(selection_seed), int(opponent_seed)


#: Mixed into the explore step's streams (``explore_rng``).
_EXPLORE_SALT = 0xE7B10E


def explore_rng(seed: int, generation: int, member_id: int) -> np.random.Generator:
    """The draws of ``evolution.explore`` for member ``member_id`` replaced in ``generation``: a function of
    the coordinator's seed and those two alone, so a resumed run perturbs exactly as the uninterrupted one and
    Algorithm 1's own draws are untouched."""
    return np.random.default_rng([int(seed) & _U63, _EXPLORE_SALT, int(generation), int(member_id)])


#: Mixed into the streams of worlds that draw their members (``ring_rng``, ``slot_rng``).
_DRAW_SALT = 0xD4A3


def ring_rng(run_seed: int, stage_index: int) -> np.random.Generator:
    """The order of the members on the ring of ``population.slots`` (shared, size > agents) in curriculum stage
    ``stage_index``: a function of ``run.seed`` and the stage alone, so the coordinator and every member derive
    the same hosts' sets without exchanging them."""
    return np.random.default_rng([int(run_seed) & _U63, _DRAW_SALT, int(stage_index)])


def slot_rng(world_seed: int, episode: int) -> np.random.Generator:
    """Which member of its host's set takes which slot in episode ``episode`` of a world: a function of the
    world's seed and the episode index, so a restored world gives its episode in progress the same owners."""
    return np.random.default_rng([int(world_seed) & _WORLD_BITS, int(episode), _DRAW_SALT])


def episode_rng(world_seed: int, episode: int) -> np.random.Generator:
    """The generator of one episode of one world: its task, its splitmix64 priority stream and every dynamic
    obstacle's goal stream are drawn from it, so the episode depends on (world seed, episode index) alone."""
    return np.random.default_rng([int(world_seed) & _WORLD_BITS, int(episode)])


def goal_pool_rng(world_seed: int) -> np.random.Generator:
    """Draws the dynamic obstacles' goal pool of a map larger than the pool (seeded by its first world)."""
    return np.random.default_rng(world_seed)


def world_map_entry(world_seed: int, entries: int) -> int:
    """Which of ``entries`` pool maps a world keeps for the run (``map_draw: per_world``); 0 for one entry."""
    if entries <= 1:
        return 0
    state = np.random.SeedSequence([int(world_seed) & _WORLD_BITS, _MAP_SALT]).generate_state(1, dtype=np.uint64)
    return int(state[0] % np.uint64(entries))


def episode_map(world_seed: int, episode: int, entries: int) -> tuple[int, int]:
    """(pool entry, map seed) of episode ``episode`` of a world (``map_draw: per_episode``). The map seed has
    45 bits of hash, bit 45 set (``MAP_SEED_DOMAIN``) and bit 46 copied from the world seed, so an
    evaluation world's maps stay in the evaluation domain and a training world's never enter it."""
    state = np.random.SeedSequence([int(world_seed) & _WORLD_BITS, int(episode), _MAP_SALT]).generate_state(
        2, dtype=np.uint64)
    entry = int(state[0] % np.uint64(max(entries, 1)))
    seed = (int(state[1]) & (MAP_SEED_DOMAIN - 1)) | MAP_SEED_DOMAIN | (int(world_seed) & EVAL_SEED_DOMAIN)
    return entry, seed


def drawn_map_pool_rng(identity: str) -> np.random.Generator:
    """Draws the goal pool of a map drawn per episode: seeded by the map's identity alone, so every world and
    episode that meets the map meets the same pool."""
    digest = hashlib.blake2b(identity.encode(), digest_size=8).digest()
    return np.random.default_rng(int.from_bytes(digest, "little"))


def evaluation_seed(base_seed: int, setting: str, episode: int) -> int:
    """The world seed of episode ``episode`` of ``setting``: a hash, so it depends on neither the order of
    the settings nor the methods; 46 bits of hash with bit 46 set (``EVAL_SEED_DOMAIN``; the world keeps 48)."""
    digest = hashlib.blake2b(f"{base_seed}/{setting}/{episode}".encode(), digest_size=8).digest()
    return (int.from_bytes(digest, "little") & (EVAL_SEED_DOMAIN - 1)) | EVAL_SEED_DOMAIN


def lra_star_rng(controller_seed: int, world_seed: int, episode: int) -> np.random.Generator:
    """LRA*'s generator for one episode of one world."""
    return np.random.default_rng([int(controller_seed) & _CONTROLLER_BITS, int(world_seed) & _WORLD_BITS,
                                  int(episode)])


def action_rng(seed: int) -> np.random.Generator:
    """A policy controller's action-sampling generator."""
    return np.random.default_rng(int(seed) & _U63)
