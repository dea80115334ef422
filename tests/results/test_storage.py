"""The storage seam (mapper_pbt.results.storage) and what stands on it, against a real S3-compatible server on
loopback (moto in server mode) and the local disk: results, compaction, checkpoints and the run lease.
The oracle for every table is the list of rows written."""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
from pathlib import Path

import pytest
from servers import exported, moto_s3

from mapper_pbt.learning import checkpoint
from mapper_pbt.results import storage
from mapper_pbt.results import tables as results
from mapper_pbt.results.files import WriteError, atomic_write, check_writable
from mapper_pbt.results.lock import LockError, RunLock


@pytest.fixture(scope="module")
def s3():
    with moto_s3() as server, exported(server.env):  # the standard variables, as a user's shell has them
        yield server


@pytest.fixture(scope="module")
def bucket(s3):
    return s3.make_bucket("storage-tests")


def test_locations_by_kind_and_no_local_folder_for_a_uri(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert storage.location("results/x") == Path("results/x")
    assert storage.location("file:///data/x") == Path("/data/x")
    remote = storage.location("s3://bucket/prefix/run")
    assert isinstance(remote, storage.RemotePath) and str(remote) == "s3://bucket/prefix/run"
    assert str(remote / "episodes" / "generation=0") == "s3://bucket/prefix/run/episodes/generation=0"
    assert remote.name == "run" and str(remote.parent) == "s3://bucket/prefix"
    assert pickle.loads(pickle.dumps(remote)) == remote  # travels to Ray actors as its URI
    with pytest.raises(TypeError, match="no local path"):
        os.fspath(remote)
    with pytest.raises(TypeError):
        Path(remote)  # so nothing can make a local 's3:' folder out of it
    with pytest.raises(storage.StorageError, match="no bucket"):
        storage.location("s3://")
    assert list(tmp_path.iterdir()) == []


def test_missing_bucket_is_a_write_error_naming_the_uri(s3):
    with pytest.raises(WriteError, match=r"cannot write 's3://no-such-bucket/runs/\.write-probe-.*does not exist"):
        check_writable(storage.location("s3://no-such-bucket/runs"))


def test_object_basics(bucket):
    root = storage.location(f"{bucket}/basics")
    atomic_write(root / "a" / "one.bin", lambda handle: handle.write(b"1"))
    atomic_write(root / "a" / "b" / "two.bin", lambda handle: handle.write(b"22"))
    assert (root / "a" / "one.bin").read_bytes() == b"1" and (root / "a").is_dir()
    assert [p.name for p in (root / "a").iterdir()] == ["b", "one.bin"]
    assert sorted(p.name for p in root.rglob("*.bin")) == ["one.bin", "two.bin"]
    storage.replace(root / "a" / "one.bin", root / "a" / "moved.bin")
    assert not (root / "a" / "one.bin").exists() and (root / "a" / "moved.bin").read_bytes() == b"1"
    storage.remove_tree(root / "a")
    assert list(root.rglob("*.bin")) == []


def rows_of(generation, member, count, start=0):
    return [{"stage": "s", "generation": generation, "member_id": member, "episode": start + i,
             "return": float(i), "success_rate": 0.5, "all_success": False, "collision_rate": 0.0, "steps": 8,
             "env_steps": 8 * (start + i + 1), "wall_time_s": 1.0} for i in range(count)]


def keys(frame):
    return sorted(zip(frame.generation, frame.member_id, frame.episode, strict=True))


def test_compaction_keeps_every_row_once_even_when_the_deletes_never_happened(where):
    written = []
    for member in (0, 1, 2):
        writer = results.ResultWriter(where, "run-1", f"member-{member}")
        for generation in (0, 1):
            rows = rows_of(generation, member, 3, start=3 * generation)
            writer.append("episodes", rows)
            writer.flush()
            written += [(generation, member, row["episode"]) for row in rows]
    partition = where / "episodes" / "generation=0"
    before = {p.name: p.read_bytes() for p in partition.iterdir()}
    assert len(before) == 3
    assert [p.name for p in results.compact(where, 0)] == [results.COMPACTED_NAME]
    assert [p.name for p in partition.iterdir()] == [results.COMPACTED_NAME]
    assert keys(results.read(where, "episodes")) == sorted(written)
    # A crash between the compacted file's write (the commit point) and the deletes: the sources are back.
    for name, data in before.items():
        atomic_write(partition / name, lambda handle, data=data: handle.write(data))
    assert keys(results.read(where, "episodes")) == sorted(written)
    assert results.check_files(where) >= 1
    # The next compaction deletes the leftovers and adds nothing twice.
    results.compact(where, 0)
    assert [p.name for p in partition.iterdir()] == [results.COMPACTED_NAME]
    assert keys(results.read(where, "episodes")) == sorted(written)
    # One writer's rows out of a compacted generation (a resume's fallback member), the others stay.
    assert results.writer_has_rows(where, "member-1", "episodes", 0)
    results.remove_writer_rows(where, "member-1", [0, 1])
    assert not results.writer_has_rows(where, "member-1", "episodes", 0)
    assert not results.writer_has_rows(where, "member-1", "episodes", 1)
    assert keys(results.read(where, "episodes")) == sorted(k for k in written if k[1] != 1)
    # A writer that comes back to a compacted partition never reuses a name the compacted file holds.
    writer = results.ResultWriter(where, "run-1", "member-0")
    writer.append("episodes", rows_of(0, 0, 1, start=100))
    (path,) = writer.flush()
    assert path.name == "part-member-0-000001.parquet"
    assert len(results.read(where, "episodes")) == len(written) - 6 + 1


def test_truncate_and_generations_on_either_store(where):
    writer = results.ResultWriter(where, "run-1", "member-0")
    for generation in (0, 1, 2):
        writer.append("episodes", rows_of(generation, 0, 2, start=2 * generation))
        writer.append("selection", [{"generation": generation, "member_id": 0, "accumulated_return": 1.0,
                                     "normalized_return": 0.0, "p_replace": 0.0, "draw": 0.5, "replaced": False,
                                     "source_member_id": 0, "best_member_id": 0, "selection_s": 0.0,
                                     "copy_s": 0.0}])
    writer.flush()
    results.compact(where, 0)
    assert results.completed_generations(where) == {0, 1, 2}
    results.truncate_after(where, 0)
    assert results.completed_generations(where) == {0}
    assert keys(results.read(where, "episodes")) == [(0, 0, 0), (0, 0, 1)]


def test_checkpoints_on_either_store(where):
    for generation in (0, 1, 2):
        for member in (0, 1):
            checkpoint.save_member(where, generation, member, {"counters": {"episodes": generation}})
        checkpoint.save_coordinator(where, generation, {"generation": generation})
        checkpoint.mark_complete(where, generation, [0, 1])
        checkpoint.prune(where, keep=2)
    assert checkpoint.latest_complete(where) == 2
    assert checkpoint.checkpoint_generations(where) == [1, 2]
    assert checkpoint.load_member(where, 2, 1)["counters"] == {"episodes": 2}
    assert checkpoint.check_resumable(where, [0, 1]) == (2, {})
    assert checkpoint.remove_after(where, 1) == [2]
    assert checkpoint.checkpoint_generations(where) == [1]


def dead_pid():
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def test_the_lease_on_object_storage_refuses_a_live_run_and_takes_over_a_dead_one(bucket):
    run_dir = storage.location(f"{bucket}/lease/run")
    first = RunLock(run_dir, settle_s=0.2)
    assert first.acquire() is None
    with pytest.raises(LockError, match=r"in use by pid \d+ on host"):
        RunLock(run_dir, settle_s=0.2).acquire()
    first.release()
    assert not (run_dir / "lock.json").exists()
    # A lease left by a driver that was killed on this host: its pid is gone, so it is taken over.
    record = first._content().replace(f'"pid": {os.getpid()}'.encode(), f'"pid": {dead_pid()}'.encode())
    atomic_write(run_dir / "lock.json", lambda handle: handle.write(record))
    second = RunLock(run_dir, settle_s=0.2)
    assert "took over the lease of a run that is gone" in second.acquire()
    second.release()


def test_the_reading_path_of_report_and_eval_takes_a_uri(bucket):
    import datetime as dt

    from mapper_pbt.analysis import frames as report
    from mapper_pbt.errors import ConfigError
    from mapper_pbt.evaluation.suite import parse_method

    run_uri = f"{bucket}/reading/run-9"
    writer = results.ResultWriter(run_uri, "run-9", "member-0")
    writer.append("episodes", rows_of(0, 0, 2))
    writer.flush()
    writer.write_manifest(config_json="{}", start_time=dt.datetime.now(dt.UTC))
    # The notebooks get their runs this way (a list, or MAPPER_RUN_DIRS split on ':' by hand).
    for given in ([run_uri], run_uri.split(":"), f"{bucket}/reading"):
        (run,) = report.runs_of(given)
        assert str(run.path) == run_uri and {"episodes", "run"} <= set(run.tables)
    frame = report.read_runs([run], "episodes")
    assert keys(frame) == [(0, 0, 0), (0, 0, 1)] and set(frame.run_dir) == {run_uri}
    assert parse_method(f"mine={run_uri}").spec == run_uri and parse_method(run_uri).name == "run-9"
    with pytest.raises(ConfigError, match="does not exist"):
        parse_method(f"{bucket}/reading/nothing-here")
