"""The results layer's operations that callers use instead of naming columns or paths themselves (a writer
removing one generation of its rows, a failed eval row, the manifest's path, the columns a mapping gives),
and reading a run while its driver compacts it. Real files on local disk and on an S3-compatible server
(moto on loopback); the oracle is the list of rows written."""

from __future__ import annotations

import tempfile
import threading
import time
from pathlib import Path

import pytest
from servers import exported, moto_s3

from mapper_pbt.results import reader as table_reader
from mapper_pbt.results import tables as results


@pytest.fixture(scope="module")
def bucket():
    with moto_s3() as server, exported(server.env):
        yield server.make_bucket("results-ops-tests")


def episodes(generation, member, count, start=0):
    return [{"stage": "s", "generation": generation, "member_id": member, "episode": start + i,
             "return": float(i), "success_rate": 0.5, "all_success": False, "collision_rate": 0.0, "steps": 8,
             "env_steps": 8 * (start + i + 1), "wall_time_s": 1.0} for i in range(count)]


def updates(generation, member, count):
    return [{"generation": generation, "member_id": member, "update": i, "policy_loss": 0.1, "value_loss": 1.0,
             "entropy": 2.0, "grad_norm": 0.5, "samples_per_s": 100.0} for i in range(count)]


def keys(frame):
    return sorted(zip(frame.generation, frame.member_id, frame.episode, strict=True))


def test_remove_generation_drops_one_writers_rows_of_one_generation(where):
    written = []
    writers = {m: results.ResultWriter(where, "run-1", f"member-{m}") for m in (0, 1)}
    for generation in (0, 1):
        for member, writer in writers.items():
            rows = episodes(generation, member, 3, start=3 * generation)
            writer.append("episodes", rows)
            writer.append("updates", updates(generation, member, 2))
            writer.flush()
            written += [(generation, member, row["episode"]) for row in rows]
    # Generation 0 compacted: member 0's rows there live inside the compacted file.
    results.compact(where, 0)
    mine = writers[0]
    mine.append("episodes", episodes(1, 0, 1, start=99))  # buffered, not yet written: dropped too
    removed = mine.remove_generation(1, ("episodes", "updates"))
    assert {p.name for p in removed} == {"part-member-0-000000.parquet"}
    assert keys(results.read(where, "episodes")) == [k for k in sorted(written) if k[:2] != (1, 0)]
    assert sorted(set(zip(*[results.read(where, "updates")[c] for c in ("generation", "member_id")],
                          strict=True))) == [(0, 0), (0, 1), (1, 1)]
    assert mine.flush() == []  # the buffered row of generation 1 went with it
    removed = mine.remove_generation(0)
    assert [p.name for p in removed] == [results.COMPACTED_NAME, results.COMPACTED_NAME]  # episodes, updates
    assert keys(results.read(where, "episodes")) == [k for k in sorted(written) if k[1] != 0]
    assert not results.writer_has_rows(where, "member-0", "episodes", 0)
    assert results.writer_has_rows(where, "member-1", "episodes", 0)
    # Run again, the writer numbers its files on from what is there and its rows are read once.
    mine.append("episodes", episodes(1, 0, 3, start=3))
    mine.flush()
    assert keys(results.read(where, "episodes")) == sorted(k for k in written if k[1] != 0 or k[0] == 1)
    with pytest.raises(results.ResultsError, match="'run': not partitioned by generation"):
        mine.remove_generation(0, ("run",))


def test_failed_eval_row_fills_every_measured_column_with_null(tmp_path):
    identity = {"method": "mapper", "suite": "s", "setting": "a", "map": "20_20", "num_agents": 4,
                "num_dynamic": 2, "seed": 7, "episode": 3, "checkpoint": "x.pt", "acting": "sampled"}
    row = results.failed_eval_row(identity, "ValueError: boom " + "x" * 3000)
    assert row["status"] == "failed" and row["error"].startswith("ValueError: boom") and len(row["error"]) == 2000
    assert row["success_rate"] is None and row["steps"] is None and row["makespan"] is None
    with results.ResultWriter(tmp_path, "run-1", "eval") as writer:
        writer.append("eval", [row])
    frame = results.read(tmp_path, "eval")
    assert len(frame) == 1 and frame["status"][0] == "failed" and frame["checkpoint"][0] == "x.pt"
    assert frame["success_rate"].isna().all() and frame["steps"].isna().all()
    with pytest.raises(results.ResultsError, match=r"unknown column\(s\) \['colour'\]"):
        results.failed_eval_row({**identity, "colour": "red"}, "error")


def test_row_values_keeps_the_tables_columns_and_manifest_path_is_the_one_the_writer_writes(tmp_path):
    stats = {"policy_loss": 0.1, "value_loss": 1.0, "entropy": 2.0, "grad_norm": 0.5, "samples_per_s": 9.0,
             "skipped": False, "not_a_column": 1}
    assert results.row_values("updates", stats) == {k: v for k, v in stats.items() if k != "not_a_column"}
    import datetime as dt

    path = results.ResultWriter(tmp_path, "run-1").write_manifest({}, dt.datetime.now(dt.UTC))
    assert path == results.manifest_path(tmp_path) and path.is_file()
    assert results.has_files(tmp_path, "run") and not results.has_files(tmp_path, "episodes")


# ---------------------------------------------------------------------- reading a live run
def _write_generations(run_dir, generations, members, rows):
    written = []
    for generation in range(generations):
        for member in range(members):
            writer = results.ResultWriter(run_dir, "run-1", f"member-{member}")
            for part in range(2):  # two files per member and generation: more files to vanish
                batch = episodes(generation, member, rows, start=part * rows)
                writer.append("episodes", batch)
                writer.flush()
                written += [(generation, member, row["episode"]) for row in batch]
    return sorted(written)


def _read_in_a_loop(run_dir, stop, reads, failures):
    while not stop.is_set():
        try:
            reads.append(keys(results.read(run_dir, "episodes")))
        except Exception as error:  # noqa: BLE001 - every failure is the finding
            failures.append(error)
            return


def test_reading_while_the_driver_compacts_returns_every_row_exactly_once(tmp_path):
    """The driver compacts finished generations (writes the compacted file, then deletes the parts) while a
    notebook reads: every read returns exactly the rows written, none twice, none lost, no error."""
    run_dir = tmp_path / "run"
    written = _write_generations(run_dir, generations=30, members=4, rows=3)
    stop, reads, failures = threading.Event(), [], []
    readers = [threading.Thread(target=_read_in_a_loop, args=(run_dir, stop, reads, failures)) for _ in range(2)]
    for reader in readers:
        reader.start()
    try:
        for generation in range(30):
            results.compact(run_dir, generation)
    finally:
        stop.set()
        for reader in readers:
            reader.join()
    assert not failures, failures[0]
    reads.append(keys(results.read(run_dir, "episodes")))
    assert len(reads) > 2
    for got in reads:
        assert got == written


def test_reading_while_a_compacted_generation_is_compacted_again(tmp_path):
    """A generation compacted, then given more files and compacted again (the compacted file rewritten to
    hold them, then their deletes): a read sees each generation either before or after the new files
    appeared, never a row twice."""
    run_dir = tmp_path / "run"
    generations, late_files = 12, 40
    first = _write_generations(run_dir, generations=generations, members=2, rows=2)
    for generation in range(generations):
        results.compact(run_dir, generation)
    later: dict[int, list[tuple[int, int, int]]] = {}
    staged: dict[int, list[tuple]] = {}
    writer = results.ResultWriter(run_dir, "run-1", "late")
    for generation in range(generations):  # many small files per generation, written aside (hidden) for now
        for index in range(late_files):
            rows = episodes(generation, 9, 1, start=100 + index)
            writer.append("episodes", rows)
            (path,) = writer.flush()
            hidden = path.with_name("." + path.name)
            path.rename(hidden)
            staged.setdefault(generation, []).append((hidden, path))
            later.setdefault(generation, []).extend((generation, 9, row["episode"]) for row in rows)
    stop, reads, failures = threading.Event(), [], []
    readers = [threading.Thread(target=_read_in_a_loop, args=(run_dir, stop, reads, failures)) for _ in range(2)]
    for reader in readers:
        reader.start()
    try:
        for generation in range(generations):
            for hidden, path in staged[generation]:
                hidden.rename(path)  # each file appears whole
            time.sleep(0.05)  # readers list the new files beside the compacted file ...
            results.compact(run_dir, generation)  # ... which now takes them, then they are deleted
    finally:
        stop.set()
        for reader in readers:
            reader.join()
    assert not failures, failures[0]
    by_generation = {g: sorted(k for k in first if k[0] == g) for g in range(generations)}
    for got in reads + [keys(results.read(run_dir, "episodes"))]:
        assert len(got) == len(set(got))  # no row twice
        for generation in range(generations):
            rows = [k for k in got if k[0] == generation]
            # before its new files appeared, after, or while they appeared (some of them) -- never twice
            assert set(by_generation[generation]) <= set(rows) <= set(by_generation[generation] + later[generation])
    assert keys(results.read(run_dir, "episodes")) == sorted(first + [k for v in later.values() for k in v])


def test_a_compacted_file_rewritten_after_the_listing_is_caught(tmp_path):
    """The moment the threads above rarely hit: a read listed a compacted file beside a new part, then the
    compaction ran again (the compacted file now holds the part, which is not deleted yet). Reading that
    listing would give the part's rows twice; read() notices and lists again."""
    run_dir = tmp_path / "run"
    _write_generations(run_dir, generations=1, members=1, rows=2)
    results.compact(run_dir, 0)
    writer = results.ResultWriter(run_dir, "run-1", "late")
    writer.append("episodes", episodes(0, 5, 2))
    (part,) = writer.flush()
    listing = table_reader._list_readable(run_dir / "episodes")
    assert part in listing.files and not table_reader._read_twice(listing)
    data = part.read_bytes()
    results.compact(run_dir, 0)
    part.write_bytes(data)  # the compaction's delete has not happened yet
    assert table_reader._read_twice(listing) and table_reader._changed(run_dir / "episodes", listing)
    assert len(results.read(run_dir, "episodes")) == 4 + 2  # each row once


def _eval_run(root, run_id, rows):
    with results.ResultWriter(root / run_id, run_id, "eval") as writer:
        writer.append("eval", rows)
    return root / run_id


def _row(method, acting, setting, episode, success=1.0):
    return {"method": method, "acting": acting, "suite": "table1", "setting": setting, "map": "20_20",
            "num_agents": 4, "num_dynamic": 2, "seed": 100 + episode, "episode": episode, "success_rate": success,
            "all_success": success == 1.0, "collision_rate": 0.0, "collisions_static": 0, "collisions_agent": 0,
            "collisions_dynamic": 0, "makespan": 30, "sum_of_costs": 90.0, "extra_time_ratio": 0.1,
            "step_time_ms": 1.0, "status": "ok", "error": None}


def test_pack_adds_up_sittings_a_method_replaces_its_own_rows_per_setting_and_an_episode_twice_is_refused(tmp_path):
    from mapper_pbt.report import ReportError, pack_eval

    packed = tmp_path / "docs"
    key = ["method", "acting", "setting", "episode"]

    def rows_of():
        frame = results.read(packed / "table1", "eval")
        frame["acting"] = frame["acting"].astype(object).where(frame["acting"].notna(), "-")
        return sorted(tuple(r) for r in frame[[*key, "success_rate"]].itertuples(index=False))

    # Sitting 1: mapper sampled and LRA*, 2 episodes. Sitting 2: mapper greedy. Both stay.
    pack_eval(_eval_run(tmp_path / "a", "t1-sampled", [
        *(_row("mapper", "sampled", "s", e, 0.5) for e in (0, 1)), *(_row("lra_star", None, "s", e) for e in (0, 1))]),
        packed)
    pack_eval(_eval_run(tmp_path / "b", "t1-greedy", [_row("mapper", "greedy", "s", e, 0.25) for e in (0, 1)]),
              packed)
    assert rows_of() == sorted([("mapper", "sampled", "s", 0, 0.5), ("mapper", "sampled", "s", 1, 0.5),
                                ("lra_star", "-", "s", 0, 1.0), ("lra_star", "-", "s", 1, 1.0),
                                ("mapper", "greedy", "s", 0, 0.25), ("mapper", "greedy", "s", 1, 0.25)])
    # Sitting 3: mapper sampled again with 3 episodes: its rows are replaced (not 2 + 3), the others stay.
    pack_eval(_eval_run(tmp_path / "c", "t1-more", [_row("mapper", "sampled", "s", e, 0.75) for e in range(3)]),
              packed)
    after = rows_of()
    assert [r for r in after if r[:2] == ("mapper", "sampled")] == [("mapper", "sampled", "s", e, 0.75)
                                                                     for e in range(3)]
    assert len(after) == 3 + 2 + 2
    # Sitting 4: an evaluation stopped part way, mapper sampled in another setting only: its rows of "s" stay.
    pack_eval(_eval_run(tmp_path / "e", "t1-part", [_row("mapper", "sampled", "t", 0, 1.0)]), packed)
    after = rows_of()
    assert [r for r in after if r[:2] == ("mapper", "sampled")] == sorted(
        [("mapper", "sampled", "s", e, 0.75) for e in range(3)] + [("mapper", "sampled", "t", 0, 1.0)])
    # Two runs in one source holding the same episode: refused, one line, and the packed rows are untouched.
    source = tmp_path / "d"
    _eval_run(source, "x", [_row("lra_star", None, "s", 0)])
    _eval_run(source, "y", [_row("lra_star", None, "s", 0)])
    with pytest.raises(ReportError, match=r"method 'lra_star' \(no acting\), setting 's', episode 0 .* more than "
                                          r"once \(runs \['x', 'y'\]\)"):
        pack_eval(source, packed)
    assert rows_of() == after


def test_a_pack_that_cannot_be_written_leaves_the_packed_rows_as_they_were():
    # A real full disk (a small tmpfs): the first pack fits, the second does not; its rows were to replace
    # LRA*'s, and they must not have been deleted first.
    import secrets

    from faults import tmpfs

    from mapper_pbt.report import pack_eval

    with tmpfs("160k") as disk, tempfile.TemporaryDirectory() as scratch:
        packed = disk / "docs"
        pack_eval(_eval_run(Path(scratch) / "a", "small", [_row("lra_star", None, "s", e) for e in range(2)]),
                  packed)
        before = results.read(packed / "table1", "eval")
        big = [{**_row("lra_star", None, "s", e), "map": secrets.token_hex(64)} for e in range(4000)]
        with pytest.raises(Exception):  # noqa: B017 - whatever the full disk raises, the rows stay
            pack_eval(_eval_run(Path(scratch) / "b", "big", big), packed)
        after = results.read(packed / "table1", "eval")
        assert after.sort_values("episode").reset_index(drop=True).equals(
            before.sort_values("episode").reset_index(drop=True))
        assert [p.name for p in packed.iterdir()] == ["table1"]  # no staging directory left behind


def test_a_swap_whose_new_rows_cannot_be_moved_in_puts_the_old_ones_back(tmp_path):
    # The last step of a pack: the old rows are moved aside (not deleted) before the new ones are renamed in; if
    # that rename fails (here: the new directory is gone), the old rows are where they were, whole.
    from mapper_pbt.analysis.pack import _swap_in

    target = tmp_path / "table1" / "eval"
    target.mkdir(parents=True)
    (target / "rows.parquet").write_bytes(b"old rows")
    with pytest.raises(FileNotFoundError):
        _swap_in(tmp_path / "missing", target, tmp_path / "aside")
    assert (target / "rows.parquet").read_bytes() == b"old rows"
    assert not (tmp_path / "aside").exists()
    new = tmp_path / "new"
    new.mkdir()
    (new / "rows.parquet").write_bytes(b"new rows")
    _swap_in(new, target, tmp_path / "aside")
    assert (target / "rows.parquet").read_bytes() == b"new rows" and not new.exists()


def test_pack_names_a_method_whose_settings_now_hold_rows_of_different_weights(tmp_path):
    # A policy trained further and evaluated again on one setting only: the packed suite then mixes two
    # policies under one name. The real CLI says so on stderr (and still packs); planners have no weights.
    import subprocess
    import sys

    old, new = "a" * 64, "b" * 64

    def pack(run_dir):
        return subprocess.run([sys.executable, "-m", "mapper_pbt.cli", "report", str(run_dir), "--pack",
                               str(tmp_path / "docs")], capture_output=True, text=True, timeout=120)

    first = pack(_eval_run(tmp_path / "a", "t1", [
        *({**_row("mapper", "sampled", s, e), "weights_digest": old} for s in ("s", "t") for e in (0, 1)),
        *(_row("lra_star", None, s, 0) for s in ("s", "t"))]))
    assert first.returncode == 0 and "note:" not in first.stderr, first.stderr
    second = pack(_eval_run(tmp_path / "b", "t1-more", [
        {**_row("mapper", "sampled", "s", e), "weights_digest": new} for e in (0, 1)]))
    assert second.returncode == 0 and "packed" in second.stdout
    notes = [line for line in second.stderr.splitlines() if line.startswith("note:")]
    assert notes == ["note: suite 'table1', mapper (sampled): rows of 2 sets of weights (aaaaaaaa in 1 setting, "
                     "bbbbbbbb in 1 setting); evaluate the other settings again to compare one policy"]
    third = pack(_eval_run(tmp_path / "c", "t1-rest", [
        {**_row("mapper", "sampled", "t", e), "weights_digest": new} for e in (0, 1)]))
    assert third.returncode == 0 and "note:" not in third.stderr  # every setting of the new weights again
