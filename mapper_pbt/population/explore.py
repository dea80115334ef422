"""Population-based training's explore step (beyond the paper), as one pure function.

Hyperparameters in, perturbed hyperparameters and a record of what was done out; the caller hands them to
the replaced member together with the winner's weights. No torch, no ray. The rule is Ray Tune's
``PopulationBasedTraining`` explore (its ``resample_probability`` and ``perturbation_factors``; Jaderberg et al.
2017, "Population Based Training of Neural Networks"), per parameter in ``parameters`` order::

    u ~ U[0, 1), f ~ U[0, 1), v ~ U[0, 1)                 three draws per parameter, always taken
    u < resample_probability:  x' = a fresh draw within (low, high) from v: log-uniform when low > 0,
                               uniform otherwise
    else:                      x' = clip(x * factors[floor(f * len(factors))], low, high)

A negative parameter (a collision penalty) multiplied by 1.2 grows in size: the factor scales its magnitude.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import MapperError


class ExploreError(MapperError, ValueError):
    """Explore inputs are unusable (a parameter without a value or bounds, bad bounds or factors)."""


@dataclass(frozen=True)
class Operation:
    """What explore did to one parameter: ``kind`` 'resample' or 'perturb' (then ``factor``)."""

    name: str
    before: float
    after: float
    kind: str
    factor: float = math.nan

    def describe(self) -> str:
        how = "resampled" if self.kind == "resample" else f"x {self.factor:g}"
        return f"{self.name} {self.before:.4g} {how} -> {self.after:.4g}"


def explore(values: Mapping[str, float], parameters: Sequence[str], bounds: Mapping[str, tuple[float, float]],
            factors: Sequence[float], resample_probability: float,
            rng: np.random.Generator) -> tuple[dict[str, float], tuple[Operation, ...]]:
    """The perturbed copy of ``values`` (every key kept; those in ``parameters`` moved) and one
    :class:`Operation` per moved parameter, in ``parameters`` order (module doc)."""
    if not factors or any(not (math.isfinite(f) and f > 0.0) for f in factors):
        raise ExploreError(f"perturbation_factors = {list(factors)}: expected one or more numbers > 0")
    if not 0.0 <= resample_probability <= 1.0:
        raise ExploreError(f"resample_probability = {resample_probability!r}: expected 0 <= p <= 1")
    out = {name: float(value) for name, value in values.items()}
    operations = []
    for name in parameters:
        if name not in out:
            raise ExploreError(f"hyperparameter {name!r}: no value to explore from; expected one of {sorted(out)}")
        if name not in bounds:
            raise ExploreError(f"hyperparameter {name!r}: no bounds; expected bounds for every explored parameter")
        low, high = (float(b) for b in bounds[name])
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise ExploreError(f"bounds[{name!r}] = {[low, high]}: expected finite low < high")
        u, f, v = rng.random(3)
        before = out[name]
        if u < resample_probability:
            after = math.exp(math.log(low) + v * (math.log(high) - math.log(low))) if low > 0.0 \
                else low + v * (high - low)
            operations.append(Operation(name, before, after, "resample"))
        else:
            factor = float(factors[min(int(f * len(factors)), len(factors) - 1)])
            after = min(max(before * factor, low), high)
            operations.append(Operation(name, before, after, "perturb", factor))
        out[name] = after
    return out, tuple(operations)
