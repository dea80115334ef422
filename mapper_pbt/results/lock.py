"""One run at a time per run directory: a lease file ``<run_dir>/lock.json`` with its owner's pid and host.

    lock = RunLock(run_dir)
    note = lock.acquire()    # raises LockError while a live run holds it; takes over a dead run's lock
    ...                      # the run; a thread renews the lease every renew_s
    lock.release()           # removes the file if it is still ours

A lease rather than ``flock``: it needs nothing from the file system but exclusive create (``O_EXCL``) and
rename, so it works on NFS and on the mounted object storage of a cluster, where advisory locks are not
shared between hosts. The holder is live when it runs on this host and its pid is alive (with the same
process start time, so a reused pid does not count), or, for another host, when it renewed the lease within
``stale_after_s``. A stale lease is taken over by renaming it away (one taker wins the rename) and checking
that the renamed file is the stale one, then creating a fresh one exclusively.

On object storage (``--output s3://...``) there is no exclusive create and no rename, so the rule is weaker
and says so: a taker reads the lease; when it is absent or stale it uploads its own record, waits
``settle_s`` (2 s) and reads it back, and holds the lease only if the record read back is its own (a
store with read-after-write consistency, as S3 has been since 2020, returns the last completed upload).
Two takers that race both upload, and only the later one reads its own record back; the earlier one then
sees a live lease and is refused. The rule fails only when a taker stalls for more than ``settle_s``
between its read and its upload, and the lease renewals (every 30 s) detect that afterwards: a holder
whose record has been replaced stops renewing, and the run that lost the lease is told at its end.
"""

from __future__ import annotations

import json
import os
import socket
import threading
import time
import uuid
from pathlib import Path
from typing import Any

from ..errors import MapperError
from .files import atomic_write, make_dirs, write_error
from .run_dir import LEASE_NAME, RunDir, RunDirLike

LOCK_NAME = LEASE_NAME  # <run_dir>/lock.json (RunDir.lease)


class LockError(MapperError, RuntimeError):
    """The run directory is in use by a live run."""


def _start_time(pid: int) -> str | None:
    # Field 22 of /proc/<pid>/stat: the process start time in clock ticks since boot (Linux only).
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[-1].split()[19]


def _pid_alive(pid: int, start_time: str | None) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # someone else's process: alive
    return start_time is None or _start_time(pid) in (None, start_time)


class RunLock:
    """The lease of one run directory (module doc)."""

    def __init__(self, run_dir: RunDirLike, renew_s: float = 30.0,
                 stale_after_s: float = 300.0, settle_s: float = 2.0) -> None:
        self.run_dir = RunDir.of(run_dir)
        self.settle_s = settle_s
        self.path = self.run_dir.lease
        self.renew_s = renew_s
        self.stale_after_s = stale_after_s
        self.token = uuid.uuid4().hex
        self._record = {"pid": os.getpid(), "host": socket.gethostname(), "token": self.token,
                        "start_time": _start_time(os.getpid()), "acquired": time.time()}
        self._stop = threading.Event()
        self._renewer: threading.Thread | None = None
        self.held = False

    def __enter__(self) -> RunLock:
        self.acquire()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.release()

    def _content(self) -> bytes:
        return json.dumps({**self._record, "renewed": time.time()}).encode()

    def _read(self, path: Any) -> dict[str, Any] | None:
        try:
            record = json.loads(path.read_bytes())
        except FileNotFoundError:
            return None
        except (OSError, ValueError):
            return {}  # being written, or garbage: judged by its age below
        return record if isinstance(record, dict) else {}

    def _live(self, record: dict[str, Any]) -> bool:
        if record.get("host") == socket.gethostname() and isinstance(record.get("pid"), int):
            return _pid_alive(record["pid"], record.get("start_time"))
        renewed = record.get("renewed")
        if not isinstance(renewed, int | float):
            try:
                renewed = self.path.stat().st_mtime
            except OSError:
                return False
        return time.time() - renewed < self.stale_after_s

    def _describe(self, record: dict[str, Any]) -> str:
        since = record.get("acquired")
        when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(since)) if isinstance(since, int | float) else "?"
        return f"pid {record.get('pid', '?')} on host {record.get('host', '?')} (since {when})"

    def _start_renewing(self) -> None:
        self.held = True
        self._renewer = threading.Thread(target=self._renew, name="run-lock", daemon=True)
        self._renewer.start()

    def _refuse(self, record: dict[str, Any]) -> LockError:
        other_host = record.get("host") != socket.gethostname()
        renewed = record.get("renewed")
        # A holder on another host may be gone with its machine (a lost head node): say when its lease lapses.
        lapse = ""
        if other_host and isinstance(renewed, int | float):
            left = max(0.0, self.stale_after_s - (time.time() - renewed))
            lapse = (f"; if that host is gone, its lease lapses {left:.0f} s from now (renewed "
                     f"{time.time() - renewed:.0f} s ago; taken over after {self.stale_after_s:g} s without renewal)")
        return LockError(f"run directory {str(self.run_dir)!r} is in use by {self._describe(record)} "
                         f"(lease {str(self.path)!r}); expected one run at a time: wait for it to end or "
                         f"stop it first{lapse}")

    def _acquire_object_store(self) -> str | None:
        # Upload, settle, read back (module doc): the weaker rule of a store without exclusive create.
        note = None
        for _ in range(3):
            record = self._read(self.path)
            if record is not None and self._live(record):
                raise self._refuse(record)
            if record is not None:
                note = f"took over the lease of a run that is gone ({self._describe(record)})"
            atomic_write(self.path, lambda handle: handle.write(self._content()))
            time.sleep(self.settle_s)
            current = self._read(self.path)
            if current and current.get("token") == self.token:
                self._start_renewing()
                return note
        raise LockError(f"run directory {str(self.run_dir)!r}: lease {str(self.path)!r} keeps changing hands; "
                        "expected one run at a time")

    def acquire(self) -> str | None:
        """Take the lease; returns a note when it took over a dead run's lease, else None."""
        if self.run_dir.is_remote:
            return self._acquire_object_store()
        make_dirs(self.run_dir.root)
        note = None
        for _ in range(3):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                pass
            except OSError as error:
                raise write_error(self.path, error) from None
            else:
                try:
                    os.write(fd, self._content())
                    os.fsync(fd)
                except OSError as error:
                    os.close(fd)
                    self.path.unlink(missing_ok=True)
                    raise write_error(self.path, error) from None
                os.close(fd)
                self._start_renewing()
                return note
            record = self._read(self.path)
            if record is None:
                continue  # released meanwhile
            if self._live(record):
                raise self._refuse(record)
            grave = self.path.with_name(f".{LOCK_NAME}.stale-{uuid.uuid4().hex}")
            try:
                os.rename(self.path, grave)
            except FileNotFoundError:
                continue  # another taker won the rename
            except OSError as error:
                raise write_error(self.path, error) from None
            taken = self._read(grave)
            if taken != record:  # a fresh lease replaced the stale one between our read and the rename
                try:
                    os.link(grave, self.path)
                except OSError:
                    pass
                grave.unlink(missing_ok=True)
                continue
            grave.unlink(missing_ok=True)
            note = f"took over the lease of a run that is gone ({self._describe(record)})"
        raise LockError(f"run directory {str(self.run_dir)!r}: lease {str(self.path)!r} keeps changing hands; "
                        "expected one run at a time")

    def _renew(self) -> None:
        while not self._stop.wait(self.renew_s):
            current = self._read(self.path)
            if not current or current.get("token") != self.token:
                return  # taken over (we were judged dead): leave it to its new owner
            try:
                atomic_write(self.path, lambda handle: handle.write(self._content()))
            except MapperError:
                pass  # a full disk: the run's own writes report it

    def release(self) -> None:
        """Stop renewing and remove the lease if it is still ours."""
        self._stop.set()
        if self._renewer is not None:
            self._renewer.join(timeout=5)
        if self.held:
            current = self._read(self.path)
            if current and current.get("token") == self.token:
                try:
                    self.path.unlink()
                except OSError:
                    pass  # a read-only or full disk at the end: the next run takes the stale lease over
            self.held = False
