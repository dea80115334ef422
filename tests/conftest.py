"""Shared test set-up: torch on one thread in the test process (the machine's cores are shared, and
2-thread torch under contention slows by 10-200x)."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

# The tests live in one folder per layer (tests/world/, tests/population/, ..., tests/system/, tests/docs/), with
# no __init__.py: pytest puts each test's own folder on sys.path. The helper modules they share (runs, servers,
# faults, chaos, pages) stay here in tests/, so tests/ itself goes on sys.path for `from runs import ...`.
sys.path.insert(0, str(Path(__file__).resolve().parent))


def pytest_configure(config):
    """Ray's token file exists before any test starts a cluster or an embedded Ray (tests/servers.py)."""
    from servers import ensure_ray_token

    ensure_ray_token()


@pytest.fixture(autouse=True, scope="session")
def _torch_on_one_thread():
    import torch

    torch.set_num_threads(1)
    yield


@pytest.fixture
def small_tmpfs():
    """A real 256 KiB tmpfs (tests/faults.py): a full disk."""
    from faults import tmpfs

    with tmpfs("256k") as mount_point:
        yield mount_point


@pytest.fixture(params=["local", "s3"])
def where(request, tmp_path):
    """A fresh run directory on local disk or in the requesting module's ``bucket`` (a moto S3 server)."""
    from mapper_pbt.results import storage

    if request.param == "local":
        return storage.location(tmp_path / "run")
    bucket = request.getfixturevalue("bucket")
    return storage.location(f"{bucket}/{request.node.name.replace('[', '-').rstrip(']')}/run")


@pytest.fixture(scope="module")
def local_ray():
    """An embedded Ray of 2 CPUs for one test module (on loopback, never another cluster's), ended after it."""
    import os

    import ray

    from mapper_pbt.population import remote

    os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
    os.environ.pop("RAY_ADDRESS", None)
    remote.connect(None, num_cpus=2)
    yield ray
    remote.disconnect()


@pytest.fixture(scope="session")
def smoke_run(tmp_path_factory):
    """One finished run of the tiny smoke job (tests/runs.py: ``mapper-pbt train jobs/smoke.yaml --run-id smoke``
    with TINY, embedded local Ray), trained once for every test that reads a finished run: ``run_dir``, the
    command's ``done`` (CompletedProcess) and its wall time ``elapsed``. Read it in place; a test that changes
    a run (a resume, damage) works on a copy."""
    from runs import TINY, sets, train

    output = tmp_path_factory.mktemp("smoke-run")
    start = time.perf_counter()
    done = train("--output", str(output), "--run-id", "smoke", *sets(TINY))
    elapsed = time.perf_counter() - start
    # A broken train is a failure of every test that reads the run, never a skip.
    assert done.returncode == 0, done.stdout + done.stderr
    return SimpleNamespace(run_dir=output / "smoke", done=done, elapsed=elapsed)


@pytest.fixture(scope="session")
def ray_head():
    """One local Ray head for the session's tests that need a Ray to exist but not the embedded one the CLI
    starts itself (servers.ray_cluster: ``ray start --head`` on 127.0.0.1 with the machine's CPUs, as the
    embedded instance has them, in its own process group and temporary directory, ended by its group id).
    A command runs on it with ``--address ray_head.address`` and ``env=ray_head.env`` (token authentication,
    as every cluster here). Every run on it is its own Ray job, whose actors and placement groups go when its
    driver does. Started at first use: one Ray start for the session instead of one per run."""
    import os

    from runs import ray_env
    from servers import ray_cluster

    with ray_cluster([], env=ray_env(), head_cpus=max(os.cpu_count() or 1, 2)) as head:
        yield head
