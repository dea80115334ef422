"""``mapper-pbt bench train``'s end-to-end part runs every interaction it reports on and says what it timed
(its figures are timings, never asserted)."""

import json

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


def test_bench_train_init_from_starts_the_member_from_the_policys_weights(capsys):
    """``bench train --init-from``: the end-to-end member starts from a shipped policy's weights (train's own
    check and record of them), and says so; the line of a fresh network's bench is unchanged."""
    from mapper_pbt import cli
    from mapper_pbt.learning.policy_io import load_checkpoint, weights_digest

    sets = [word for override in [*SMALL, "population.interaction=self"] for word in ("--set", override)]
    assert cli.main(["bench", "train", *sets, "--seconds", "2", "--init-from", "mapper", "--json"]) == 0
    out = capsys.readouterr().out
    assert "initial weights: policy mapper (generation" in out and "ratio end-to-end / bound" in out
    result = json.loads(out.strip().splitlines()[-1])
    assert result["init_from"]["kind"] == "policy" and result["updates"] >= 1
    assert result["init_from"]["weights_digest"] == weights_digest(load_checkpoint("mapper").weights)


def test_bench_train_init_from_a_network_that_does_not_fit_is_one_line(capsys):
    from mapper_pbt import cli

    code = cli.main(["bench", "train", "--set", "env.observation.view_radius=5", "--init-from", "mapper"])
    err = capsys.readouterr().err
    assert code == 2 and "--init-from 'mapper': network shapes differ" in err and "Traceback" not in err
