"""The PettingZoo interface: the official API test, infos, and equality with the batched core."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from mapper_pbt.config import env_config_from_kwargs
from mapper_pbt.env import parallel_env
from mapper_pbt.errors import ConfigError
from mapper_pbt.world.batched import BatchedWorld


def test_passes_the_pettingzoo_parallel_api_test():
    env = parallel_env(map="20_20", num_agents=4, num_dynamic=6, seed=0)
    parallel_api_test(env, num_cycles=200)


def test_pettingzoo_env_equals_the_batched_core_for_the_same_seed():
    options = dict(map="32_32", num_agents=6, num_dynamic=8, goal_range=None)
    env = parallel_env(seed=21, **options)
    world = BatchedWorld(env_config_from_kwargs(**options), num_worlds=2, seed=[21, 99])
    observations, _ = env.reset()
    world.reset()
    rng = np.random.default_rng(3)
    for _ in range(60):
        if not env.agents:
            break
        for i, agent in enumerate(env.possible_agents):
            if agent in observations:
                np.testing.assert_array_equal(observations[agent]["image"], world.images[i])
                np.testing.assert_array_equal(observations[agent]["vector"], world.vectors[i])
        actions = rng.integers(0, 9, size=12)
        actions[:6][world.agent_done[0]] = 0
        result = world.step(actions)
        observations, rewards, *_ = env.step({a: int(actions[i]) for i, a in enumerate(env.possible_agents)
                                              if a in env.agents})
        for agent, reward in rewards.items():
            assert reward == pytest.approx(float(result.reward[int(agent.split("_")[1])]), abs=0)


def test_infos_report_positions_as_x_y_and_events():
    env = parallel_env(map="20_20", num_agents=2, num_dynamic=0, seed=4)
    _, infos = env.reset()
    w = env.world
    for i, agent in enumerate(env.possible_agents):
        assert infos[agent]["position"] == (int(w.agent_pos[0, i, 1]), int(w.agent_pos[0, i, 0]))
        assert infos[agent]["goal"] == (int(w.agent_goal[0, i, 1]), int(w.agent_goal[0, i, 0]))
    _, _, _, _, infos = env.step({a: 0 for a in env.agents})
    assert infos["agent_0"]["events"] == {"moved": False, "collided": False, "collision": "none",
                                          "reached_goal": False}


def test_unknown_option_is_a_clear_error():
    with pytest.raises(ConfigError, match="num_agentz"):
        parallel_env(num_agentz=3)
    with pytest.raises(ConfigError, match="num_agents"):
        parallel_env(num_agents=0)


def test_render_returns_an_rgb_frame():
    env = parallel_env(map="20_20", num_agents=3, num_dynamic=2, render_mode="rgb_array")
    env.reset()
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.shape[0] == 20 * 8 and frame.shape[1] == 20 * 8


@pytest.mark.subprocess
def test_the_grid_world_imports_without_torch_ray_or_compiling():
    code = ("import sys; import mapper_pbt.env, mapper_pbt.world.batched; "
            "assert 'torch' not in sys.modules and 'ray' not in sys.modules; "
            "assert 'mapper_pbt.world._kernels' not in sys.modules, 'importing the world compiled its kernels'")
    subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
