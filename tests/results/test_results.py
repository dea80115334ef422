"""The Parquet results tables: schemas, validation, layout, atomic files, reading back, resume."""

import datetime as dt
import json
import shutil

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from mapper_pbt.errors import MapperError
from mapper_pbt.population.selection import select
from mapper_pbt.results.tables import (
    TABLES,
    ResultsError,
    ResultWriter,
    completed_generations,
    empty_frame,
    generations,
    read,
    truncate_after,
)


def episode(generation=0, member_id=0, number=0, **extra):
    row = {"stage": "stage1", "generation": generation, "member_id": member_id, "episode": number,
           "return": -3.5, "success_rate": 0.75, "all_success": False, "collision_rate": 0.25, "steps": 40,
           "env_steps": 160 * (number + 1), "wall_time_s": 1.5}
    row.update(extra)
    return row


def update(generation=0, member_id=0, number=0):
    return {"generation": generation, "member_id": member_id, "update": number, "policy_loss": 0.1,
            "value_loss": 2.0, "entropy": 2.1, "grad_norm": 0.4, "samples_per_s": 5000.0}


def selection_rows(generation, returns):
    rows = select(returns, 2.0, np.random.default_rng(generation)).to_rows()
    return [{**r, "generation": generation, "selection_s": 0.001, "copy_s": 0.01} for r in rows]


def eval_row(setting="20_20 a=4 d=10", seed=0, status="ok", **extra):
    row = {"method": "mapper", "suite": "paper", "setting": setting, "map": "20_20", "num_agents": 4,
           "num_dynamic": 10, "seed": seed, "episode": 0, "success_rate": 1.0, "all_success": True,
           "collision_rate": 0.0, "collisions_static": 0, "collisions_agent": 0, "collisions_dynamic": 0,
           "makespan": 31, "sum_of_costs": 100.5, "extra_time_ratio": 0.1, "step_time_ms": 2.5,
           "status": status, "error": None}
    row.update(extra)
    return row


def test_layout_is_hive_partitioned_by_generation_with_writer_named_files(tmp_path):
    with ResultWriter(tmp_path, "run-1", writer_id="member3") as writer:
        writer.append("episodes", [episode(0, 3, 0), episode(0, 3, 1), episode(2, 3, 2)])
        writer.append("updates", [update(0, 3, 0)])
    assert sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*") if p.is_file()) == [
        "episodes/generation=0/part-member3-000000.parquet",
        "episodes/generation=2/part-member3-000000.parquet",
        "updates/generation=0/part-member3-000000.parquet",
    ]


def test_read_back_with_schema_dtypes_in_key_order(tmp_path):
    writer = ResultWriter(tmp_path, "run-1", writer_id="a")
    writer.append("episodes", [episode(1, 1, 5, map="20_20", makespan=None), episode(0, 2, 0)])
    writer.flush()
    writer.append("episodes", [episode(0, 0, 0, reached_goal=3, makespan=17)])
    writer.flush()
    frame = read(tmp_path, "episodes")
    assert list(frame.columns) == TABLES["episodes"].column_names
    assert frame[["generation", "member_id", "episode"]].values.tolist() == [[0, 0, 0], [0, 2, 0], [1, 1, 5]]
    assert frame["generation"].dtype == np.int64 and not isinstance(frame["generation"].dtype,
                                                                       pd.CategoricalDtype)
    assert frame["return"].dtype == np.float64 and frame["all_success"].dtype == np.bool_
    assert frame["makespan"].dtype == "Int64" and frame["makespan"].isna().sum() == 2
    assert frame["makespan"].iloc[0] == 17
    assert pd.api.types.is_string_dtype(frame["run_id"]) and set(frame["run_id"]) == {"run-1"}
    assert frame["map"].isna().tolist() == [True, True, False]


def test_pandas_read_parquet_reads_the_directory_directly(tmp_path):
    with ResultWriter(tmp_path, "run-1") as writer:
        writer.append("episodes", [episode(0, 0, 0), episode(3, 1, 1)])
        writer.append("eval", [eval_row("x/y = 1"), eval_row("plain", seed=1)])
    frame = pd.read_parquet(tmp_path / "episodes")
    assert len(frame) == 2 and sorted(frame["generation"].astype(int)) == [0, 3]
    evaluated = pd.read_parquet(tmp_path / "eval")
    assert sorted(evaluated["setting"].astype(str)) == ["plain", "x/y = 1"]  # url-quoted on disk, decoded


def test_eval_is_partitioned_by_setting_and_reads_as_strings(tmp_path):
    with ResultWriter(tmp_path, "run-1") as writer:
        writer.append("eval", [eval_row("a b"), eval_row("a b", seed=1),
                               eval_row("c", status="error", error="boom", success_rate=None,
                                        all_success=None, makespan=None)])
    assert sorted(p.name for p in (tmp_path / "eval").iterdir()) == ["setting=a%20b", "setting=c"]
    frame = read(tmp_path, "eval")
    assert frame["setting"].tolist() == ["a b", "a b", "c"]
    assert not isinstance(frame["setting"].dtype, pd.CategoricalDtype)
    assert frame["all_success"].dtype == "boolean"
    assert frame["all_success"].isna().tolist() == [False, False, True]
    assert frame.loc[2, "error"] == "boom" and pd.isna(frame.loc[0, "error"])


def test_empty_tables_read_as_empty_frames_with_the_columns(tmp_path):
    for table in TABLES:
        frame = read(tmp_path, table)
        assert frame.empty and list(frame.columns) == TABLES[table].column_names
    assert read(tmp_path, "episodes")["generation"].dtype == np.int64
    assert empty_frame("selection")["replaced"].dtype == np.bool_


@pytest.mark.parametrize("row, column", [
    ({k: v for k, v in episode().items() if k != "success_rate"}, "success_rate"),
    (episode(steps=40.0), "steps"),
    (episode(steps=True), "steps"),
    (episode(all_success=1), "all_success"),
    (episode(stage=3), "stage"),
    (episode(**{"return": "high"}), "return"),
    (episode(**{"return": None}), "return"),
    (episode(colour="red"), "colour"),
])
def test_bad_rows_name_table_column_and_value(tmp_path, row, column):
    writer = ResultWriter(tmp_path, "run-1")
    with pytest.raises(ResultsError, match=f"episodes.*{column}") as caught:
        writer.append("episodes", [row])
    assert isinstance(caught.value, MapperError)
    if column in row:
        assert repr(row[column]) in str(caught.value)
    assert writer.flush() == []  # nothing of a rejected batch is buffered


def test_numpy_scalars_are_accepted_and_a_foreign_run_id_is_not(tmp_path):
    writer = ResultWriter(tmp_path, "run-1")
    writer.append("episodes", [episode(np.int64(1), np.int32(2), 0, steps=np.int64(9),
                                       success_rate=np.float32(0.5), all_success=np.bool_(True))])
    with pytest.raises(ResultsError, match="run_id"):
        writer.append("episodes", [episode(run_id="other")])
    with pytest.raises(ResultsError, match="unknown"):
        writer.append("nope", [{}])
    writer.flush()
    frame = read(tmp_path, "episodes")
    assert frame.loc[0, "steps"] == 9 and bool(frame.loc[0, "all_success"])


def test_selection_rows_round_trip(tmp_path):
    with ResultWriter(tmp_path, "run-1", "coordinator") as writer:
        writer.append("selection", selection_rows(0, [1.0, 5.0, 2.0]) + selection_rows(1, {0: 3.0, 2: 1.0}))
    frame = read(tmp_path, "selection")
    assert frame[["generation", "member_id"]].values.tolist() == [[0, 0], [0, 1], [0, 2], [1, 0], [1, 2]]
    assert frame["replaced"].dtype == np.bool_ and (frame["best_member_id"] == [1, 1, 1, 0, 0]).all()
    assert completed_generations(tmp_path) == {0, 1}


def test_a_second_writer_and_a_restarted_writer_never_overwrite(tmp_path):
    for writer_id in ("member0", "member1", "member0"):
        with ResultWriter(tmp_path, "run-1", writer_id) as writer:
            writer.append("updates", [update(0, int(writer_id[-1]), 0)])
    names = sorted(p.name for p in (tmp_path / "updates" / "generation=0").iterdir())
    assert names == ["part-member0-000000.parquet", "part-member0-000001.parquet",
                     "part-member1-000000.parquet"]
    assert len(read(tmp_path, "updates")) == 3


def test_files_appear_only_complete(tmp_path, monkeypatch):
    """A crash inside the Parquet write leaves no visible file behind (and no temporary either)."""
    import pyarrow.parquet as pq

    writer = ResultWriter(tmp_path, "run-1")
    writer.append("episodes", [episode()])
    writer.flush()

    def broken(table, handle):
        handle.write(b"PAR1 half a file")
        raise OSError("disk full")

    monkeypatch.setattr(pq, "write_table", broken)
    writer.append("episodes", [episode(number=1)])
    with pytest.raises(OSError):
        writer.flush()
    files = sorted(p.name for p in (tmp_path / "episodes" / "generation=0").iterdir())
    assert files == ["part-driver-000000.parquet"]
    assert len(read(tmp_path, "episodes")) == 1


def test_hidden_files_are_ignored_by_both_readers(tmp_path):
    with ResultWriter(tmp_path, "run-1") as writer:
        writer.append("episodes", [episode()])
    (tmp_path / "episodes" / "generation=0" / ".part-driver-000001.parquet.abc.tmp").write_bytes(b"PAR1 junk")
    # a partition caught between truncate_after's rename and its delete
    removed = tmp_path / "episodes" / ".removed-generation=0-abc"
    shutil.copytree(tmp_path / "episodes" / "generation=0", removed)
    assert len(read(tmp_path, "episodes")) == 1
    assert len(pd.read_parquet(tmp_path / "episodes")) == 1


def test_files_from_before_an_optional_column_existed_read_it_as_null(tmp_path):
    directory = tmp_path / "updates" / "generation=4"
    directory.mkdir(parents=True)
    old = {k: [v] for k, v in update(4, 1, 0).items() if k != "generation"}
    pq.write_table(pa.table({"run_id": ["run-1"], **old}), directory / "part-old-000000.parquet")
    with ResultWriter(tmp_path, "run-1") as writer:
        writer.append("updates", [{**update(4, 0, 0), "samples": 1280}])
    frame = read(tmp_path, "updates")
    assert frame["member_id"].tolist() == [0, 1]
    assert frame["samples"].tolist()[0] == 1280 and pd.isna(frame["samples"].iloc[1])
    assert (frame["generation"] == 4).all()


def test_truncate_after_removes_later_generations_so_no_row_is_written_twice(tmp_path):
    writer = ResultWriter(tmp_path, "run-1")
    for generation in range(4):
        writer.append("episodes", [episode(generation, 0, generation)])
        writer.append("updates", [update(generation, 0, generation)])
        writer.append("selection", selection_rows(generation, [1.0, 2.0]))
        writer.flush()
    writer.append("episodes", [episode(3, 1, 99)])  # buffered, not yet flushed
    removed = writer.truncate_after(1)
    assert len(removed) == 6
    assert completed_generations(tmp_path) == {0, 1}
    assert generations(tmp_path, "episodes") == {0, 1} == generations(tmp_path, "updates")
    assert writer.flush() == []  # the buffered generation-3 row went too
    # the resumed run writes generations 2 and 3 again: exactly one row each
    writer.append("episodes", [episode(2, 0, 2), episode(3, 0, 3)])
    writer.flush()
    assert read(tmp_path, "episodes")["generation"].tolist() == [0, 1, 2, 3]
    assert truncate_after(tmp_path, 10) == []
    assert not any(p.name.startswith(".") for p in (tmp_path / "episodes").iterdir())


def test_manifest_is_one_row_rewritten_in_place(tmp_path):
    writer = ResultWriter(tmp_path, "run-1")
    start = dt.datetime(2024, 5, 1, 12, 0, tzinfo=dt.UTC)
    writer.write_manifest({"a2c": {"lr": 3e-4}}, start_time=start, git_revision="abc123")
    first = read(tmp_path, "run")
    assert len(first) == 1 and first.loc[0, "status"] == "running" and pd.isna(first.loc[0, "end_time"])
    assert json.loads(first.loc[0, "config_json"]) == {"a2c": {"lr": 3e-4}}
    assert "numpy" in json.loads(first.loc[0, "package_versions_json"])
    end = dt.datetime(2024, 5, 1, 14, 0, tzinfo=dt.timezone(dt.timedelta(hours=2)))  # == 12:00 UTC
    writer.write_manifest("{}", start_time=start, end_time=end, status="completed")
    final = read(tmp_path, "run")
    assert len(final) == 1 and final.loc[0, "status"] == "completed"
    assert final.loc[0, "end_time"] == pd.Timestamp("2024-05-01 12:00", tz="UTC")
    assert pd.isna(final.loc[0, "git_revision"])
    assert len(pd.read_parquet(tmp_path / "run")) == 1
    with pytest.raises(ResultsError, match="start_time"):
        writer.write_manifest("{}", start_time=dt.datetime(2024, 5, 1))  # naive: ambiguous


def test_writer_id_must_be_a_plain_name(tmp_path):
    for bad in ("", ".hidden", "a/b", "x y"):
        with pytest.raises(ResultsError, match="writer_id"):
            ResultWriter(tmp_path, "run-1", writer_id=bad)


def test_buffers_flush_on_their_own_when_full(tmp_path):
    writer = ResultWriter(tmp_path, "run-1", flush_rows=2)
    writer.append("episodes", [episode(0, 0, i) for i in range(5)])
    assert len(read(tmp_path, "episodes")) == 4
    writer.flush()
    assert len(read(tmp_path, "episodes")) == 5


def test_a_corrupt_part_file_is_named_by_read_and_check_files(tmp_path):
    from mapper_pbt.results.tables import check_files

    with ResultWriter(tmp_path, "run", "member-0") as writer:
        writer.append("episodes", [episode(generation=g, number=g) for g in (0, 1)])
    bad = tmp_path / "episodes" / "generation=1" / "part-member-9-000000.parquet"
    bad.write_bytes(b"PAR1 this is not parquet at all")
    with pytest.raises(ResultsError, match=r"results file '.*generation=1/part-member-9-000000\.parquet': not "
                                           r"readable Parquet"):
        read(tmp_path, "episodes")
    with pytest.raises(ResultsError, match="part-member-9"):
        check_files(tmp_path)
    assert check_files(tmp_path, up_to=0) == 1  # generation 1 is not kept by a resume from 0
    bad.unlink()
    assert len(read(tmp_path, "episodes")) == 2
