"""What crosses the seam between the coordinator and the members, typed (issue 27, step 1).

The error a member raises (:class:`MemberError`) and three records, each a frozen or plain dataclass that Ray
pickles as it pickled the dicts they replace:

- :class:`MemberReport`: what a member hands back for one generation (``Member.run_generation``,
  ``Member.shared_end``): R_i and the means selection and the alerts read, the counters, the timings, the
  hyperparameters it trained with (``evolution.explore``) and, in a shared generation, the weights it installed.
- :class:`RoundProgress`: a member's word after one shared round (``Member.shared_learn``): how many of its
  episodes count so far, and the round's traffic.
- :class:`GenerationSummary`: what the coordinator hands back for one generation (``Coordinator.step``), to the
  CLI's progress line, ``bench population`` and the tests.

Plain data: no ray, no torch (the import-linter contract of the population's pure rules holds here too).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from ..errors import MapperError


class MemberError(MapperError, ValueError):
    """A member was given an unusable argument (stage index, state), or a call its state does not lead to."""


@dataclass(frozen=True)
class MemberReport:
    """One member's generation. ``accumulated_return`` is R_i (the sum of the returns of the first K episodes
    it completed), ``mean_return`` and ``mean_success`` are over those K, both of the member's own agents (under
    ``shared`` every member plays in every world, so the world's success would be the same for all of them and
    could not rank them: ``evolution.fitness: success`` once did that); ``episodes`` counts every episode it
    completed (it may exceed K), ``env_steps`` its agent-steps, ``stopped`` a generation cut short by a stop
    request, ``restored_generation`` the checkpoint its process loaded when it started (None: a fresh one)."""

    member_id: int
    generation: int
    stage_index: int
    accumulated_return: float
    mean_return: float
    mean_success: float
    episodes: int
    counted_episodes: int
    updates: int
    env_steps: int
    wall_s: float
    stopped: bool
    restored_generation: int | None
    timings: dict[str, float] = field(default_factory=dict)  # seconds: sample, update, write
    hyperparameters: dict[str, float] = field(default_factory=dict)  # as it trained with them
    traffic: dict[str, int] | None = None  # shared: installs, bytes, piece_bytes over the generation
    # Algorithm 1's R_i: the sum over the same K episodes of their discounted returns (episodes.discounted_return)
    accumulated_discounted_return: float = float("nan")

    @property
    def selectable(self) -> bool:
        """Selection may rank it: a generation that ran to its end with a finite R_i."""
        return not self.stopped and math.isfinite(self.accumulated_return)


@dataclass(frozen=True)
class RoundProgress:
    """A member after one shared round: ``counted`` of its K episodes so far, the policy lag of the pieces it
    learnt from, and the round's weight installs and bytes (its worlds' installs, the pieces it got)."""

    member_id: int
    counted: int
    policy_lag: int = 0
    weight_installs: int = 0
    weight_bytes: int = 0
    piece_bytes: int = 0


def traffic_of(rounds: Iterable[Iterable[RoundProgress]]) -> dict[str, int]:
    """A shared generation's traffic from its rounds: rounds, weight installs and bytes moved, the most lag."""
    traffic = {"rounds": 0, "weight_installs": 0, "weight_bytes": 0, "piece_bytes": 0, "max_policy_lag": 0}
    for progress in rounds:
        progress = list(progress)
        traffic["rounds"] += 1
        for name in ("weight_installs", "weight_bytes", "piece_bytes"):
            traffic[name] += sum(int(getattr(p, name)) for p in progress)
        traffic["max_policy_lag"] = max([traffic["max_policy_lag"], *(int(p.policy_lag) for p in progress)])
    return traffic


@dataclass
class GenerationSummary:
    """One generation as the coordinator ran it (or the word that there was none to run).

    ``reports`` and ``failures`` are the members that reported and why each other one is missing; ``replaced``
    maps each replaced member to the winner whose state it took; ``phases_s`` is where the generation's wall
    time went (train, selection, copy, rows, checkpoint, compact). ``already_done``: the run had ended before
    this call (nothing ran); ``stopped``: a stop request cut the generation short (no selection, no checkpoint).
    ``best_success`` is None when no member reported."""

    generation: int
    stage_index: int = 0
    stage: str = ""
    reports: dict[int, MemberReport] = field(default_factory=dict)
    failures: dict[int, str] = field(default_factory=dict)
    stopped: bool = False
    done: bool = False
    done_reason: str = ""
    already_done: bool = False
    replaced: dict[int, int] = field(default_factory=dict)
    selection: Any = None  # selection.Selection
    best_member_id: int | None = None
    copy_failures: dict[int, str] = field(default_factory=dict)
    checkpoint_failures: dict[int, str] = field(default_factory=dict)
    alerts: list[Any] = field(default_factory=list)  # alerts.Alert
    selection_s: float = 0.0
    copy_s: float = 0.0
    wall_s: float = 0.0
    phases_s: dict[str, float] = field(default_factory=dict)
    shared_attempts: int | None = None  # shared: the attempts the generation took (a rollback runs it again)
    traffic: dict[str, int] | None = None  # shared: traffic_of its last attempt
    best_success: float | None = None
    mean_success: float | None = None
    mean_return: float | None = None
    agent_steps: int = 0
    next_stage_index: int | None = None
    elapsed_s: float = 0.0
    progress: str = ""  # the generation's progress line

    @property
    def reported(self) -> bool:
        """At least one member reported and selection ran."""
        return self.best_success is not None
