"""Where a run's files live: a local path or an object-store URI, behind one Path-like seam.

    location("results/run")            -> pathlib.Path (unchanged local behaviour: fsync, rename)
    location("s3://bucket/prefix/run") -> RemotePath (pyarrow.fs.S3FileSystem + "bucket/prefix/run")
    location("gs://bucket/run")        -> RemotePath (pyarrow.fs.GcsFileSystem)
    location("file:///data/run")       -> pathlib.Path("/data/run")

A :class:`RemotePath` has the part of ``pathlib.Path`` the run uses (``/``, ``name``, ``parent``,
``is_file``, ``is_dir``, ``iterdir``, ``glob``, ``rglob``, ``read_bytes``, ``unlink``, ``mkdir``) over a
pyarrow filesystem, so checkpoints, results and the lease are written the same way wherever they go; the
few operations that differ (an atomic write, a rename, removing a tree, reading with pyarrow) go through
the functions here. ``os.fspath`` of a RemotePath raises, so no code path can turn ``s3://b/p`` into a
local folder named ``s3:``.

Credentials and endpoints come from each store's standard environment, never from a config file:
S3 reads ``AWS_ACCESS_KEY_ID``, ``AWS_SECRET_ACCESS_KEY`` (and ``AWS_SESSION_TOKEN``, profiles, instance
roles: the AWS SDK's default chain), ``AWS_ENDPOINT_URL`` (an S3-compatible server: MinIO, Ceph, moto)
and ``AWS_REGION`` / ``AWS_DEFAULT_REGION``; GCS reads the Google default credentials. Other schemes
pyarrow knows (``hdfs://``, ``abfs://``) go through ``pyarrow.fs.FileSystem.from_uri``.

What object storage does not give, and what the run does instead: a write is atomic (the object appears
whole when its upload completes), but there is no rename and no exclusive create. Renames become
copy-then-delete where a half-done one is harmless (a member's trained state becoming its checkpoint: both
names hold the same state), trees are deleted without being hidden first (``latest.json`` and the results'
compaction records say what is complete, not the presence of a directory), and the run's lease uses the
rule in :mod:`mapper_pbt.results.lock`.

Outages: an object store that does not answer (connection refused or reset, a timeout, a 5xx answer) is
asked again with backoff (0.25 s doubling to 5 s), every operation of this module, for up to
:func:`retry_limit_s` seconds from the first failure of the outage (``run.storage_retry_s``; the train
command and each member and coordinator process set it from the config with :func:`set_retry_limit`). The
process prints one ``warning:`` line when an outage starts and one ``note:`` line when the store answers
again. Past the limit the operation raises :class:`StorageUnavailable`, a :class:`WriteError`, so the run
stops as it does for a full disk: one line, with the way to ``--resume``. Every retried operation is
idempotent: a whole upload, a read, a listing, a delete (a missing file is then what was wanted), a copy.
"""

from __future__ import annotations

import fnmatch
import io
import os
import re
import shutil
import sys
import threading
import time
import uuid
from collections.abc import Callable
from pathlib import Path, PurePosixPath
from typing import Any, TypeVar

import pyarrow as pa_lib
import pyarrow.fs as pafs

from ..errors import MapperError

_URI = re.compile(r"^([A-Za-z][A-Za-z0-9+.-]*)://(.*)$")
_FILESYSTEMS: dict[tuple[str, str], pafs.FileSystem] = {}
_LOCK = threading.Lock()


class StorageError(MapperError, ValueError):
    """A location cannot be used: an unknown scheme, a store that cannot be reached, a bad URI."""


class WriteError(MapperError, OSError):
    """A file or directory cannot be written; the message names the path and the cause (``files.WriteError``)."""


class StorageUnavailable(WriteError):
    """The object store did not answer for longer than the retry limit (module doc: Outages)."""


# ---------------------------------------------------------------------- outages
#: run.storage_retry_s's default: how long one outage of the store is waited out.
DEFAULT_RETRY_S = 120.0
_T = TypeVar("_T")
# What the store's client says when the store, not the request, failed (pyarrow's S3 messages carry the AWS
# SDK's error and curl's code; GCS and HDFS say it in words).
_TRANSIENT = re.compile(
    r"curlCode|NETWORK_CONNECTION|couldn'?t connect|connection (refused|reset|aborted|closed)|timed? ?out|"
    r"timeout|HTTP response code: 5\d\d|SERVICE_UNAVAILABLE|SLOW_DOWN|INTERNAL_FAILURE|REQUEST_TIMEOUT|"
    r"THROTTLING|broken pipe|unable to connect|empty reply", re.IGNORECASE)


class _Outage:
    """The process's view of the store: since when it has not answered (None: it answers)."""

    def __init__(self) -> None:
        self.limit_s = DEFAULT_RETRY_S
        self.since: float | None = None
        self.retries = 0
        self.lock = threading.Lock()


_OUTAGE = _Outage()


def set_retry_limit(seconds: float) -> None:
    """How long this process waits out an outage of the object store (``run.storage_retry_s``)."""
    _OUTAGE.limit_s = max(0.0, float(seconds))


def retry_limit_s() -> float:
    return _OUTAGE.limit_s


def is_transient(error: BaseException) -> bool:
    """Whether ``error`` says the store did not answer (retry), not that the request was wrong (raise)."""
    if isinstance(error, FileNotFoundError | PermissionError | IsADirectoryError | NotADirectoryError | WriteError):
        return False
    if isinstance(error, ConnectionError | TimeoutError):
        return True
    if not isinstance(error, OSError | pa_lib.ArrowException):
        return False
    return _TRANSIENT.search(str(error)) is not None


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def retrying(operation: Callable[[], _T], what: str) -> _T:
    """``operation()``, asked again while it fails with a transient error (module doc: Outages); ``what``
    names it in the messages."""
    attempt = 0
    while True:
        try:
            result = operation()
        except Exception as error:
            if not is_transient(error):
                raise
            now = time.monotonic()
            cause = " ".join(str(error).split())[:200]
            with _OUTAGE.lock:
                if _OUTAGE.since is None:
                    _OUTAGE.since, _OUTAGE.retries = now, 0
                    _say(f"warning: the object store does not answer ({what}: {cause}); retrying for up to "
                         f"{_OUTAGE.limit_s:g} s (run.storage_retry_s)")
                _OUTAGE.retries += 1
                waited = now - _OUTAGE.since
                limit = _OUTAGE.limit_s
            if waited >= limit:
                raise StorageUnavailable(f"the object store did not answer for {waited:.0f} s (run.storage_retry_s "
                                         f"= {limit:g}): {what}: {cause}") from None
            time.sleep(min(0.25 * 2**attempt, 5.0, max(0.05, limit - waited)))
            attempt += 1
            continue
        if _OUTAGE.since is not None:
            with _OUTAGE.lock:
                if _OUTAGE.since is not None:
                    _say(f"note: the object store answers again after {time.monotonic() - _OUTAGE.since:.1f} s "
                         f"({_OUTAGE.retries} requests retried)")
                    _OUTAGE.since = None
        return result


def is_uri(spec: Any) -> bool:
    """True for ``scheme://...`` other than ``file://`` (an object store or another remote filesystem)."""
    if isinstance(spec, RemotePath):
        return True
    if not isinstance(spec, str):
        return False
    match = _URI.match(spec)
    return match is not None and match.group(1).lower() != "file"


def _s3() -> pafs.FileSystem:
    # The endpoint from AWS_ENDPOINT_URL (the AWS SDKs' standard variable), with its scheme: pyarrow takes
    # the host and the scheme separately.
    options: dict[str, Any] = {"allow_delayed_open": True}  # a small file is one request, not three
    endpoint = os.environ.get("AWS_ENDPOINT_URL_S3") or os.environ.get("AWS_ENDPOINT_URL")
    if endpoint:
        scheme, _, host = endpoint.partition("://")
        if not host:
            scheme, host = "https", endpoint
        options.update(endpoint_override=host.rstrip("/"), scheme=scheme)
    region = os.environ.get("AWS_REGION") or os.environ.get("AWS_DEFAULT_REGION")
    if region:
        options["region"] = region
    elif endpoint:
        options["region"] = "us-east-1"  # an S3-compatible server ignores it; the signature needs one
    return pafs.S3FileSystem(**options)


def _filesystem(scheme: str, uri: str) -> tuple[pafs.FileSystem, str]:
    rest = uri.split("://", 1)[1].split("?", 1)[0].strip("/")
    if not rest:
        raise StorageError(f"location {uri!r}: no bucket; expected {scheme}://BUCKET[/PREFIX]")
    try:
        if scheme == "s3":
            key = (scheme, os.environ.get("AWS_ENDPOINT_URL_S3") or os.environ.get("AWS_ENDPOINT_URL") or "",
                   os.environ.get("AWS_REGION") or os.environ.get("AWS_DEFAULT_REGION") or "")
            with _LOCK:  # one S3 client per process and endpoint: making one starts the AWS SDK
                if key not in _FILESYSTEMS:
                    _FILESYSTEMS[key] = _s3()
                return _FILESYSTEMS[key], rest
        fs, path = pafs.FileSystem.from_uri(uri)
        return fs, path.strip("/")
    except (ValueError, OSError, ImportError, pa_lib.ArrowException) as error:
        reason = " ".join(str(error).split())[:300]
        raise StorageError(f"location {uri!r}: cannot open its filesystem ({reason}); expected a local path, or "
                           "s3://, gs://, hdfs://... with the store's standard credentials") from None


def location(spec: str | os.PathLike[str] | RemotePath) -> Path | RemotePath:
    """A local ``Path`` or a :class:`RemotePath` for ``spec`` (module doc)."""
    if isinstance(spec, RemotePath | Path):
        return spec
    text = os.fspath(spec)
    match = _URI.match(text)
    if match is None:
        return Path(text)
    scheme = match.group(1).lower()
    if scheme == "file":
        return Path("/" + match.group(2).lstrip("/"))
    fs, path = _filesystem(scheme, text)
    return RemotePath(scheme, fs, path)


class _Stat:
    def __init__(self, info: pafs.FileInfo) -> None:
        self.st_size = info.size or 0
        self.st_mtime = info.mtime.timestamp() if info.mtime is not None else 0.0


class RemotePath:
    """A file or directory on a pyarrow filesystem, with the ``pathlib.Path`` methods the run uses."""

    def __init__(self, scheme: str, fs: pafs.FileSystem, path: str) -> None:
        self.scheme = scheme
        self.fs = fs
        self.path = path.strip("/")

    # ------------------------------------------------------------------ names
    def __str__(self) -> str:
        return f"{self.scheme}://{self.path}"

    def __repr__(self) -> str:
        return f"RemotePath({str(self)!r})"

    def __fspath__(self) -> str:
        raise TypeError(f"{self}: an object-store location has no local path (mapper_pbt.results.storage)")

    def __eq__(self, other: object) -> bool:
        return isinstance(other, RemotePath) and (self.scheme, self.path) == (other.scheme, other.path)

    def __hash__(self) -> int:
        return hash((self.scheme, self.path))

    def __lt__(self, other: RemotePath) -> bool:
        return self.path < other.path

    def __truediv__(self, name: str | os.PathLike[str]) -> RemotePath:
        part = str(name).strip("/")
        return RemotePath(self.scheme, self.fs, f"{self.path}/{part}" if part else self.path)

    def __reduce__(self) -> tuple[Any, ...]:
        return (location, (str(self),))  # rebuilt from the URI in the receiving process (Ray, pickling)

    @property
    def name(self) -> str:
        return PurePosixPath(self.path).name

    @property
    def stem(self) -> str:
        return PurePosixPath(self.path).stem

    @property
    def suffix(self) -> str:
        return PurePosixPath(self.path).suffix

    @property
    def parts(self) -> tuple[str, ...]:
        return PurePosixPath(self.path).parts

    @property
    def parent(self) -> RemotePath:
        return RemotePath(self.scheme, self.fs, str(PurePosixPath(self.path).parent))

    def with_name(self, name: str) -> RemotePath:
        return RemotePath(self.scheme, self.fs, str(PurePosixPath(self.path).with_name(name)))

    def with_suffix(self, suffix: str) -> RemotePath:
        return RemotePath(self.scheme, self.fs, str(PurePosixPath(self.path).with_suffix(suffix)))

    def relative_to(self, other: RemotePath) -> PurePosixPath:
        return PurePosixPath(self.path).relative_to(PurePosixPath(other.path))

    def resolve(self) -> RemotePath:
        return self

    def absolute(self) -> RemotePath:
        return self

    # ------------------------------------------------------------------ queries
    def _info(self) -> pafs.FileInfo:
        return retrying(lambda: self.fs.get_file_info(self.path), f"stat {self}")

    def exists(self) -> bool:
        return self._info().type != pafs.FileType.NotFound

    def is_file(self) -> bool:
        return self._info().type == pafs.FileType.File

    def is_dir(self) -> bool:
        return self._info().type == pafs.FileType.Directory

    def stat(self) -> _Stat:
        info = self._info()
        if info.type == pafs.FileType.NotFound:
            raise FileNotFoundError(2, "No such file or directory", str(self))
        return _Stat(info)

    def _children(self, recursive: bool) -> list[pafs.FileInfo]:
        selector = pafs.FileSelector(self.path, allow_not_found=True, recursive=recursive)
        return retrying(lambda: self.fs.get_file_info(selector), f"list {self}")

    def _at(self, info: pafs.FileInfo) -> RemotePath:
        return RemotePath(self.scheme, self.fs, info.path)

    def iterdir(self) -> list[RemotePath]:
        return sorted(self._at(info) for info in self._children(recursive=False))

    def glob(self, pattern: str) -> list[RemotePath]:
        """Children whose name matches ``pattern`` (one level, as the run's patterns are)."""
        return [child for child in self.iterdir() if fnmatch.fnmatchcase(child.name, pattern)]

    def rglob(self, pattern: str) -> list[RemotePath]:
        return sorted(self._at(info) for info in self._children(recursive=True)
                      if info.type == pafs.FileType.File and fnmatch.fnmatchcase(info.base_name, pattern))

    # ------------------------------------------------------------------ contents
    def read_bytes(self) -> bytes:
        def read() -> bytes:
            with self.fs.open_input_stream(self.path) as stream:
                return stream.read()

        return retrying(read, f"read {self}")

    def read_text(self, encoding: str = "utf-8") -> str:
        return self.read_bytes().decode(encoding)

    def write_bytes(self, data: bytes | memoryview) -> int:
        """One upload: the object appears whole when it completes (a reader never sees part of it)."""
        def upload() -> None:
            with self.fs.open_output_stream(self.path) as stream:
                stream.write(data)

        retrying(upload, f"write {self}")
        return len(data)

    def unlink(self, missing_ok: bool = False) -> None:
        try:
            retrying(lambda: self.fs.delete_file(self.path), f"delete {self}")
        except FileNotFoundError:
            if not missing_ok:
                raise

    def mkdir(self, parents: bool = False, exist_ok: bool = False) -> None:
        """Nothing to do: object stores have no directories (a prefix exists once a file is under it)."""

    def rmtree(self) -> None:
        try:
            retrying(lambda: self.fs.delete_dir(self.path), f"delete {self}/")
        except FileNotFoundError:
            pass


Location = Path | RemotePath


def replace(source: Location, target: Location) -> None:
    """Rename ``source`` over ``target``: ``os.replace`` locally; copy then delete on object storage (only
    used where both names holding the same bytes for a while is harmless)."""
    if isinstance(source, RemotePath) and isinstance(target, RemotePath):
        retrying(lambda: source.fs.copy_file(source.path, target.path), f"copy {source} to {target}")
        source.unlink(missing_ok=True)
        return
    os.replace(source, target)


def remove_tree(directory: Location) -> None:
    """Delete a directory and everything under it. Locally it is renamed to a hidden name first, so readers
    skip it at once; on object storage its objects are deleted (a reader listing meanwhile may see some)."""
    if isinstance(directory, RemotePath):
        directory.rmtree()
        return
    hidden = directory.with_name(f".removed-{directory.name}-{uuid.uuid4().hex}")
    os.replace(directory, hidden)
    shutil.rmtree(hidden)


def reader(path: Location) -> Any:
    """Something ``torch.load`` or ``pq.read_metadata`` can read: the path itself, or the object's bytes."""
    return io.BytesIO(path.read_bytes()) if isinstance(path, RemotePath) else path


def arrow_source(path: Location) -> tuple[str, pafs.FileSystem | None]:
    """``(path, filesystem)`` for pyarrow's readers (``ds.dataset``, ``pq.read_metadata``)."""
    if isinstance(path, RemotePath):
        return path.path, path.fs
    return str(path), None
