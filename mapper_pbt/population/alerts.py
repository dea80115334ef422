"""Reward hacking caught while it happens: a member whose return rises while its success falls.

The failure this project hit once (stage 1 collapsing onto 'wait' while the return improved) and that the
authors' own logs show (success 0.28 -> 0.02 with a rising return, code notes 'A warning'). A pure rule
over per-generation summaries; the coordinator applies it after every generation, says so in the
progress line and writes an ``alerts`` row. Imports neither torch nor ray.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: A drop in mean success (absolute) between the two halves of the window that counts as falling.
SUCCESS_DROP = 0.05


@dataclass(frozen=True)
class Alert:
    """One alert: who (``member_id``; -1 = the population's mean), what changed over the window."""

    member_id: int
    kind: str
    window: int
    return_change: float
    success_change: float

    @property
    def message(self) -> str:
        who = "population" if self.member_id < 0 else f"member {self.member_id}"
        return (f"{self.kind}? {who}: return {self.return_change:+.2f}, success {self.success_change:+.3f} "
                f"over {self.window} generations")


def reward_hacking(history: Sequence[tuple[float, float]], window: int, member_id: int,
                   success_drop: float = SUCCESS_DROP) -> Alert | None:
    """``history``: (mean return, mean success) per generation, oldest first. Over the last ``window``
    generations, compare the mean of the second half with the first: an alert when the return rose and
    the success fell by more than ``success_drop``. None when there is not yet a full window."""
    if window < 2 or len(history) < window:
        return None
    recent = np.asarray(history[-window:], dtype=np.float64)
    if not np.isfinite(recent).all():
        return None
    half = window // 2
    returns, success = recent[:, 0], recent[:, 1]
    return_change = float(returns[half:].mean() - returns[:half].mean())
    success_change = float(success[half:].mean() - success[:half].mean())
    if return_change > 0.0 and success_change < -success_drop:
        return Alert(member_id, "reward hacking", window, return_change, success_change)
    return None
