"""Object-store outages (mapper_pbt.results.storage, "Outages"): a real S3-compatible server (moto on loopback)
behind a TCP relay (servers.TcpProxy) that the test stops and starts again. An outage shorter than
run.storage_retry_s is waited out, with one warning line when it starts and one note when the store answers
again; a longer one is a StorageUnavailable (a WriteError: the run stops as for a full disk). Errors that are
not the store's (a missing file) are never retried."""

from __future__ import annotations

import re
import threading
import time

import pytest
from servers import TcpProxy, exported, moto_s3

from mapper_pbt.results import storage
from mapper_pbt.results import tables as results
from mapper_pbt.results.files import WriteError, atomic_write


@pytest.fixture(scope="module")
def relayed():
    """``(proxy, bucket)``: the store, reached only through the relay."""
    with moto_s3() as server:
        bucket = server.make_bucket("outages")
        proxy = TcpProxy(int(server.endpoint.rsplit(":", 1)[1])).start()
        try:
            with exported(dict(server.env, AWS_ENDPOINT_URL=proxy.endpoint)):
                yield proxy, bucket
        finally:
            proxy.stop()


@pytest.fixture
def limit():
    before = storage.retry_limit_s()
    yield storage.set_retry_limit
    storage.set_retry_limit(before)


def test_an_outage_shorter_than_the_limit_is_waited_out_and_said_once(relayed, limit, capsys):
    proxy, bucket = relayed
    limit(60)
    run = storage.location(f"{bucket}/short")
    atomic_write(run / "before.txt", lambda handle: handle.write(b"before"))
    writer = results.ResultWriter(run, "r", "member-0")
    proxy.stop()
    threading.Timer(3.0, proxy.start).start()
    start = time.monotonic()
    atomic_write(run / "during.txt", lambda handle: handle.write(b"during"))  # waits for the store
    writer.append("selection", [dict(generation=0, member_id=0, accumulated_return=1.0, normalized_return=0.0,
                                     p_replace=0.0, draw=0.5, replaced=False, source_member_id=0,
                                     best_member_id=0, selection_s=0.0, copy_s=0.0)])
    writer.flush()
    assert time.monotonic() - start >= 2.5
    assert (run / "before.txt").read_bytes() == b"before" and (run / "during.txt").read_bytes() == b"during"
    assert len(results.read(run, "selection")) == 1
    err = capsys.readouterr().err.splitlines()
    warnings = [line for line in err if line.startswith("warning: the object store does not answer")]
    notes = [line for line in err if line.startswith("note: the object store answers again after")]
    assert len(warnings) == 1 and len(notes) == 1, err
    assert "retrying for up to 60 s (run.storage_retry_s)" in warnings[0]


def test_an_outage_past_the_limit_is_one_named_error(relayed, limit, capsys):
    proxy, bucket = relayed
    limit(2)
    run = storage.location(f"{bucket}/long")
    proxy.stop()
    try:
        start = time.monotonic()
        with pytest.raises(WriteError) as raised:
            atomic_write(run / "never.txt", lambda handle: handle.write(b"x"))
        waited = time.monotonic() - start
    finally:
        proxy.start()
    assert isinstance(raised.value, storage.StorageUnavailable)
    message = str(raised.value)
    assert message.startswith("the object store did not answer for") and "run.storage_retry_s = 2" in message
    assert "write s3://outages/long/never.txt" in message and "\n" not in message
    assert 2 <= waited < 30, waited
    # The store is back: the next operation goes through (and says so once).
    atomic_write(run / "after.txt", lambda handle: handle.write(b"after"))
    assert (run / "after.txt").read_bytes() == b"after"
    err = capsys.readouterr().err.splitlines()
    assert sum(line.startswith("note: the object store answers again") for line in err) == 1


def test_what_the_store_answers_is_not_retried(relayed, limit):
    _, bucket = relayed
    limit(60)
    start = time.monotonic()
    with pytest.raises(FileNotFoundError):
        storage.location(f"{bucket}/absent/file.txt").read_bytes()
    assert time.monotonic() - start < 5
    assert not storage.is_transient(FileNotFoundError("x")) and not storage.is_transient(ValueError("timeout"))
    assert storage.is_transient(OSError("AWS Error NETWORK_CONNECTION during PutObject operation: curlCode: 7, "
                                        "Couldn't connect to server"))
    assert storage.is_transient(OSError("AWS Error UNKNOWN (HTTP status 503) during HeadObject operation: "
                                        "HTTP response code: 503"))


def test_a_table_read_in_an_outage_past_the_limit_stops_at_once_instead_of_listing_again(relayed, limit, capsys):
    """A results table read whose store stays away past the limit raises StorageUnavailable after its first
    listing: the reader lists a table again when its files change while read (a compaction), and it had
    taken the outage for such a change, 20 times over (a run stopped by an outage took about a minute more to
    say so). Counted by the requests the outage retried, which the note prints when the store is back."""
    proxy, bucket = relayed
    limit(1)
    run = storage.location(f"{bucket}/reads")
    writer = results.ResultWriter(run, "r", "member-0")
    writer.append("selection", [dict(generation=0, member_id=0, accumulated_return=1.0, normalized_return=0.0,
                                     p_replace=0.0, draw=0.5, replaced=False, source_member_id=0,
                                     best_member_id=0, selection_s=0.0, copy_s=0.0)])
    writer.flush()
    capsys.readouterr()
    proxy.stop()
    try:
        with pytest.raises(storage.StorageUnavailable, match=r"^the object store did not answer for .*"
                                                             r"run\.storage_retry_s = 1\): list s3://outages/reads"):
            results.read(run, "selection")
    finally:
        proxy.start()
    assert len(results.read(run, "selection")) == 1  # the store back: the first request ends the outage
    err = capsys.readouterr().err
    retried = re.search(r"note: the object store answers again after [\d.]+ s \((\d+) requests retried\)", err)
    # within the 1 s limit a request is asked again a few times (0.25 s, then 0.5 s apart); listing again after
    # the limit asked once more per attempt (20 attempts, each with its own listings)
    assert retried and int(retried[1]) <= 6, err


def test_a_checkpoint_read_in_an_outage_past_the_limit_is_the_outage_not_a_damaged_checkpoint(relayed, limit,
                                                                                             monkeypatch):
    """A checkpoint file that exists but cannot be read because the store went away past the limit is
    StorageUnavailable (the run stops with the outage's one-line error and its --resume command), not a
    CheckpointError ("unreadable", "cannot load": a damaged file): the newest complete generation's marker and a
    state file. The outage starts right after the store answered that the file is there (the relay stopped then).
    (A restarted member's replay of a replacement lets it through the same way; not tested here.)"""
    from mapper_pbt.learning import checkpoint
    from mapper_pbt.results.run_dir import RunDir

    proxy, bucket = relayed
    limit(1)
    run = storage.location(f"{bucket}/checkpoints")
    state = checkpoint.save_state(run / "state.pt", {"counters": {"episodes": 3}})
    atomic_write(RunDir.of(run).latest, lambda handle: handle.write(b'{"generation": 4, "member_ids": [0]}'))
    assert checkpoint.latest_complete(run) == 4 and checkpoint.load_state(state)["counters"]["episodes"] == 3
    answered = storage.RemotePath.is_file

    def is_file_then_outage(self):
        there = answered(self)
        proxy.stop()
        return there

    monkeypatch.setattr(storage.RemotePath, "is_file", is_file_then_outage)
    for read in (lambda: checkpoint.latest_complete(run), lambda: checkpoint.load_state(state)):
        try:
            with pytest.raises(storage.StorageUnavailable, match=r"^the object store did not answer for "):
                read()
        finally:
            proxy.start()
