"""Atomic file writes: every result, checkpoint and picture is written to a hidden temporary name beside its
target, synced, and renamed over it (then the directory is synced), so a reader (or a crash) never sees a
half-written file. A write that fails (disk full, permission, read-only file system) raises
:class:`WriteError` naming the path and the cause.

On object storage (a :class:`~mapper_pbt.results.storage.RemotePath`) the content is built in memory and uploaded
in one request: the object appears whole when the upload completes, which is the same guarantee."""

from __future__ import annotations

import errno
import io
import os
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

from .storage import Location, RemotePath, WriteError, location

__all__ = ["WriteError", "atomic_write", "atomic_write_path", "check_writable", "make_dirs", "write_error"]


def _cause(error: OSError) -> str:
    if error.errno is not None:
        return os.strerror(error.errno)
    # pyarrow's object-store errors carry the store's answer in the message, over several lines
    return " ".join((error.strerror or str(error)).split())[:300] or type(error).__name__


def write_error(path: str | os.PathLike[str], error: OSError) -> WriteError:
    """The one-line :class:`WriteError` for ``error`` raised while writing ``path``."""
    if isinstance(error, WriteError):
        return error
    where = getattr(error, "filename", None) or path
    return WriteError(f"cannot write {str(where)!r}: {_cause(error)}")


def make_dirs(path: str | os.PathLike[str] | RemotePath) -> Location:
    """``mkdir -p`` that raises :class:`WriteError` (also when a part of the path is a regular file); nothing
    on object storage, which has no directories."""
    path = location(path)
    if isinstance(path, RemotePath):
        return path
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise WriteError(f"cannot write {str(path)!r}: {os.strerror(errno.ENOTDIR)}") from None
    except OSError as error:
        raise write_error(path, error) from None
    return path


def _temporary(path: Path) -> Path:
    # A fresh hidden name rather than mkstemp, so the file gets the usual permissions (umask), not 0600.
    return path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")


def _sync_directory(directory: Path) -> None:
    # The rename is durable only once the directory entry is on disk (POSIX); not every platform or file
    # system lets a directory be opened or synced, and the file itself is already synced then.
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError as error:
        if error.errno not in (errno.EINVAL, errno.ENOTSUP, errno.EBADF):
            raise
    finally:
        os.close(fd)


def atomic_write(path: str | os.PathLike[str] | RemotePath, write: Callable[[BinaryIO], object]) -> Location:
    """Call ``write(handle)`` on a temporary file beside ``path``, fsync it, rename it over ``path`` and
    sync the directory (object storage: into memory, then one upload). Any OSError on the way becomes a
    :class:`WriteError`; the target is then unchanged."""
    path = location(path)
    if isinstance(path, RemotePath):
        buffer = io.BytesIO()
        write(buffer)
        try:
            path.write_bytes(buffer.getbuffer())
        except OSError as error:
            raise write_error(path, error) from None
        return path
    make_dirs(path.parent)
    temporary = _temporary(path)
    try:
        with open(temporary, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, path)
        _sync_directory(path.parent)
    except OSError as error:
        raise write_error(path, error) from None
    finally:
        try:
            temporary.unlink(missing_ok=True)
        except OSError:
            pass  # a read-only or vanished directory: nothing was left there
    return path


def atomic_write_path(path: str | os.PathLike[str], write: Callable[[str], object]) -> Path:
    """The same for writers that want a file name (pillow): ``write(temporary_path)``, then rename."""
    path = Path(path)
    make_dirs(path.parent)
    temporary = _temporary(path)
    try:
        write(str(temporary))
        os.replace(temporary, path)
    except OSError as error:
        raise write_error(path, error) from None
    finally:
        try:
            temporary.unlink(missing_ok=True)
        except OSError:
            pass
    return path


def check_writable(directory: str | os.PathLike[str] | RemotePath) -> Location:
    """Create ``directory`` if needed and write, sync and remove a probe file in it; raises
    :class:`WriteError` naming the path and the cause when that is impossible (on object storage: a
    missing bucket, refused credentials, an endpoint that does not answer)."""
    directory = make_dirs(directory)
    probe = directory / f".write-probe-{uuid.uuid4().hex}"
    atomic_write(probe, lambda handle: handle.write(b"probe"))
    try:
        probe.unlink()
    except OSError as error:
        raise write_error(probe, error) from None
    return directory
