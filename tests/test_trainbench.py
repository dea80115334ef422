"""``mapper-pbt bench train``'s end-to-end part runs every interaction it reports on and says what it timed
(its figures are timings, never asserted)."""

import pytest

from mapper_pbt.commands.bench.train import end_to_end
from mapper_pbt.config import load_config

SMALL = ['curriculum=[{name: s, world: {map: "20_20", num_agents: 4, num_dynamic: 2, goal_range: 5}}]',
         "population.worlds_per_worker=2", "a2c.n_steps=4"]


@pytest.mark.parametrize("interaction", ["self", "shared"])
def test_end_to_end_trains_and_counts_its_agent_steps(interaction):
    config = load_config(None, [*SMALL, f"population.interaction={interaction}", "population.size=2"])
    result = end_to_end(config, seconds=3.0)
    # The member trained after its warm-up (the timed generation was refused once: issue 7).
    assert result["updates"] >= 1
    assert result["end_to_end_agent_steps_per_s"] > 0 and result["cpu_us_per_agent_step"] > 0
    assert 0.0 < result["active_share"] <= 1.0
    assert set(result["time_share"]) >= {"update", "other"}
