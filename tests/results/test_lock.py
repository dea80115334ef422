"""The run directory's lease: a live holder (a real other process) refuses a second taker; a dead one's lease
is taken over; a lease from another host counts until it is not renewed."""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import time

import pytest

from mapper_pbt.results.lock import LOCK_NAME, LockError, RunLock

HOLD = """
import sys, time
from mapper_pbt.results.lock import RunLock
lock = RunLock(sys.argv[1]); lock.acquire(); print("held", flush=True); time.sleep(600)
"""


@pytest.mark.subprocess
def test_a_live_holder_refuses_and_a_dead_ones_lease_is_taken_over(tmp_path):
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(tmp_path)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        record = json.loads((tmp_path / LOCK_NAME).read_text())
        assert record["pid"] == holder.pid and record["host"] == socket.gethostname()
        with pytest.raises(LockError, match=rf"in use by pid {holder.pid} on host .*one run at a time"):
            RunLock(tmp_path).acquire()
    finally:
        holder.kill()
        holder.wait()
    lock = RunLock(tmp_path)
    note = lock.acquire()
    assert note is not None and f"pid {holder.pid}" in note and "gone" in note
    assert json.loads((tmp_path / LOCK_NAME).read_text())["pid"] == os.getpid()
    with pytest.raises(LockError):
        RunLock(tmp_path).acquire()  # ours now, and we are alive
    lock.release()
    assert not (tmp_path / LOCK_NAME).exists()
    with RunLock(tmp_path) as again:
        assert again.held


def test_another_hosts_lease_counts_until_it_goes_stale(tmp_path):
    record = {"pid": 1, "host": "some-other-node", "token": "x", "acquired": time.time(),
              "renewed": time.time() - 100}
    (tmp_path / LOCK_NAME).write_text(json.dumps(record))
    with pytest.raises(LockError, match="some-other-node") as refused:
        RunLock(tmp_path, stale_after_s=300).acquire()
    # A host that is gone (a lost head node) cannot be stopped: the line says when its lease lapses.
    lapse = re.search(r"if that host is gone, its lease lapses (\d+) s from now \(renewed (\d+) s ago; taken over "
                      r"after 300 s without renewal\)$", str(refused.value))
    assert lapse and 195 <= int(lapse.group(1)) <= 200 and 100 <= int(lapse.group(2)) <= 105, str(refused.value)
    record["renewed"] = time.time() - 3600
    (tmp_path / LOCK_NAME).write_text(json.dumps(record))
    lock = RunLock(tmp_path, stale_after_s=300)
    assert "some-other-node" in lock.acquire()
    lock.release()
