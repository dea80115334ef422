"""Golden seeds: seeded episodes pinned bit for bit, so a refactor of the world step cannot change behaviour.

Each scenario plays seeded episodes on small maps with dynamic obstacles and hashes, step by step, everything
the world shows through its public interface: the observation images and vectors, the step results (reward,
reached, done, acted, collision kind, moved, episode over), every world's state as ``frame_state`` gives it
(agent and obstacle positions, goals, done and visible flags, reference paths, waypoints, the step) and every
finished episode's metrics (returns, collisions, replans, goal draws, stuck obstacles). The digests were
recorded on main at 86169e7, before the world step was re-cut; a structural change must leave them equal.

Every field of the environment is given explicitly (today's values), so that an issue that changes a default
on purpose (the dynamic obstacles' patience, a reward value) does not break the pin: that change is tested
where it is made. Actions come from a seeded generator and the observation vector alone (towards the waypoint
with some noise), so they too depend only on what the world shows.

If a digest differs, the episode changed. Do not update a digest to make the test pass unless the behaviour
change is the point of the commit, and say so in it.
"""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np
import pytest

from mapper_pbt.config import EnvConfig
from mapper_pbt.env import parallel_env
from mapper_pbt.evaluation.lra_star import LRAStarController
from mapper_pbt.world.batched import BatchedWorld

#: Today's value of every environment field (main at 86169e7).
BASE = {
    "world": dict(map="20_20", random_height=32, random_width=32, random_density=0.15, random_map_seed=None,
                  num_agents=4, num_dynamic=10, non_cooperative_share=0.5, goal_range=7, corner_cutting=False,
                  done_agents="stay", time_limit=None, time_limit_factor=4.0, done_fraction=1.0,
                  heuristic="octile", dynamic_goal_pool=1024, dynamic_view_radius=7, dynamic_patience=10),
    "observation": dict(view_radius=7, trajectory=True, agent_trail=(-0.3, -0.2, -0.1),
                        dynamic_trail=(-0.8, -0.7, -0.6), trail_order="recent_strongest"),
    "guidance": dict(enabled=True, mode="waypoints", waypoint_interval=5, waypoint_reach=1.5, replan_interval=0,
                     carrot_lookahead=3),
    "reward": dict(preset="paper", move=-0.1, wait=-0.5, collision_static=-5.0, collision_agent=-5.0,
                   collision_dynamic=-5.0, oscillation=-0.3, oscillation_on_wait=False, off_route_weight=0.3,
                   goal=30.0),
}

CODE_REWARD = dict(preset="code", move=-0.01, wait=-0.02, collision_static=-5.0, collision_agent=-0.25,
                   collision_dynamic=-0.25, oscillation=-0.3, oscillation_on_wait=True, off_route_weight=0.5,
                   goal=30.0)


def env_config(**sections) -> EnvConfig:
    tree = {name: {**fields, **sections.get(name, {})} for name, fields in BASE.items()}
    return EnvConfig.model_validate(tree)


#: name -> (environment, number of worlds, first world seed, steps). Between them they reach every branch of
#: the step: local repairs and patience give-ups, contests and crossings, corner cutting, agents that
#: disappear, carrot guidance and re-planned reference paths, the Euclidean heuristic, random maps, the paper's
#: trail order, the code's rewards, done_fraction and a fixed time limit, auto-reset across episodes.
SCENARIOS = {
    "stage1": (env_config(world=dict(num_agents=6, num_dynamic=10)), 3, 11, 160),
    "crowded_corners": (env_config(world=dict(num_agents=10, num_dynamic=16, goal_range=None, corner_cutting=True,
                                              done_agents="disappear", dynamic_patience=3)), 2, 5, 140),
    "carrot_random_map": (env_config(world=dict(map="random", random_height=14, random_width=17,
                                                random_density=0.25, num_agents=5, num_dynamic=8, goal_range=5,
                                                heuristic="euclidean", non_cooperative_share=1.0),
                                     guidance=dict(mode="carrot")), 2, 3, 120),
    "replanned_32": (env_config(world=dict(map="32_32", num_agents=8, num_dynamic=12, goal_range=None,
                                           time_limit=45, done_fraction=0.5, dynamic_view_radius=4,
                                           dynamic_goal_pool=40),
                                observation=dict(trail_order="paper", view_radius=5),
                                guidance=dict(replan_interval=7), reward=CODE_REWARD), 2, 8, 110),
}

EXPECTED = {
    "stage1": "5919bde540c9a261192ae30fd59d967b7e4aad12206ff86af9dcfee32e13c8df",
    "crowded_corners": "0e6eac670f00da3bb5bc915e05a5b01f1d252441ab01b3d659d231981eeb8a15",
    "carrot_random_map": "0ecc97863948c00eb64779976ff2c993a8398f5e030b26a981c2d0b2ea750883",
    "replanned_32": "35a561cd341f7d8fedf6afce8169803891c6b382cd5cc92940ea7dcee9977992",
    "parallel_env": "4b23f9eefc6f3b8bf66c6cf59dba5cb62c473ab05056d1965ce61c78221e8c48",
    "lra_star": "6eb6f71fa24701e73e5b4e932ab6030afef098b046798847bd5480307b6995e1",
}


#: EpisodeMetrics fields added after the digests were pinned (each checked against its own oracle, named here)
ADDED_SINCE_PINNED = {"discounted_returns"}  # tests/world/test_world.py: ..._discounted_returns_are_the_sum_of_...


class Digest:
    """A sha256 over arrays (dtype, shape and bytes) and plain values."""

    def __init__(self) -> None:
        self.hash = hashlib.sha256()

    def add(self, value) -> None:
        if isinstance(value, np.ndarray):
            array = np.ascontiguousarray(value)
            self.hash.update(f"{array.dtype}{array.shape}".encode())
            self.hash.update(array.tobytes())
        elif isinstance(value, float):
            self.hash.update(value.hex().encode())
        elif isinstance(value, dict):
            for key in sorted(value):
                self.add(str(key))
                self.add(value[key])
        elif isinstance(value, list | tuple):
            self.hash.update(f"[{len(value)}".encode())
            for item in value:
                self.add(item)
        elif dataclasses.is_dataclass(value):
            for field in dataclasses.fields(value):
                if field.name in ADDED_SINCE_PINNED:
                    continue
                self.add(field.name)
                self.add(getattr(value, field.name))
        else:
            self.hash.update(repr(value).encode())

    def hexdigest(self) -> str:
        return self.hash.hexdigest()


def steer(vectors: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Head for the waypoint the observation vector points at, a random action one time in four."""
    dx = np.rint(vectors[:, 0] * 20.0).astype(np.int64)
    dy = np.rint(vectors[:, 1] * 20.0).astype(np.int64)
    # actions.ACTION_DELTAS, written out: index (sign(dy) + 1) * 3 + sign(dx) + 1 -> action
    table = np.array([8, 1, 2, 7, 0, 3, 6, 5, 4])
    towards = table[(np.sign(dy) + 1) * 3 + np.sign(dx) + 1]
    noise = rng.integers(0, 9, size=len(vectors))
    return np.where(rng.random(len(vectors)) < 0.25, noise, towards)


def frame_digest(digest: Digest, frame) -> None:
    digest.add(frame)  # a dataclass of arrays: positions, goals, flags, paths, waypoints, step


def play_batched(config: EnvConfig, worlds: int, seed: int, steps: int) -> tuple[str, list]:
    world = BatchedWorld(config, num_worlds=worlds, seed=seed, auto_reset=True)
    digest = Digest()
    images, vectors = world.reset()
    digest.add(images)
    digest.add(vectors)
    rng = np.random.default_rng(seed)
    finished = []
    for _ in range(steps):
        result = world.step(steer(world.vectors, rng))
        for name in ("reward", "reached", "done", "acted", "collision", "moved", "episode_over"):
            digest.add(getattr(result, name))
        digest.add(world.images)
        digest.add(world.vectors)
        for b in range(worlds):
            frame_digest(digest, world.frame_state(b))
        episodes = world.pop_finished()
        digest.add(episodes)
        finished += episodes
    return digest.hexdigest(), finished


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_batched_world_episodes_are_pinned(name):
    config, worlds, seed, steps = SCENARIOS[name]
    digest, finished = play_batched(config, worlds, seed, steps)
    # The scenario exercises what it is meant to: episodes end, agents arrive, obstacles repair and re-draw.
    assert len(finished) >= worlds
    assert sum(m.reached for m in finished) > 0
    assert sum(m.dynamic_replans for m in finished) > 0 and sum(m.dynamic_goal_draws for m in finished) > 0
    assert sum(m.collisions_agent + m.collisions_dynamic + m.collisions_static for m in finished) > 0
    assert digest == EXPECTED[name], f"{name}: the seeded episodes changed (digest {digest})"


def test_parallel_env_episodes_are_pinned():
    config = env_config(world=dict(num_agents=5, num_dynamic=9, goal_range=6))
    env = parallel_env(config=config, seed=17)
    digest = Digest()
    rng = np.random.default_rng(17)
    episodes = []
    for episode in range(3):
        observations, infos = env.reset(seed=None if episode == 1 else 17 + episode)
        digest.add(observations)
        digest.add(infos)
        digest.add(env.state())
        while env.agents:
            vectors = np.stack([observations[a]["vector"] for a in env.agents])
            actions = {a: int(x) for a, x in zip(env.agents, steer(vectors, rng), strict=True)}
            observations, rewards, terminations, truncations, infos = env.step(actions)
            for part in (observations, rewards, terminations, truncations, infos):
                digest.add(part)
            digest.add(env.state())
        metrics = env.episode_metrics()
        digest.add(metrics)
        episodes += metrics
    assert len(episodes) == 3 and sum(m.reached for m in episodes) > 0
    assert sum(m.dynamic_replans for m in episodes) > 0
    value = digest.hexdigest()
    assert value == EXPECTED["parallel_env"], f"parallel_env: the seeded episodes changed (digest {value})"


def test_lra_star_episodes_are_pinned():
    config = env_config(world=dict(num_agents=6, num_dynamic=10, goal_range=None))
    digest = Digest()
    episodes = []
    for seed in (2, 3):
        world = BatchedWorld(config, num_worlds=1, seed=seed, auto_reset=False)
        world.reset()
        controller = LRAStarController(config, seed=seed)
        for _ in range(400):
            actions = controller(world)
            digest.add(np.asarray(actions, dtype=np.int64))
            result = world.step(actions)
            frame_digest(digest, world.frame_state(0))
            if result.episode_over[0]:
                break
        metrics = world.pop_finished()
        digest.add(metrics)
        episodes += metrics
    assert len(episodes) == 2 and sum(m.reached for m in episodes) > 0
    value = digest.hexdigest()
    assert value == EXPECTED["lra_star"], f"lra_star: the seeded episodes changed (digest {value})"
