"""Real servers for the tests, on loopback: an S3-compatible object store (moto in server mode) and a Ray
cluster of several nodes (``ray start`` processes). Each runs in its own process group and is ended by that
group's id; nothing here is mocked, and a server that does not come up fails the test (it never skips)."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path

BIN = Path(sys.executable).parent


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def end_group(process: subprocess.Popen, grace_s: float = 20.0) -> None:
    """SIGTERM the process group of ``process`` (started with start_new_session), then SIGKILL."""
    end_groups([process], grace_s)


def end_groups(processes: list[subprocess.Popen], grace_s: float = 20.0) -> None:
    """:func:`end_group` of every process at once: SIGTERM to every group, one grace of ``grace_s`` for all of
    them (not one after the other), then SIGKILL to every group whose leader is still there and to what is left
    of the others."""
    every, processes = list(processes), list(processes)
    for number, wait in ((signal.SIGTERM, grace_s), (signal.SIGKILL, 10.0)):
        signalled = []
        for process in processes:
            try:
                os.killpg(process.pid, number)
                signalled.append(process)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + wait
        for process in signalled:
            with contextlib.suppress(subprocess.TimeoutExpired):
                process.wait(timeout=max(0.0, deadline - time.monotonic()))
        processes = [process for process in signalled if process.poll() is None]
        if not processes:
            break
    # a leader that is gone may leave children of its group a moment after SIGTERM: make sure
    for process in every:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)


@dataclass
class S3Server:
    endpoint: str
    env: dict[str, str]

    def make_bucket(self, name: str) -> str:
        """Create bucket ``name`` (a plain S3 PUT); returns ``s3://name``."""
        request = urllib.request.Request(f"{self.endpoint}/{name}", method="PUT")
        urllib.request.urlopen(request, timeout=10).read()
        return f"s3://{name}"


@contextlib.contextmanager
def moto_s3(deadline_s: float = 90.0):
    """moto's S3 server on 127.0.0.1 at a free port; yields an :class:`S3Server` whose ``env`` holds the
    standard variables (AWS_ENDPOINT_URL and test credentials) a client needs."""
    port = free_port()
    log = tempfile.NamedTemporaryFile(prefix="moto-", suffix=".log", delete=False)
    server = subprocess.Popen([str(BIN / "moto_server"), "-H", "127.0.0.1", "-p", str(port)], stdout=log,
                              stderr=subprocess.STDOUT, start_new_session=True)
    endpoint = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + deadline_s
        while True:
            assert server.poll() is None, f"moto_server exited: {Path(log.name).read_text()[-2000:]}"
            try:
                urllib.request.urlopen(endpoint, timeout=2).read()
                break
            except (urllib.error.URLError, OSError):
                assert time.monotonic() < deadline, f"moto_server not up on {endpoint} within {deadline_s} s"
                time.sleep(0.5)
        env = {"AWS_ENDPOINT_URL": endpoint, "AWS_ACCESS_KEY_ID": "testing", "AWS_SECRET_ACCESS_KEY": "testing",
               "AWS_REGION": "us-east-1"}
        yield S3Server(endpoint, env)
    finally:
        end_group(server, grace_s=5)
        log.close()
        os.unlink(log.name)


@contextlib.contextmanager
def exported(env: dict[str, str]):
    """``env`` in this process's environment for the block (the store's variables for in-process reads)."""
    saved = {key: os.environ.get(key) for key in env}
    os.environ.update(env)
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


@dataclass
class RayCluster:
    """A head and worker nodes started with ``ray start`` (see :func:`ray_cluster`)."""

    address: str
    env: dict[str, str]
    nodes: list[subprocess.Popen] = field(default_factory=list)
    temp_dirs: list[str] = field(default_factory=list)

    def node_indices(self) -> dict[str, int]:
        """``{node id: index in nodes}`` of the live nodes (matched by their node manager ports)."""
        ports = {port: node_id for node_id, port in cluster_nodes(self.address, self.env)}
        found = {}
        for index, node in enumerate(self.nodes):
            port = next(int(a.split("=", 1)[1]) for a in node.args if a.startswith("--node-manager-port="))
            if port in ports:
                found[ports[port]] = index
        return found

    def kill_node(self, index: int) -> None:
        """SIGKILL every process of node ``index`` (a worker node's machine failing)."""
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.nodes[index].pid, signal.SIGKILL)
        self.nodes[index].wait(timeout=30)


def ensure_ray_token(env: dict[str, str] | None = None) -> Path:
    """The token file of Ray's token authentication (``RAY_AUTH_TOKEN_PATH``, else ``~/.ray/auth_token``), made
    if missing, as a local ``ray.init()`` makes it. ``ray start`` refuses to start without one, and on a fresh
    machine no ``ray.init()`` may have run yet (with pytest-xdist a cluster test can be a worker's first).
    Made atomically (a hard link that fails if the file exists), so two test processes, or one and a
    ``ray.init()``, never write two different tokens."""
    import secrets

    env = os.environ if env is None else env
    path = Path(env.get("RAY_AUTH_TOKEN_PATH") or Path(env.get("HOME", str(Path.home()))) / ".ray" / "auth_token")
    if path.exists():
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, draft = tempfile.mkstemp(dir=path.parent, prefix=".auth_token.")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(secrets.token_hex(32))
        os.chmod(draft, 0o600)
        with contextlib.suppress(FileExistsError):
            os.link(draft, path)
    finally:
        os.unlink(draft)
    return path


def cluster_nodes(address: str, env: dict[str, str]) -> list[tuple[str, int]]:
    """``[(node id, node manager port)]`` of the live nodes (from a short-lived driver); [] if none answers."""
    probe = (f"import ray; ray.init(address={address!r}, logging_level='error'); "
             "print([(n['NodeID'], n['NodeManagerPort']) for n in ray.nodes() if n['Alive']])")
    try:
        done = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=60)
        return [tuple(item) for item in eval(done.stdout.strip().splitlines()[-1])]  # noqa: S307 (our own print)
    except (subprocess.TimeoutExpired, IndexError, SyntaxError, ValueError):
        return []


def _alive_nodes(address: str, env: dict[str, str]) -> int:
    return len(cluster_nodes(address, env))


@contextlib.contextmanager
def ray_cluster(worker_cpus: list[float], env: dict[str, str], head_cpus: float = 0, deadline_s: float = 180.0):
    """A head (``head_cpus`` CPUs: 0, as infra/cluster.yaml, so members run on the workers) and one worker
    node per entry of ``worker_cpus``, all on 127.0.0.1, each ``ray start --block`` in its own process
    group with its own temporary directory (nothing shared on disk but what the nodes of a real cluster
    share: nothing). Token authentication, as every cluster here."""
    # RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0 (the project's default elsewhere) makes `ray start --address` refuse
    # to join on any platform: a cluster's nodes and drivers need it on.
    env = dict(env, RAY_AUTH_MODE="token", RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER="1", OMP_NUM_THREADS="1",
               PATH=f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}")
    env.pop("RAY_ADDRESS", None)
    ensure_ray_token(env)
    port = free_port()
    cluster = RayCluster(f"127.0.0.1:{port}", env)
    common = ["--block", "--node-ip-address=127.0.0.1", "--disable-usage-stats"]

    def start(args: list[str], index: int | None = None) -> None:
        # Short temp dirs: they hold Unix sockets (a 107-byte path limit).
        temp_dir = tempfile.mkdtemp(prefix="mrn", dir="/tmp")
        cluster.temp_dirs.append(temp_dir)
        log = open(os.path.join(temp_dir, "start.log"), "wb")  # noqa: SIM115 (closed with the directory)
        node = subprocess.Popen([str(BIN / "ray"), "start", *common, f"--temp-dir={temp_dir}", *args], env=env,
                                stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        node.log_path = log.name  # type: ignore[attr-defined]
        node.args = args  # type: ignore[attr-defined]
        if index is None:
            cluster.nodes.append(node)
        else:
            cluster.nodes[index] = node

    def tail(node: subprocess.Popen) -> str:
        return Path(node.log_path).read_text(errors="replace")[-1500:]  # type: ignore[attr-defined]

    try:
        head_args = ["--head", f"--port={port}", "--dashboard-host=127.0.0.1", "--include-dashboard=false",
                     f"--num-cpus={head_cpus:g}", f"--ray-client-server-port={free_port()}",
                     f"--node-manager-port={free_port()}", f"--object-manager-port={free_port()}",
                     f"--runtime-env-agent-port={free_port()}", f"--dashboard-agent-listen-port={free_port()}",
                     f"--dashboard-agent-grpc-port={free_port()}", f"--metrics-export-port={free_port()}"]
        start(head_args)
        deadline = time.monotonic() + deadline_s
        while _alive_nodes(cluster.address, env) < 1:
            if cluster.nodes[0].poll() is not None and len(cluster.temp_dirs) == 1:
                # Ray gives its raylet 30 s to start; on a busy machine that can pass: once more.
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(cluster.nodes.pop().pid, signal.SIGKILL)
                start(head_args)
            assert cluster.nodes[0].poll() is None, f"ray start --head exited twice: {tail(cluster.nodes[0])}"
            assert time.monotonic() < deadline, f"the Ray head on {cluster.address} is not up within {deadline_s} s"
            time.sleep(2)
        def add_workers(cpus_list: list[float]) -> None:
            first = len(cluster.nodes)
            for cpus in cpus_list:
                start([f"--address={cluster.address}", f"--num-cpus={cpus:g}", f"--node-manager-port={free_port()}",
                       f"--object-manager-port={free_port()}", f"--runtime-env-agent-port={free_port()}",
                       f"--dashboard-agent-listen-port={free_port()}", f"--dashboard-agent-grpc-port={free_port()}",
                       f"--metrics-export-port={free_port()}"])
            restarts, until = 0, time.monotonic() + deadline_s
            expected = sum(1 for node in cluster.nodes[:first] if node.poll() is None) + len(cpus_list)
            while _alive_nodes(cluster.address, env) < expected:
                for index in range(first, len(cluster.nodes)):
                    if cluster.nodes[index].poll() is not None and restarts < 4:
                        # A raylet that missed Ray's 30 s start window (hard-coded) on a busy machine: what is
                        # left of that node goes, and it starts again.
                        restarts += 1
                        with contextlib.suppress(ProcessLookupError):
                            os.killpg(cluster.nodes[index].pid, signal.SIGKILL)
                        start(cluster.nodes[index].args, index)  # type: ignore[attr-defined]
                exited = [node for node in cluster.nodes[first:] if node.poll() is not None]
                assert not exited, f"a ray start node exited: {tail(exited[0])}"
                assert time.monotonic() < until, f"{len(cpus_list)} worker nodes not up within {deadline_s} s"
                time.sleep(2)

        add_workers(worker_cpus)
        cluster.add_workers = add_workers  # type: ignore[attr-defined]
        yield cluster
    finally:
        # `ray start --block` can take 30 s to stop on a busy machine: one 5 s grace for all the nodes at once
        end_groups(list(reversed(cluster.nodes)), grace_s=5)
        for temp_dir in cluster.temp_dirs:
            shutil.rmtree(temp_dir, ignore_errors=True)


class TcpProxy:
    """A TCP relay on 127.0.0.1 in front of ``target_port`` (an object store's), in this process's threads:
    :meth:`stop` closes the listening socket and every relayed connection (a client then gets connection
    refused: the store unreachable), :meth:`start` listens on the same port again (the store back, with its
    data). ``endpoint`` is the address clients use."""

    def __init__(self, target_port: int, port: int | None = None) -> None:
        import threading

        self.target_port = target_port
        self.port = port or free_port()
        self.endpoint = f"http://127.0.0.1:{self.port}"
        self._lock = threading.Lock()
        self._server: socket.socket | None = None
        self._sockets: set[socket.socket] = set()

    def start(self) -> TcpProxy:
        import threading

        server = socket.socket()
        server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        deadline = time.monotonic() + 30
        while True:
            try:
                server.bind(("127.0.0.1", self.port))
                break
            except OSError:  # the port is still held by the sockets of the last stop: a moment
                assert time.monotonic() < deadline, f"cannot listen on 127.0.0.1:{self.port} again"
                time.sleep(0.2)
        server.listen(64)
        with self._lock:
            self._server = server
        threading.Thread(target=self._accept, args=(server,), daemon=True).start()
        return self

    def stop(self) -> None:
        with self._lock:
            server, self._server = self._server, None
            sockets, self._sockets = self._sockets, set()
        for sock in ([server] if server is not None else []) + list(sockets):
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)
            sock.close()

    def _accept(self, server: socket.socket) -> None:
        import threading

        while True:
            try:
                client, _ = server.accept()
            except OSError:
                return  # stopped
            try:
                upstream = socket.create_connection(("127.0.0.1", self.target_port), timeout=10)
                upstream.settimeout(None)
            except OSError:
                client.close()
                continue
            with self._lock:
                if self._server is not server:  # stopped meanwhile
                    client.close()
                    upstream.close()
                    return
                self._sockets.update((client, upstream))
            for source, sink in ((client, upstream), (upstream, client)):
                threading.Thread(target=self._pipe, args=(source, sink), daemon=True).start()

    def _pipe(self, source: socket.socket, sink: socket.socket) -> None:
        try:
            while data := source.recv(65536):
                sink.sendall(data)
        except OSError:
            pass
        finally:
            for sock in (source, sink):
                with contextlib.suppress(OSError):
                    sock.shutdown(socket.SHUT_RDWR)
            with self._lock:
                self._sockets.discard(source)
                self._sockets.discard(sink)
            source.close()
