"""Golden rows of interaction 'shared' with population.size <= num_agents (today's scheme: slot k of every
world belongs to member k mod N, every member's worlds hold every member): two seeded generations of a tiny
population in one process, every value of ``episodes``, ``updates`` and ``selection`` (timing columns aside,
``results.compare``) compared with the rows recorded on main at b4f4ea9, before worlds that draw their members
(issue 26) were built. A change that moves them changes the paper's scheme. The same two generations of
'self' and 'mixed' are pinned beside them (recorded at 23dc504, on the AVX-512 machine, before the
coordinator's drivers), so a refactor of the generation loop must leave all three interactions' rows as
they were.

The rows were recorded in fp32 on a CPU without native bf16, so the runs here pin ``a2c.bf16=false`` (``auto``
would train in bf16 where the CPU has it, and move every loss by a few per cent). On another CPU fp32 kernels
sum in another order: float values then differ in the last bits (measured on an AVX-512 machine against the
rows from an AVX2 one: at most 6.6e-5 relative, in a gradient norm, and 1.3e-7 absolute in a policy loss near
0), so floats are compared within ``ATOL + RTOL * |pinned|``; every action, counter and selection decision is
compared exactly, and a change of scheme moves the returns by far more than the tolerance.

Regenerate only when that change is the point of a commit (and say so in it)::

    python tests/population/test_shared_golden.py [CASE ...]
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from mapper_pbt import results
from mapper_pbt.config import load_config
from mapper_pbt.population.coordinator import Coordinator
from mapper_pbt.population.local import LocalHandle
from mapper_pbt.population.member import Member, member_seed
from mapper_pbt.results.compare import compare_tables

GOLDEN = Path(__file__).parents[1] / "data" / "golden_shared"
RTOL, ATOL = 1e-4, 1e-5
TABLES = ("episodes", "updates", "selection")
#: name -> overrides. size 2 of 4 agents (two slots per member per world), size 4 of 4 (one each), and a
#: weight refresh of 2 rounds (a lag of up to 1).
CASES = {
    "n2_of_4": ["population.size=2"],
    "n4_of_4": ["population.size=4"],
    "n2_refresh2": ["population.size=2", "population.shared_weight_refresh=2"],
    # The other two interactions, recorded at 23dc504 before the coordinator's drivers (issue 27, step 1):
    # three members each alone in its worlds ('self'), and beside a snapshot of another member ('mixed').
    "self_n3": ["population.size=3", "population.interaction=self"],
    "mixed_n3": ["population.size=3", "population.interaction=mixed"],
}
BASE = ["env.world.time_limit=16", "a2c.n_steps=8", "evolution.interval_episodes=3",
        "population.worlds_per_worker=2", "population.interaction=shared", "evolution.eta=0.5",
        'curriculum=[{name: tiny, world: {map: "20_20", num_agents: 4, num_dynamic: 2, goal_range: 5}}]',
        "run.max_generations=2", "run.seed=11", "a2c.bf16=false"]


def run_case(run_dir: Path, overrides: list[str]) -> dict[str, pd.DataFrame]:
    config = load_config(None, [*BASE, *overrides])
    members = {i: Member(i, config, run_dir, "golden", member_seed(config.run.seed, i))
               for i in range(config.population.size)}
    handles = {i: LocalHandle(m, f"member-{i}") for i, m in members.items()}
    coordinator = Coordinator(config, run_dir, "golden", config.run.seed, members=handles)
    try:
        summaries = [coordinator.step() for _ in range(2)]
    finally:
        for handle in handles.values():
            handle.shutdown()
        coordinator.close()
    assert all(not s.failures for s in summaries)
    return {table: results.read(run_dir, table) for table in TABLES}


@pytest.mark.parametrize("case", sorted(CASES))
def test_shared_rows_with_at_most_one_member_per_slot_are_the_pinned_rows(tmp_path, case):
    rows = run_case(tmp_path, CASES[case])
    for table in TABLES:
        pinned = pd.read_parquet(GOLDEN / case / f"{table}.parquet")
        candidate = rows[table][[c for c in pinned.columns if c in rows[table].columns]]
        assert list(candidate.columns) == list(pinned.columns), f"{case}/{table}: a pinned column is gone"
        report = compare_tables(pinned, candidate, table, rtol=RTOL, atol=ATOL)
        assert report.same, f"{case}: {report.describe()}"
        assert report.rows == len(pinned) > 0


def test_success_fitness_under_shared_ranks_each_member_by_its_own_agents(tmp_path):
    """Under ``shared`` every member plays in every world, so the world's success is the same for all of them;
    ``evolution.fitness: success`` must rank them by their own agents' success (the mean ``own_success_rate``
    of the K episodes counted), or it ties every member and selection falls back to the return (as it once
    did: a success-fitness run then equalled the return-fitness run of its seed, row for row)."""
    rows = run_case(tmp_path, ["population.size=4", "evolution.fitness=success", "run.max_generations=2",
                               "env.world.time_limit=24"])
    episodes, selection = rows["episodes"], rows["selection"]
    k = 3  # BASE's evolution.interval_episodes
    for (generation, member), g in episodes.sort_values("episode").groupby(["generation", "member_id"]):
        chosen = selection[(selection.generation == generation) & (selection.member_id == member)]
        assert chosen.fitness.iloc[0] == pytest.approx(g.own_success_rate.head(k).mean()), (generation, member)
    by_generation = selection.groupby("generation").fitness.nunique()
    assert (by_generation > 1).any(), selection[["generation", "member_id", "fitness"]]


def test_discounted_fitness_ranks_each_member_by_algorithm_1s_discounted_r(tmp_path):
    """``evolution.fitness: discounted_return``: R_i = the sum over the member's K counted episodes of
    sum_t gamma^t r_t (episodes.discounted_return, itself checked against its oracle in tests/world/test_world.py),
    below the undiscounted R_i for the negative rewards of these short episodes' first steps."""
    rows = run_case(tmp_path, ["population.size=4", "evolution.fitness=discounted_return", "a2c.gamma=0.9",
                               "run.max_generations=2", "env.world.time_limit=24"])
    episodes, selection = rows["episodes"], rows["selection"]
    k = 3  # BASE's evolution.interval_episodes
    assert set(selection.fitness_kind) == {"discounted_return"}
    for (generation, member), g in episodes.sort_values("episode").groupby(["generation", "member_id"]):
        chosen = selection[(selection.generation == generation) & (selection.member_id == member)]
        assert chosen.fitness.iloc[0] == pytest.approx(g.discounted_return.head(k).sum()), (generation, member)
        assert chosen.accumulated_return.iloc[0] == pytest.approx(g["return"].head(k).sum())
    assert (selection.fitness != selection.accumulated_return).all()
    best = selection.loc[selection.groupby("generation").fitness.idxmax()]
    assert (best.member_id == best.best_member_id).all()


if __name__ == "__main__":
    import sys
    import tempfile

    for name, overrides in CASES.items():
        if len(sys.argv) > 1 and name not in sys.argv[1:]:  # python tests/population/test_shared_golden.py CASE ...
            continue
        with tempfile.TemporaryDirectory() as tmp:
            for table, frame in run_case(Path(tmp), overrides).items():
                (GOLDEN / name).mkdir(parents=True, exist_ok=True)
                frame.to_parquet(GOLDEN / name / f"{table}.parquet", index=False)
                print(name, table, len(frame))
