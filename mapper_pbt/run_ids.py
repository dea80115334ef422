"""The run-id rule: a run id names a directory under the output directory (``<output>/<run_id>/``), for
training runs and evaluation runs alike. This module imports nothing but ``re``."""

from __future__ import annotations

import re

_RUN_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.:+-]*")

#: What a run id must look like, for error messages: "<what> 'x/y': expected " + EXPECTED.
EXPECTED = "letters, digits and '_', '.', ':', '+', '-' (a directory name), starting with a letter or digit"


def is_valid(run_id: str) -> bool:
    """Whether ``run_id`` is one directory name: letters, digits and ``_ . : + -``, starting with a letter or
    digit, never ``..`` (so it cannot climb out of the output directory)."""
    return bool(_RUN_ID.fullmatch(run_id)) and ".." not in run_id
