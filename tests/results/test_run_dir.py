"""RunDir (mapper_pbt.results.run_dir): every path of a run, for a run on local disk and one on object storage
(a real S3-compatible server on loopback, moto in server mode), and the checkpoint layout parsed in one place."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest
from servers import exported, moto_s3

from mapper_pbt.learning import checkpoint
from mapper_pbt.results import storage
from mapper_pbt.results import tables as results
from mapper_pbt.results.lock import RunLock
from mapper_pbt.results.run_dir import (
    RunDir,
    checkpoint_place,
    generation_of,
    member_of,
    partition_name,
    partition_value,
)


@pytest.fixture(scope="module")
def s3():
    with moto_s3() as server, exported(server.env):
        yield server


@pytest.fixture(scope="module")
def bucket(s3):
    return s3.make_bucket("run-dir-tests")


# Every path of a run, relative to its root: the layout the run's files have had (a copied or resumed run,
# a notebook and the tests read these names).
LAYOUT = {
    "lease": "lock.json",
    "manifest": "run/manifest.parquet",
    "checkpoints": "checkpoints",
    "latest": "checkpoints/latest.json",
    "initial_weights": "init/weights.pt",
}
PER_MEMBER = {
    "member": "checkpoints/generation=7/member_3.pt",
    "trained": "checkpoints/generation=7/member_3.trained.pt",
    "replaced": "checkpoints/generation=7/member_3.replaced.json",
    "fence": "checkpoints/generation=7/member_3.fenced.json",
}


def relative(path, root) -> str:
    return str(path.relative_to(root))


@pytest.mark.parametrize("kind", ["local", "s3"])
def test_every_path_of_a_run(kind, tmp_path):
    output = str(tmp_path) if kind == "local" else "s3://some-bucket/runs"
    run = RunDir.under(output, "r1")
    assert str(run) == f"{output}/r1" and run.name == "r1" and run.is_remote == (kind == "s3")
    assert isinstance(run.root, Path if kind == "local" else storage.RemotePath)
    for name, expected in LAYOUT.items():
        assert relative(getattr(run, name), run.root) == expected, name
    for name, expected in PER_MEMBER.items():
        assert relative(getattr(run, name)(7, 3), run.root) == expected, name
    assert relative(run.generation(7), run.root) == "checkpoints/generation=7"
    assert relative(run.coordinator(7), run.root) == "checkpoints/generation=7/coordinator.pt"
    assert relative(run.table("episodes"), run.root) == "episodes"
    assert relative(run.partition("episodes", "generation", 4), run.root) == "episodes/generation=4"
    assert relative(run.partition("eval", "setting", "20x20 a/b"), run.root) == "eval/setting=20x20%20a%2Fb"
    # The modules that own what the files hold name the same paths.
    assert checkpoint.member_path(run, 7, 3) == run.member(7, 3)
    assert checkpoint.trained_path(str(run), 7, 3) == run.trained(7, 3)
    assert checkpoint.initial_weights_path(run) == run.initial_weights
    assert results.manifest_path(run) == run.manifest
    assert RunLock(run).path == run.lease


def test_built_once_and_passed_as_it_is(tmp_path):
    run = RunDir(tmp_path / "r")
    assert RunDir.of(run) is run  # a function handed a RunDir builds nothing
    assert RunDir.of(str(tmp_path / "r")) == run == RunDir.of(tmp_path / "r")
    assert RunDir.of(f"file://{tmp_path}/r") == run
    assert hash(RunDir(tmp_path / "r")) == hash(run) and RunDir(tmp_path / "other") != run
    with pytest.raises(AttributeError):
        run.root = tmp_path  # type: ignore[misc]
    remote = RunDir("s3://some-bucket/runs/r")
    for value in (run, remote):  # what travels to a Ray actor
        assert pickle.loads(pickle.dumps(value)) == value


def test_the_checkpoint_layout_is_parsed_in_one_place(tmp_path):
    assert generation_of("generation=12") == 12
    assert generation_of("generation=") is None and generation_of("generation=1x") is None
    assert generation_of("episodes") is None
    assert member_of("member_5.pt") == 5
    assert member_of("member_5.trained.pt") is None and member_of("coordinator.pt") is None
    assert partition_value("setting", partition_name("setting", "a b/c")) == "a b/c"
    assert partition_value("generation", "setting=x") is None

    run = RunDir(tmp_path / "r")
    place = checkpoint_place(run.member(4, 2))
    assert (place.run, place.generation, place.member_id) == (run, 4, 2)
    remote = RunDir("s3://some-bucket/runs/r")
    place = checkpoint_place(remote.member(0, 9))
    assert (place.run, place.generation, place.member_id) == (remote, 0, 9)
    # A member file outside a run's layout: no run, no generation, its member id from its name.
    place = checkpoint_place(tmp_path / "elsewhere" / "member_1.pt")
    assert (place.run, place.generation, place.member_id) == (None, None, 1)
    place = checkpoint_place(run.trained(4, 2))
    assert (place.run, place.generation, place.member_id) == (None, None, None)


@pytest.mark.parametrize("kind", ["local", "s3"])
def test_listing_a_runs_checkpoints(kind, tmp_path, request):
    where = tmp_path / "run" if kind == "local" else f"{request.getfixturevalue('bucket')}/listing/run"
    run = RunDir(where)
    assert run.checkpoint_generations() == [] and not run.is_dir()
    for generation, members in ((0, (0, 1)), (2, (1,)), (10, (0,))):
        for member_id in members:
            checkpoint.save_member(run, generation, member_id, {"g": generation})
        checkpoint.save_state(run.trained(generation, 5), {})  # not a member's checkpoint
    checkpoint.save_coordinator(run, 2, {})
    assert run.is_dir() and run.checkpoint_generations() == [0, 2, 10]
    assert sorted(run.member_files(0)) == [0, 1] and sorted(run.member_files(2)) == [1]
    assert run.member_files(10) == {0: run.member(10, 0)}
    assert checkpoint.newest_member_generations(str(run)) == {0: 10, 1: 2}
    assert checkpoint.load_member(run, 10, 0) == {"g": 10}
