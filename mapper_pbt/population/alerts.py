"""Reward hacking caught while it happens: a member whose return rises while its success falls.

The failure this project hit once (stage 1 collapsing onto 'wait' while the return improved) and that the
authors' own logs show (success 0.28 -> 0.02 with a rising return, code notes 'A warning'). Two pure rules
over per-generation summaries, a fast and a slow one; the coordinator applies them after every generation, says
so in the progress line and writes an ``alerts`` row. Imports neither torch nor ray.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: A drop in mean success (absolute) between the two halves of the window that counts as falling.
SUCCESS_DROP = 0.05
#: The slow rule, over twice the window: a drop of more than SLOW_DROP (absolute) that is also more than
#: SLOW_SHARE of the first half's success. Calibrated on the project's own runs (docs/experiments/alerts/README.md):
#: it catches the collapses the fast rule missed (the paper's plain A2C, success 0.10 -> 0.00; a from-scratch run
#: on drawn layouts, 0.14 -> 0.05) and fires in none of the 17 runs that learnt.
SLOW_DROP = 0.025
SLOW_SHARE = 0.2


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


def _halves(history: Sequence[tuple[float, float]], window: int) -> tuple[float, float, float] | None:
    """(return change, success change, first half's success) between the halves of the last ``window``
    generations; None without a full, finite window."""
    if window < 2 or len(history) < window:
        return None
    recent = np.asarray(history[-window:], dtype=np.float64)
    if not np.isfinite(recent).all():
        return None
    half = window // 2
    returns, success = recent[:, 0], recent[:, 1]
    first = float(success[:half].mean())
    return float(returns[half:].mean() - returns[:half].mean()), float(success[half:].mean()) - first, first


def reward_hacking(history: Sequence[tuple[float, float]], window: int, member_id: int,
                   success_drop: float = SUCCESS_DROP) -> Alert | None:
    """``history``: (mean return, mean success) per generation, oldest first. Two rules, each comparing the
    mean of the second half of a window with the first, and each needing a rising return:

    - over the last ``window`` generations, success fell by more than ``success_drop`` ('reward hacking');
    - over the last ``2 * window``, success fell by more than SLOW_DROP and by more than SLOW_SHARE of what it
      was ('slow reward hacking': a drift of 0.01 per window that the first rule never sees).

    None while neither holds (or there is not yet a full window)."""
    fast = _halves(history, window)
    if fast is not None and fast[0] > 0.0 and fast[1] < -success_drop:
        return Alert(member_id, "reward hacking", window, fast[0], fast[1])
    slow = _halves(history, 2 * window)
    if slow is not None and slow[0] > 0.0 and slow[1] < -SLOW_DROP and slow[1] < -SLOW_SHARE * slow[2]:
        return Alert(member_id, "slow reward hacking", 2 * window, slow[0], slow[1])
    return None
