"""Several members in one process (``population.members_per_actor``, population/host.py, issue 26).

In process: the pinned golden generations of ``tests/population/test_shared_golden.py`` (shared with 2 and 4 members,
self and mixed with 3) run again with k members per host (one thread per host, the members' calls one at a
time in it, as in one Ray actor): every value of ``episodes``, ``updates`` and ``selection`` is the pinned
one, so hosting does not move a row. The layout, the handles and the config's checks are tested beside.

On real Ray (``pytest.mark.ray``): a run with members_per_actor 2 gives the rows of the same run with one
member per actor, and a host killed mid-generation (two members lost at once) is restarted by Ray, its members
reload their files, and the run ends with every value of a control run (``runs.assert_same_rows``), for
``self`` and ``shared``.
"""

from __future__ import annotations

import pandas as pd
import pytest
from runs import SMOKE, TINY, assert_same_rows, run_job
from test_shared_golden import ATOL, BASE, CASES, GOLDEN, RTOL, TABLES

from mapper_pbt import results
from mapper_pbt.config import load_config
from mapper_pbt.errors import MapperError
from mapper_pbt.population.coordinator import Coordinator
from mapper_pbt.population.host import HostedMember, MemberHost, host_members, local_population
from mapper_pbt.population.member import MemberError
from mapper_pbt.results.compare import compare_tables


def test_host_members_are_consecutive_runs_of_k():
    assert host_members(4, 1) == [[0], [1], [2], [3]]
    assert host_members(4, 2) == [[0, 1], [2, 3]]
    assert host_members(5, 2) == [[0, 1], [2, 3], [4]]
    assert host_members(3, 3) == [[0, 1, 2]]
    with pytest.raises(MemberError):
        host_members(0, 2)


@pytest.mark.parametrize("overrides, message", [
    (["population.members_per_actor=0"], "field 'population.members_per_actor' = 0: Input should be greater than "
                                         "or equal to 1"),
    (["population.size=2", "population.members_per_actor=3"],
     "population.members_per_actor = 3: more members per actor than population.size = 2; expected 1..2"),
    (["population.size=4", "population.members_per_actor=2", "population.num_rollout_workers=1"],
     "population.members_per_actor = 2: the members of one actor step their worlds in its process, but "
     "population.num_rollout_workers = 1; expected num_rollout_workers 0 with members_per_actor > 1"),
    (["population.size=4", "population.members_per_actor=3", "population.member_gpus=0.5"],
     "population.members_per_actor = 3: an actor reserves members_per_actor x population.member_gpus = 1.5 GPUs"),
])
def test_members_per_actor_is_checked_at_load_in_one_line(overrides, message):
    with pytest.raises(MapperError) as error:
        load_config(None, overrides)
    assert message in str(error.value) and "\n" not in str(error.value)


def test_the_default_is_one_member_per_actor():
    assert load_config(None, []).population.members_per_actor == 1
    assert load_config(None, ["population.size=4", "population.members_per_actor=4"]).population.members_per_actor == 4


class _Recorder:
    """A host handle that records what a HostedMember sends it."""

    def __init__(self):
        self.sent = []

    def __getattr__(self, name):
        recorder = self

        class Method:
            def __init__(self, returns=1):
                self.returns = returns

            def options(self, num_returns=1):
                return Method(num_returns)

            def remote(self, *args):
                recorder.sent.append((name, self.returns, args))
                return name

        return Method()


def test_a_hosted_member_sends_its_calls_to_its_host():
    host = _Recorder()
    member = HostedMember(host, 3)
    member.run_generation.remote(1, 0, 2.5)
    member.shared_learn.options(num_returns=2).remote(1, 0.0, "piece")
    member.request_stop.remote()
    member.pid.remote()
    member.node_id.remote()
    assert host.sent == [("call", 1, (3, "run_generation", 1, 0, 2.5)),
                         ("call", 2, (3, "shared_learn", 1, 0.0, "piece")),
                         ("call_control", 1, (3, "request_stop")), ("pid", 1, ()), ("node_id", 1, ())]
    with pytest.raises(AttributeError):
        member._private  # noqa: B018


def test_a_host_refuses_a_member_it_does_not_hold(tmp_path):
    config = load_config(None, ["population.size=2", "population.members_per_actor=2", "population.worlds_per_worker=1",
                                'curriculum=[{name: tiny, world: {map: "20_20", num_agents: 2, num_dynamic: 0}}]'])
    host = MemberHost([0, 1], config, tmp_path / "run", "t")
    with pytest.raises(MemberError, match="no member 5"):
        host.call(5, "get_weights")
    with pytest.raises(MemberError, match="public member method"):
        host.call(0, "_restore")
    assert host.pid() > 0 and host.resident_bytes() > 0
    assert host.call(1, "publish")["member_id"] == 1


def run_hosted(run_dir, overrides):
    config = load_config(None, [*BASE, *overrides])
    handles, local = local_population(config, run_dir, "golden")
    coordinator = Coordinator(config, run_dir, "golden", config.run.seed, members=handles)
    try:
        summaries = [coordinator.step() for _ in range(2)]
    finally:
        for handle in local:
            handle.shutdown()
        coordinator.close()
    assert all(not s.failures for s in summaries), [s.failures for s in summaries]
    return len(local), {table: results.read(run_dir, table) for table in TABLES}


# One case per interaction (shared with two hosts of two, self with a host of two and one of one, mixed in one
# host of three): the test command's time budget, not coverage, dropped n2_of_4 and n4_of_4 in one host of four.
@pytest.mark.parametrize("case, per_actor, hosts", [("n4_of_4", 2, 2), ("self_n3", 2, 2), ("mixed_n3", 3, 1)])
def test_members_hosted_k_per_process_give_the_pinned_rows(tmp_path, case, per_actor, hosts):
    count, rows = run_hosted(tmp_path, [*CASES[case], f"population.members_per_actor={per_actor}"])
    assert count == hosts
    for table in TABLES:
        pinned = pd.read_parquet(GOLDEN / case / f"{table}.parquet")
        candidate = rows[table][[c for c in pinned.columns if c in rows[table].columns]]
        report = compare_tables(pinned, candidate, table, rtol=RTOL, atol=ATOL)
        assert report.same, f"{case} with {per_actor} per actor: {report.describe()}"
        assert report.rows == len(pinned) > 0


# ---------------------------------------------------------------------------------------------- on Ray

SHARED = ["population.interaction=shared", 'curriculum.0.world={map: "20_20", num_agents: 4, num_dynamic: 2, '
          'goal_range: 5}']


@pytest.mark.ray
def test_two_members_per_actor_on_ray_give_the_rows_of_one_per_actor(tmp_path, local_ray):
    # shared only on Ray (the richest seam: every member's weights in every host); self is pinned in process above
    base = [*TINY, *SHARED, "population.size=4", "population.member_cpus=0.25"]
    hosted, pids = run_job(tmp_path / "hosted", load_config(SMOKE, [*base, "population.members_per_actor=2"]))
    assert all(not s.failures for s in hosted) and hosted[-1].done
    assert pids[0] == pids[1] and pids[2] == pids[3] and pids[0] != pids[2]  # two processes of two members
    alone, alone_pids = run_job(tmp_path / "alone", load_config(SMOKE, base))
    assert len(set(alone_pids.values())) == 4
    assert_same_rows(tmp_path / "alone", tmp_path / "hosted")


def kill_host_mid_generation(ray, config, run_dir):
    """Run generation 0, then SIGKILL the host of members 0 and 1 in generation 1 once member 0 has trained
    (the host runs member 1 next: the kill lands in its training; Ray restarts the host), then run the rest
    of the run; the pids before and after, and the summaries."""
    import sys

    from faults import KillWhenTrained

    from mapper_pbt.population import remote

    pid_file = run_dir.parent / f"{run_dir.name}.host.pid"
    ray.cloudpickle.register_pickle_by_value(sys.modules[KillWhenTrained.__module__])  # the hook, by value
    job = remote.launch(config, run_dir, run_dir.name, hooks={"after_dispatch": KillWhenTrained(1, 0, pid_file)})
    try:
        summaries = [job.step()]
        assert not summaries[0].failures, summaries[0].failures
        pid = ray.get(job.members[1].pid.remote())
        assert ray.get(job.members[0].pid.remote()) == pid
        pid_file.write_text(str(pid))
        summaries.append(job.step())
        while not summaries[-1].done:
            summaries.append(job.step())
        new_pid = ray.get(job.members[0].pid.remote())
        assert ray.get(job.members[1].pid.remote()) == new_pid
    finally:
        job.close()
    return pid, new_pid, summaries


@pytest.mark.ray
@pytest.mark.parametrize("interaction", [[], SHARED], ids=["self", "shared"])
def test_a_killed_host_of_two_members_recovers_both_with_the_values_of_a_control_run(tmp_path, local_ray,
                                                                                       interaction):
    # The host runs member 1's generation after member 0's, so the kill at member 0's answer lands in it.
    config = load_config(SMOKE, [*TINY, *interaction, "population.size=4", "population.member_cpus=0.25",
                                 "population.members_per_actor=2", "evolution.interval_episodes=10",
                                 "run.max_generations=3"])
    run_dir = tmp_path / "kill"
    pid, new_pid, summaries = kill_host_mid_generation(local_ray, config, run_dir)
    assert new_pid != pid  # Ray restarted the host: a new process for members 0 and 1
    second = summaries[1]
    assert not any(s.failures for s in summaries), [s.failures for s in summaries]
    if interaction:
        assert second.shared_attempts == 2  # the kill ended attempt 1; every member rolled back, then ran it again
    else:  # member 1, whose generation the kill interrupted, reloaded generation 0 and ran it again
        assert second.reports[1].restored_generation == 0, second
    assert summaries[-1].done and len(summaries) == 3
    run_job(tmp_path / "plain", config)  # the same run without the kill: the same values
    assert_same_rows(tmp_path / "plain", run_dir)


# ---------------------------------------------------------------------------------------------- the bench

def test_resident_memory_is_shared_out_over_the_members_of_a_process():
    from mapper_pbt.commands.bench.population import per_member

    assert per_member([7, 7, 9, 9], [800, 800, 600, 600]) == [400, 400, 300, 300]
    assert per_member([1, 2], [5, 6]) == [5, 6]


def test_bench_population_runs_each_size_with_each_members_per_actor(capsys):
    from mapper_pbt.cli import main

    tiny = ["evolution.interval_episodes=2", "env.world.time_limit=12", "a2c.n_steps=8"]
    assert main(["bench", "population", "--sizes", "4", "--generations", "1", "--local", "--members-per-actor", "1,2",
                 *[item for value in tiny for item in ("--set", value)], "--json"]) == 0
    out = capsys.readouterr().out
    import json

    report = json.loads(out.strip().splitlines()[-1])
    assert [r["members_per_actor"] for r in report["results"]] == [1, 2]
    assert "N   4 (all, local) |" in out and "N   4 (all, local, 2/actor) |" in out
    one, two = report["results"]
    assert one["agent_steps"] == two["agent_steps"] and one["weight_installs"] == two["weight_installs"]


def test_the_placement_group_has_a_bundle_per_host_of_its_members_resources():
    from mapper_pbt.population.remote import host_bundles

    one = load_config(None, ["population.size=5", "population.member_cpus=0.5"])
    assert host_bundles(one) == [{"CPU": 0.5}] * 5  # one per member, as before
    hosted = load_config(None, ["population.size=5", "population.member_cpus=0.5", "population.members_per_actor=2",
                                "population.member_gpus=0.25"])
    assert host_bundles(hosted) == [{"CPU": 1.0, "GPU": 0.5}, {"CPU": 1.0, "GPU": 0.5}, {"CPU": 0.5, "GPU": 0.25}]
