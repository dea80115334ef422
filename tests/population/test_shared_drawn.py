"""interaction 'shared' with more members than agent slots: worlds that draw their members
(population/slots.py). In one process over LocalHandles, against spies at the worlds and the learners: each
member learns from exactly its dealt slots of the worlds of the hosts whose set holds it, plays the same number
of slots at every step, never twice in a world, with every agent acting on its member's latest weights, and the
weight traffic of a round is N x (A - 1) installs."""

from functools import partial

import numpy as np
import pytest

from mapper_pbt import results
from mapper_pbt.config import load_config
from mapper_pbt.population.coordinator import Coordinator
from mapper_pbt.population.local import LocalHandle
from mapper_pbt.population.member import Member, member_seed
from mapper_pbt.population.slots import episode_owners, host_sets

AGENTS, WORLDS = 4, 2
TINY = ["env.world.time_limit=12", "a2c.n_steps=8", "evolution.interval_episodes=2",
        f"population.worlds_per_worker={WORLDS}", "population.interaction=shared", "evolution.eta=0.5",
        f'curriculum=[{{name: tiny, world: {{map: "20_20", num_agents: {AGENTS}, num_dynamic: 2, goal_range: 5}}}}]',
        "run.max_generations=2", "run.seed=5"]


def drawn_run(tmp_path, size, *overrides):
    config = load_config(None, [*TINY, f"population.size={size}", *overrides])
    members = {i: Member(i, config, tmp_path, "run", member_seed(config.run.seed, i)) for i in range(size)}
    seen = {i: [] for i in members}  # per host: (images before the step, actions, owners of every slot)
    learned = {i: [] for i in members}
    ended = {i: [] for i in members}  # per member: the return of its own slot of every world episode it played
    for host, member in members.items():
        worker = member.rollouts.worker
        world = worker.world
        step = world.step
        pop = world.pop_finished

        def recording_pop(pop=pop, worker=worker):
            finished = pop()
            for m in finished:
                owners = episode_owners(worker.shared_members, m.seed, m.episode)  # the ended episode's deal
                for slot, member_id in enumerate(owners.tolist()):
                    ended[member_id].append(float(m.returns[slot]))
            return finished

        world.pop_finished = recording_pop

        def recording_step(actions, world=world, step=step, host=host, worker=worker):
            owners = np.stack([episode_owners(worker.shared_members, world.seeds[b], int(world.episode_index[b]))
                               for b in range(world.num_worlds)])
            seen[host].append((world.images.copy(), np.array(actions).copy(), owners))
            return step(actions)

        world.step = recording_step
        update = member.learner.update

        def recording_update(batch, update=update, member_id=host):
            learned[member_id].append(batch)
            return update(batch)

        member.learner.update = recording_update
    handles = {i: LocalHandle(m, f"member-{i}") for i, m in members.items()}
    coordinator = Coordinator(config, tmp_path, "run", config.run.seed, members=handles)
    summaries = [coordinator.step() for _ in range(2)]
    for handle in handles.values():
        handle.shutdown()
    return config, members, seen, learned, summaries, ended


def test_each_member_learns_from_exactly_its_dealt_slots_of_its_hosts_worlds(tmp_path):
    size = 6
    config, members, seen, learned, summaries, _ = drawn_run(tmp_path, size)
    assert all(not s.failures for s in summaries) and summaries[-1].done
    sets = host_sets(size, AGENTS, config.run.seed, 0)
    horizon = config.a2c.n_steps
    rounds = len(learned[0])
    assert all(len(learned[m]) == rounds for m in members)
    assert all(len(seen[h]) == rounds * horizon for h in members)
    for host in members:
        assert members[host].rollouts.worker.shared_members == sets[host]
        for _, _, owners in seen[host]:
            # Every world holds each member of the host set exactly once, nobody else.
            assert all(sorted(row) == sorted(sets[host]) for row in owners.tolist())
    for member_id in members:
        hosts = [h for h in members if member_id in sets[h]]
        assert len(hosts) == AGENTS
        for r, batch in enumerate(learned[member_id]):
            assert batch.batch_size == AGENTS * WORLDS  # one slot per world of each of its A hosts
            for t in range(horizon):
                images, actions = [], []
                for h in hosts:
                    frame, acts, owners = seen[h][r * horizon + t]
                    flat = [b * AGENTS + int(np.flatnonzero(owners[b] == member_id)[0]) for b in range(WORLDS)]
                    images.append(frame[flat])
                    actions.append(acts[flat])
                np.testing.assert_array_equal(batch.images[t], np.concatenate(images))
                np.testing.assert_array_equal(batch.actions[t], np.concatenate(actions))
    updates = results.read(tmp_path, "updates")
    assert (updates.policy_lag == 0).all()  # every agent acted with its member's latest weights
    # Linear traffic: each host installs the A - 1 other members of its set once per round.
    assert (updates.weight_installs == AGENTS - 1).all()
    weights = sum(v.nbytes for v in members[0].get_weights().values())
    assert (updates.weight_bytes == (AGENTS - 1) * weights).all()
    assert (updates.piece_bytes > 0).all()
    for summary in summaries:
        traffic = summary.traffic
        assert traffic["weight_installs"] == traffic["rounds"] * size * (AGENTS - 1)
        assert traffic["max_policy_lag"] == 0


def test_episode_rows_are_the_returns_of_the_members_own_dealt_slots(tmp_path):
    size = 5
    config, members, seen, learned, summaries, ended = drawn_run(tmp_path, size)
    episodes = results.read(tmp_path, "episodes")
    # A world episode yields one row for each member of its host's set: A rows per world episode.
    assert len(episodes) == sum(len(v) for v in ended.values()) and len(episodes) % AGENTS == 0
    for member_id in range(size):
        own = episodes[episodes.member_id == member_id]
        assert len(own) >= config.evolution.interval_episodes
        # The row's return is the return of the slot the member was dealt in that world episode (one agent).
        np.testing.assert_allclose(sorted(own["return"]), sorted(ended[member_id]))
    # R_i is the sum of the member's own first K episode returns.
    selection = results.read(tmp_path, "selection").set_index(["generation", "member_id"])
    for (generation, member_id), row in selection.iterrows():
        own = episodes[(episodes.generation == generation) & (episodes.member_id == member_id)].sort_values("episode")
        assert np.isclose(row.accumulated_return, own["return"].head(config.evolution.interval_episodes).sum())


def test_every_member_plays_the_same_agent_steps_and_a_refresh_of_two_bounds_the_lag(tmp_path):
    size = 7
    _, members, _, _, summaries, _ = drawn_run(tmp_path, size, "population.shared_weight_refresh=2")
    assert all(not s.failures for s in summaries)
    for summary in summaries:
        steps = {m: r.env_steps for m, r in summary.reports.items()}
        assert len(set(steps.values())) == 1  # balanced: A x W slots each at every step
    updates = results.read(tmp_path, "updates")
    assert updates.policy_lag.max() == 1 and updates.policy_lag.min() == 0
    # A refresh every 2 rounds installs new weights every other round only.
    assert set(updates.weight_installs) == {0, AGENTS - 1}


def test_a_drawn_shared_run_is_seeded(tmp_path):
    drawn_run(tmp_path / "a", 6)
    drawn_run(tmp_path / "b", 6)
    from mapper_pbt.results.compare import compare_runs

    report = compare_runs(tmp_path / "a", tmp_path / "b", ("episodes", "updates", "selection"))
    assert report.same, report.describe()


def test_bench_population_measures_each_size_with_linear_weight_traffic(tmp_path):
    from mapper_pbt.commands.bench.population import bench_config, line, measure

    results_by_size = {}
    for size in (4, 6):
        config = bench_config(None, ["evolution.interval_episodes=2", "env.world.time_limit=12", "a2c.n_steps=8"],
                              size, generations=1, cores=2.0)
        results_by_size[size] = measure(config, local=True)
    four, six = results_by_size[4], results_by_size[6]
    assert not four["draws_members"] and six["draws_members"]
    for size, result in results_by_size.items():
        assert result["installs_per_round"] == size * (AGENTS - 1)  # linear in N either way at N >= A
        parts = ("rollout_s", "learn_s", "writing_s", "selection_s", "copy_s", "checkpoint_s")
        assert sum(result[p] for p in parts) <= result["wall_s"] * 1.001 and result["agent_steps_per_s"] > 0
        assert result["resident_mb_per_member"] > 0 and result["max_policy_lag"] == 0
        assert f"N {size:3d}" in line(result)
    # Every member plays A x W slots at every step: the population's agent-steps per round grow with N.
    per_round = {n: r["agent_steps"] / r["rounds"] for n, r in results_by_size.items()}
    assert per_round[6] / per_round[4] == 6 / 4


def kill_once(pid_file, coordinator, generation, futures):
    """after_dispatch hook (in the coordinator's process): SIGKILL the pid in ``pid_file`` once, when there."""
    import os
    import signal

    if generation == 1 and pid_file.is_file():
        pid = int(pid_file.read_text())
        pid_file.unlink()
        os.kill(pid, signal.SIGKILL)


@pytest.mark.ray
def test_a_drawn_population_on_real_ray_survives_a_killed_member(tmp_path):
    """Six members over worlds of four agents as Ray actors: two generations, member 2 killed in the second
    (Ray restarts it, the shared generation rolls back and runs again), every value as the in-process run's."""
    import os

    import ray

    from mapper_pbt.population import remote
    from tests.runs import assert_same_rows

    os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
    os.environ.pop("RAY_ADDRESS", None)
    config = load_config(None, [*TINY, "population.size=6", "population.member_cpus=0.3"])
    control = tmp_path / "control"
    drawn_run(control, 6)
    pid_file = tmp_path / "victim.pid"
    started = remote.connect(None, num_cpus=2)
    try:
        import sys

        ray.cloudpickle.register_pickle_by_value(sys.modules[kill_once.__module__])  # the hook, by value
        run_dir = tmp_path / "ray"
        job = remote.launch(config, run_dir, run_dir.name, hooks={"after_dispatch": partial(kill_once, pid_file)})
        try:
            first = job.step()
            pid = ray.get(job.members[2].pid.remote())
            pid_file.write_text(str(pid))
            second = job.step()
            assert ray.get(job.members[2].pid.remote()) != pid  # Ray restarted it
        finally:
            job.close()
    finally:
        if started:
            remote.disconnect()
    assert second.shared_attempts == 2  # killed in its first round: everyone rolled back, run again
    assert not first.failures and not second.failures
    assert first.traffic["weight_installs"] == first.traffic["rounds"] * 6 * (AGENTS - 1)
    assert_same_rows(control, run_dir, ("episodes", "updates", "selection"))


def test_check_accepts_the_readme_population_of_8_and_the_cluster_preset_of_64(capsys):
    from pathlib import Path

    from mapper_pbt.cli import main

    root = Path(__file__).resolve().parents[2]
    assert main(["check", str(root / "jobs" / "stage1.yaml"), "--set", "population.size=8"]) == 0
    assert main(["check", str(root / "jobs" / "cluster.yaml")]) == 0
    out = capsys.readouterr().out
    assert out.count("\nok: ") + out.startswith("ok: ") == 2
    cluster = load_config(root / "jobs" / "cluster.yaml")
    assert cluster.population.size == 64 and cluster.effective_interaction == "shared"


def test_a_drawn_run_resumed_from_its_checkpoint_repeats_the_uninterrupted_rows(tmp_path):
    """Stopped after generation 0 (new members and coordinator over the same run directory: they reload the
    checkpoint, worlds in progress and their deals included), generation 1 has every value of the run that
    was not stopped."""
    from mapper_pbt.results.compare import compare_runs

    size = 5
    drawn_run(tmp_path / "control", size)
    config = load_config(None, [*TINY, f"population.size={size}"])
    run_dir = tmp_path / "resumed"
    for _ in range(2):  # one generation per process life
        members = {i: Member(i, config, run_dir, "run", member_seed(config.run.seed, i)) for i in range(size)}
        handles = {i: LocalHandle(m, f"member-{i}") for i, m in members.items()}
        coordinator = Coordinator(config, run_dir, "run", config.run.seed, members=handles)
        summary = coordinator.step()
        for handle in handles.values():
            handle.shutdown()
        coordinator.close()
        assert not summary.failures
    report = compare_runs(tmp_path / "control", run_dir, ("episodes", "updates", "selection"))
    assert report.same, report.describe()
