"""Evolutionary selection: Algorithm 1 of the paper (its last block), as one pure function.

Returns in, decisions out; the caller copies weights. No torch, no ray.

    R_bar_i = R_i / (R_max - R_min)                      normalised accumulated return
    j       = argmax_i R_bar_i                           (ties: the lowest member id)
    p_i     = 1 - exp(eta * R_bar_i) / exp(eta * R_bar_j) = 1 - exp(eta * (R_bar_i - R_bar_j))
    m_i     ~ U[0, 1)                                    one draw per member, in member-id order
    member i takes the weights of j when m_i < p_i

What is ranked (``evolution.fitness``, beyond the paper; :func:`fitness_values`): 'return' (default) is R_i
above; 'success' the member's mean success over its K episodes, so a member that games the reward (fewer
collisions, no goals) cannot spread; 'success_return' success, with R_i as the tie-break (among members of equal
success the return decides, at Algorithm 1's full strength); 'discounted_return' R_i as Algorithm 1 writes it, the
sum over the K episodes of sum_t gamma^t r_t (the default sums the undiscounted returns, as the authors' code).

The paper's prose says i *keeps* its weights with probability p_i; the algorithm (and the authors'
code) replaces with probability p_i. The algorithm is the one that makes sense: p_i grows as R_i falls
below R_j, and p_j = 0, so the lower the return, the likelier the replacement and the best survives.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import MapperError


class SelectionError(MapperError, ValueError):
    """Selection inputs are unusable (no members, a non-finite return, a negative eta)."""


@dataclass(frozen=True)
class MemberSelection:
    """What selection decided for one member. ``source_member_id`` is the member whose weights this one
    holds after selection: ``best_member_id`` when replaced, its own id otherwise."""

    member_id: int
    accumulated_return: float
    normalized_return: float  # of the fitness: R_bar_i when ranking by return
    p_replace: float
    draw: float
    replaced: bool
    source_member_id: int
    best_member_id: int
    fitness: float = math.nan  # what was ranked (R_i when ranking by return)


@dataclass(frozen=True)
class SelectionResult:
    """One generation's selection, one record per member in member-id order."""

    records: tuple[MemberSelection, ...]
    best_member_id: int
    eta: float
    fitness_kind: str = "return"

    @property
    def replacements(self) -> dict[int, int]:
        """``{replaced member id: source member id}``, the copies the caller must make."""
        return {r.member_id: r.source_member_id for r in self.records if r.replaced}

    def to_rows(self) -> list[dict[str, object]]:
        """Records as dicts named like the ``selection`` results table's columns."""
        return [
            {"member_id": r.member_id, "accumulated_return": r.accumulated_return,
             "normalized_return": r.normalized_return, "p_replace": r.p_replace, "draw": r.draw,
             "replaced": r.replaced, "source_member_id": r.source_member_id,
             "best_member_id": r.best_member_id, "fitness": r.fitness, "fitness_kind": self.fitness_kind}
            for r in self.records
        ]


FITNESS_KINDS = ("return", "success", "success_return", "discounted_return")
#: 'success_return': the return's share of the fitness, R scaled to [0, 1] over the members times this. Two
#: members' mean successes differ by more (a success is a share of at most 4096 agents over K episodes) unless
#: they are equal, so the return only breaks ties.
TIE_BREAK = 1e-9


def fitness_values(kind: str, accumulated_returns: Mapping[int, float],
                   mean_successes: Mapping[int, float],
                   discounted_returns: Mapping[int, float] | None = None) -> dict[int, float]:
    """What Algorithm 1 ranks, per member (module doc): ``kind`` one of :data:`FITNESS_KINDS`. The members are
    those of ``accumulated_returns``; 'success' and 'success_return' need each one's mean success,
    'discounted_return' each one's accumulated discounted return (Algorithm 1's R_i = sum over the K episodes of
    sum_t gamma^t r_t)."""
    if kind not in FITNESS_KINDS:
        raise SelectionError(f"evolution.fitness = {kind!r}: expected one of {', '.join(FITNESS_KINDS)}")
    returns = {int(m): float(v) for m, v in accumulated_returns.items()}
    if kind == "return":
        return returns
    if kind == "discounted_return":
        given = {int(m): float(v) for m, v in (discounted_returns or {}).items()}
        missing = sorted(set(returns) - set(given))
        if missing:
            raise SelectionError(f"discounted_returns: no value for member(s) {missing}; fitness {kind!r} needs one")
        for member in returns:
            if not math.isfinite(given[member]):
                raise SelectionError(f"discounted_returns[{member}] = {given[member]!r}: expected a finite number")
        return {m: given[m] for m in returns}
    missing = sorted(set(returns) - {int(m) for m in mean_successes})
    if missing:
        raise SelectionError(f"mean_successes: no value for member(s) {missing}; fitness {kind!r} needs one")
    success = {m: float(mean_successes[m]) for m in returns}
    for member, value in success.items():
        if not math.isfinite(value):
            raise SelectionError(f"mean_successes[{member}] = {value!r}: expected a finite number")
    if kind == "success":
        return success
    low, high = (min(returns.values()), max(returns.values())) if returns else (0.0, 0.0)
    spread = high - low
    # The return's share scaled first, then shrunk: TIE_BREAK * (R - low) first underflows to 0 when the spread is
    # subnormal (hypothesis: returns 0 and 5e-324), and two different returns would tie.
    return {m: success[m] + (TIE_BREAK * ((returns[m] - low) / spread) if spread > 0 else 0.0) for m in returns}


def select(
    accumulated_returns: Sequence[float] | Mapping[int, float], eta: float, rng: np.random.Generator,
    fitness: Mapping[int, float] | None = None, fitness_kind: str = "return",
) -> SelectionResult:
    """Algorithm 1's selection over the members' accumulated returns R_i of the last K episodes.

    ``accumulated_returns``: a sequence (member ids 0..N-1) or a mapping ``member_id -> R_i`` (members
    may be missing after a failure; the present ones are taken in increasing id order). ``eta`` >= 0.
    Exactly N draws ``rng.random(N)`` are taken whatever the outcome, so the generator's stream does not
    depend on the returns. When R_max == R_min (a single member, or all equal) nobody is replaced:
    p_i = 0 and R_bar_i = 0, with no division.

    ``fitness`` (:func:`fitness_values`, named ``fitness_kind``): rank by these values instead of the returns,
    for the same members; the records keep the returns as ``accumulated_return`` and the ranked values as
    ``fitness``.
    """
    ranked = None
    if fitness is not None:
        accumulated = (dict(accumulated_returns) if isinstance(accumulated_returns, Mapping)
                       else dict(enumerate(accumulated_returns)))
        accumulated = {int(m): float(v) for m, v in accumulated.items()}
        ranked = {int(m): float(v) for m, v in fitness.items()}
        if set(ranked) != set(accumulated):
            raise SelectionError(f"fitness: members {sorted(ranked)}, expected those of accumulated_returns "
                                 f"{sorted(accumulated)}")
        accumulated_returns = ranked
    if isinstance(accumulated_returns, Mapping):
        items = sorted((int(member), float(value)) for member, value in accumulated_returns.items())
    else:
        items = [(member, float(value)) for member, value in enumerate(accumulated_returns)]
    if not items:
        raise SelectionError("accumulated_returns: empty; selection needs at least one member")
    for member, value in items:
        if not math.isfinite(value):
            raise SelectionError(f"accumulated_returns[{member}] = {value!r}: expected a finite number")
    if not (math.isfinite(eta) and eta >= 0.0):
        raise SelectionError(f"eta = {eta!r}: expected a finite number >= 0")

    member_ids = [member for member, _ in items]
    returns = np.array([value for _, value in items], dtype=np.float64)
    draws = rng.random(len(items))
    spread = max(value for _, value in items) - min(value for _, value in items)  # Python floats: no warning
    if not math.isfinite(spread):
        raise SelectionError(f"accumulated_returns: R_max - R_min overflows ({returns.max()!r} - "
                             f"{returns.min()!r})")
    best = int(np.argmax(returns))  # first maximum = lowest member id, as ids are sorted
    if spread > 0.0:
        normalized = returns / spread
        # (R_i - R_j) / spread equals R_bar_i - R_bar_j but does not cancel digits when |R| >> spread;
        # -expm1(x) is 1 - exp(x) without the rounding of 1 - (number close to 1).
        p_replace = -np.expm1(eta * (returns - returns[best]) / spread)
    else:
        normalized = np.zeros_like(returns)
        p_replace = np.zeros_like(returns)
    p_replace[best] = 0.0  # exactly: the best is never replaced
    if ranked is not None:
        returns = np.array([accumulated[member] for member in member_ids], dtype=np.float64)

    values = np.array([ranked[m] for m in member_ids]) if ranked is not None else returns
    records = []
    for index, member in enumerate(member_ids):
        replaced = bool(draws[index] < p_replace[index])
        records.append(MemberSelection(
            fitness=float(values[index]), member_id=member, accumulated_return=float(returns[index]),
            normalized_return=float(normalized[index]), p_replace=float(p_replace[index]),
            draw=float(draws[index]), replaced=replaced,
            source_member_id=member_ids[best] if replaced else member, best_member_id=member_ids[best]))
    return SelectionResult(records=tuple(records), best_member_id=member_ids[best], eta=float(eta),
                           fitness_kind=fitness_kind if ranked is not None else "return")
