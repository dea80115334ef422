"""Shared test set-up: torch on one thread in the test process (the machine's cores are shared, and
2-thread torch under contention slows by 10-200x)."""

from __future__ import annotations

import pytest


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
