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


def children(pid: int) -> list[int]:
    """Every live descendant of ``pid`` (from /proc)."""
    parents: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            parents.setdefault(ppid, []).append(int(entry.name))
    found, stack = [], [pid]
    while stack:
        for child in parents.get(stack.pop(), []):
            found.append(child)
            stack.append(child)
    return found


def title(pid: int) -> str:
    """The process title (Ray names its workers ``ray::<Actor>...``)."""
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
    except OSError:
        return ""


def find_process(root: int, prefix: str) -> int:
    """The one descendant of ``root`` whose title starts with ``prefix``."""
    matches = [pid for pid in children(root) if title(pid).startswith(prefix)]
    assert len(matches) == 1, f"processes titled {prefix!r} under {root}: {[(p, title(p)) for p in matches]}"
    return matches[0]


class KillWhenTrained:
    """A coordinator ``after_dispatch`` hook: in ``generation``, once ``member_id`` has finished training
    (its run_generation returned, or in a shared generation its first round; other members may still be
    training), SIGKILL its process. Once: a shared generation dispatches again on every attempt.

    ``pid_file``: kill the pid written there (before the generation) instead of asking the member for it: a
    host of several members runs their calls one after another, so a ``pid`` call would wait behind the
    next member's training and the kill land after it."""

    def __init__(self, generation: int, member_id: int, pid_file: str | Path | None = None) -> None:
        self.generation, self.member_id = generation, member_id
        self.pid_file = None if pid_file is None else str(pid_file)
        self.fired = False

    def __call__(self, coordinator, generation, futures) -> None:
        import os
        import signal

        if generation != self.generation or self.fired:
            return
        self.fired = True
        coordinator.runtime.wait([futures[self.member_id]], None)
        if self.pid_file is None:
            pid = coordinator.runtime.get(coordinator.members[self.member_id].pid.remote())
        else:
            pid = int(Path(self.pid_file).read_text())
        os.kill(pid, signal.SIGKILL)


class KillAtDispatch:
    """A coordinator ``after_dispatch`` hook: in ``generation``, as soon as every member's call is out, kill
    ``member_id``'s actor (``ray.kill``; ``for_good``: so that Ray will not restart it): it dies with its
    generation's call in flight, however fast the generation would have been. Once."""

    def __init__(self, generation: int, member_id: int, for_good: bool = False) -> None:
        self.generation, self.member_id, self.for_good = generation, member_id, for_good
        self.fired = False

    def __call__(self, coordinator, generation, futures) -> None:
        import ray

        if generation != self.generation or self.fired:
            return
        self.fired = True
        ray.kill(coordinator.members[self.member_id], no_restart=self.for_good)
