"""Real faults for the tests: small tmpfs mounts (a full disk), read-only mounts. Nothing here is mocked: a
mount that the machine refuses fails the test loudly, it never skips."""

from __future__ import annotations

import contextlib
import subprocess
import tempfile
from pathlib import Path


@contextlib.contextmanager
def tmpfs(size: str, read_only: bool = False):
    """A fresh tmpfs of ``size`` (e.g. '1m') mounted on a new directory; unmounted afterwards."""
    mount_point = Path(tempfile.mkdtemp(prefix="mapper-tmpfs-"))
    options = f"size={size}" + (",ro" if read_only else "")
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(mount_point)],
                          capture_output=True, text=True)
    assert done.returncode == 0, (f"cannot mount a {size} tmpfs on {mount_point} (the full-disk tests need "
                                  f"root and mount): {done.stderr.strip()}")
    try:
        yield mount_point
    finally:
        subprocess.run(["umount", "-l", str(mount_point)], check=False)
        mount_point.rmdir()
