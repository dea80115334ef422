"""Checkpoints: weights-only round trips, atomic files, completeness marker, pruning, a real resume."""

import json

import numpy as np
import pytest
import torch

from mapper_pbt.config import A2CConfig, ModelConfig
from mapper_pbt.learning.checkpoint import (
    CheckpointError,
    checkpoint_generations,
    coordinator_path,
    latest_complete,
    load_coordinator,
    load_member,
    mark_complete,
    member_path,
    prune,
    rng_from_state,
    save_coordinator,
    save_member,
)
from mapper_pbt.learning.learner import A2CLearner, RolloutBatch

SHAPE = (3, 7, 7)  # a small view keeps these tests fast; the format does not depend on it


def batch(rng, horizon=4, width=6):
    return RolloutBatch(
        images=rng.standard_normal((horizon, width, *SHAPE)).astype(np.float32),
        vectors=rng.standard_normal((horizon, width, 3)).astype(np.float32),
        actions=rng.integers(0, 9, (horizon, width)),
        rewards=rng.standard_normal((horizon, width)).astype(np.float32),
        dones=rng.random((horizon, width)) < 0.2, active=np.ones((horizon, width), bool),
        bootstrap_images=rng.standard_normal((width, *SHAPE)).astype(np.float32),
        bootstrap_vectors=rng.standard_normal((width, 3)).astype(np.float32),
        bootstrap_active=np.ones(width, bool))


def member_state(learner, rng, episodes=50):
    return {"learner": learner.state_dict(), "rng": rng.bit_generator.state,
            "counters": {"episodes": episodes, "updates": learner.updates, "env_steps": 12_345}}


def test_member_round_trip_loads_with_weights_only_and_resumes_identically(tmp_path):
    rng = np.random.default_rng(2024)
    learner = A2CLearner(ModelConfig(), A2CConfig(), SHAPE, seed=0)
    learner.update(batch(rng))
    path = save_member(tmp_path, 3, 1, member_state(learner, rng))
    assert path == tmp_path / "checkpoints" / "generation=3" / "member_1.pt"
    raw = torch.load(path, weights_only=True)  # the contract: loadable without unpickling code
    assert set(raw) == {"learner", "rng", "counters"}

    state = load_member(tmp_path, 3, 1)
    assert state["counters"] == {"episodes": 50, "updates": 1, "env_steps": 12_345}
    restored_rng = rng_from_state(state["rng"])
    restored = A2CLearner(ModelConfig(), A2CConfig(), SHAPE, seed=99)
    restored.load_state_dict(state["learner"])
    # the original and the restored member go on identically: same draws, same updates
    for _ in range(2):
        a, b = batch(rng), batch(restored_rng)
        np.testing.assert_array_equal(a.images, b.images)
        assert learner.update(a)["policy_loss"] == restored.update(b)["policy_loss"]
    for key, value in learner.get_weights().items():
        np.testing.assert_array_equal(value, restored.get_weights()[key])


def test_big_ints_and_numpy_values_survive_weights_only(tmp_path):
    pcg = np.random.default_rng(7).bit_generator.state
    assert pcg["state"]["state"] > 2**64  # a 128-bit Python int
    mt = np.random.Generator(np.random.MT19937(7))
    mt.random(3)
    state = {"pcg": pcg, "mt": mt.bit_generator.state, "scalar": np.float64(0.5),
             "array": np.arange(6, dtype=np.int64).reshape(2, 3), "odd": np.array([1, 2], dtype=np.uint32),
             "nested": [(1, "a"), {"k": None}]}
    save_coordinator(tmp_path, 0, state)
    torch.load(coordinator_path(tmp_path, 0), weights_only=True)
    loaded = load_coordinator(tmp_path, 0)
    assert loaded["pcg"] == pcg
    assert rng_from_state(loaded["mt"]).random() == mt.random()
    assert loaded["scalar"] == 0.5 and isinstance(loaded["scalar"], float)
    np.testing.assert_array_equal(loaded["array"], state["array"])
    assert loaded["odd"].dtype == np.uint32 and loaded["odd"].tolist() == [1, 2]
    assert loaded["nested"] == [(1, "a"), {"k": None}]


def test_files_are_atomic(tmp_path, monkeypatch):
    save_member(tmp_path, 0, 0, {"counters": {"episodes": 1}})

    def broken(obj, handle):
        handle.write(b"half a checkpoint")
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", broken)
    with pytest.raises(OSError):
        save_member(tmp_path, 0, 0, {"counters": {"episodes": 2}})
    monkeypatch.undo()
    assert load_member(tmp_path, 0, 0)["counters"]["episodes"] == 1
    assert [p.name for p in member_path(tmp_path, 0, 0).parent.iterdir()] == ["member_0.pt"]


def test_mark_complete_needs_every_file(tmp_path):
    assert latest_complete(tmp_path) is None
    for member in (0, 1):
        save_member(tmp_path, 0, member, {"x": member})
    save_coordinator(tmp_path, 0, {"generation": 0})
    mark_complete(tmp_path, 0, [0, 1])
    assert latest_complete(tmp_path) == 0

    save_member(tmp_path, 1, 0, {"x": 0})
    with pytest.raises(CheckpointError, match=r"member_1\.pt.*coordinator\.pt"):
        mark_complete(tmp_path, 1, [0, 1])
    assert latest_complete(tmp_path) == 0  # unchanged
    save_member(tmp_path, 1, 1, {"x": 1})
    save_coordinator(tmp_path, 1, {})
    mark_complete(tmp_path, 1, [1, 0])
    assert latest_complete(tmp_path) == 1
    assert json.loads((tmp_path / "checkpoints" / "latest.json").read_text())["member_ids"] == [0, 1]


def test_prune_keeps_the_newest_complete_and_anything_in_progress(tmp_path):
    for generation in range(5):
        save_member(tmp_path, generation, 0, {})
        save_coordinator(tmp_path, generation, {})
        if generation < 4:  # generation 4 is still being written
            mark_complete(tmp_path, generation, [0])
    assert prune(tmp_path, keep=2) == [0, 1]
    assert checkpoint_generations(tmp_path) == [2, 3, 4]
    assert prune(tmp_path, keep=2) == []
    assert load_member(tmp_path, 3, 0) == {}
    with pytest.raises(CheckpointError, match="keep"):
        prune(tmp_path, keep=0)


def test_prune_does_nothing_before_the_first_complete_generation(tmp_path):
    save_member(tmp_path, 0, 0, {})
    assert prune(tmp_path, keep=1) == [] and checkpoint_generations(tmp_path) == [0]


def test_missing_and_corrupt_checkpoints_are_named(tmp_path):
    with pytest.raises(CheckpointError, match="no such file"):
        load_member(tmp_path, 0, 5)
    path = member_path(tmp_path, 0, 5)
    path.parent.mkdir(parents=True)
    path.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="cannot load"):
        load_member(tmp_path, 0, 5)
    (tmp_path / "checkpoints" / "latest.json").write_text("{")
    with pytest.raises(CheckpointError, match="latest.json"):
        latest_complete(tmp_path)


def test_code_in_a_checkpoint_is_refused(tmp_path):
    """weights_only: an object that would run code on unpickling is rejected, not executed."""
    path = member_path(tmp_path, 0, 0)
    path.parent.mkdir(parents=True)
    torch.save({"danger": np.random.default_rng(0)}, path)  # pickles a numpy Generator (a class)
    with pytest.raises(CheckpointError, match="cannot load"):
        load_member(tmp_path, 0, 0)


def test_prune_never_removes_a_members_newest_checkpoint(tmp_path):
    """Member 1 is left out of generations 2..4: its checkpoint of generation 1 survives every prune."""
    for generation in range(5):
        members = [0, 1] if generation < 2 else [0]
        for member in members:
            save_member(tmp_path, generation, member, {"g": generation})
        save_coordinator(tmp_path, generation, {})
        mark_complete(tmp_path, generation, members)
        prune(tmp_path, keep=2)
    assert checkpoint_generations(tmp_path) == [1, 3, 4]
    assert load_member(tmp_path, 1, 1) == {"g": 1}


def test_binary_latest_json_is_a_named_error(tmp_path):
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "latest.json").write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe")
    with pytest.raises(CheckpointError, match=r"latest\.json.*unreadable \(UnicodeDecodeError"):
        latest_complete(tmp_path)


def test_check_resumable_names_the_bad_file_and_lists_fallbacks(tmp_path):
    from mapper_pbt.learning.checkpoint import check_resumable

    for generation in (0, 1):
        members = [0, 1, 2] if generation == 0 else [0, 1]  # member 2 was left out of generation 1
        for member in members:
            save_member(tmp_path, generation, member, {"g": generation})
        save_coordinator(tmp_path, generation, {})
        mark_complete(tmp_path, generation, members)
    assert check_resumable(tmp_path, range(4)) == (1, {2: 0, 3: -1})
    path = member_path(tmp_path, 1, 1)
    path.write_bytes(path.read_bytes()[:100])  # truncated
    with pytest.raises(CheckpointError, match=r"member_1\.pt.*cannot load"):
        check_resumable(tmp_path, range(3))
    path.unlink()
    with pytest.raises(CheckpointError, match=r"member_1\.pt.*no such file"):
        check_resumable(tmp_path, range(3))
    coordinator_path(tmp_path, 1).write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match=r"coordinator\.pt.*cannot load"):
        check_resumable(tmp_path, range(3))


def test_a_full_disk_is_a_named_write_error_and_the_old_checkpoint_stays(small_tmpfs):
    """A real 256 KiB tmpfs: the second, bigger checkpoint does not fit."""
    from mapper_pbt.results.files import WriteError

    save_member(small_tmpfs, 0, 0, {"counters": {"episodes": 1}})
    with pytest.raises(WriteError, match=r"cannot write '.*member_0\.pt': No space left on device"):
        save_member(small_tmpfs, 0, 0, {"blob": np.zeros(1_000_000)})
    assert load_member(small_tmpfs, 0, 0)["counters"]["episodes"] == 1
    assert [p.name for p in member_path(small_tmpfs, 0, 0).parent.iterdir()] == ["member_0.pt"]
