"""n-step discounted returns with bootstrapping (paper III-B, Algorithm 1 line 'Compute return').

Pure numpy; no torch, no ray. :func:`nstep_returns` is the fast version (vectorised over the batch,
one loop over time); :func:`nstep_returns_reference` is the slow obvious one kept as its test oracle.
"""

from __future__ import annotations

import numpy as np

from ..errors import MapperError


class ReturnsError(MapperError, ValueError):
    """Inputs of a return computation have inconsistent shapes or values."""


def _check(rewards: np.ndarray, dones: np.ndarray, bootstrap_values: np.ndarray, gamma: float) -> None:
    if rewards.ndim != 2:
        raise ReturnsError(f"rewards: expected shape [T, B], got {rewards.shape}")
    if dones.shape != rewards.shape:
        raise ReturnsError(f"dones: expected shape {rewards.shape} (as rewards), got {dones.shape}")
    if bootstrap_values.shape != rewards.shape[1:]:
        raise ReturnsError(f"bootstrap_values: expected shape {rewards.shape[1:]}, "
                           f"got {bootstrap_values.shape}")
    if not 0.0 <= gamma <= 1.0:
        raise ReturnsError(f"gamma = {gamma!r}: expected 0 <= gamma <= 1")


def nstep_returns(
    rewards: np.ndarray, dones: np.ndarray, bootstrap_values: np.ndarray, gamma: float
) -> np.ndarray:
    """Discounted returns ``R[t, b] = r[t, b] + gamma * (1 - done[t, b]) * R[t + 1, b]``, ``R[T, b] = v[b]``.

    ``rewards`` [T, B], ``dones`` [T, B] bool: ``dones[t, b]`` means no return flows from step t + 1 back
    into step t (agent b finished at step t, or its episode ended there). ``bootstrap_values`` [B] is the
    value estimate of the observation after the last step (pass 0 where there is none). Returns float64
    [T, B] (accumulating in float64 keeps long rollouts exact to float32 precision).
    """
    rewards = np.asarray(rewards, dtype=np.float64)
    dones = np.asarray(dones, dtype=bool)
    bootstrap_values = np.asarray(bootstrap_values, dtype=np.float64)
    _check(rewards, dones, bootstrap_values, gamma)
    carry_on = gamma * (~dones)
    returns = np.empty_like(rewards)
    running = bootstrap_values.copy()
    for t in range(rewards.shape[0] - 1, -1, -1):
        running = rewards[t] + carry_on[t] * running
        returns[t] = running
    return returns


def nstep_returns_reference(
    rewards: np.ndarray, dones: np.ndarray, bootstrap_values: np.ndarray, gamma: float
) -> np.ndarray:
    """The slow obvious version of :func:`nstep_returns`: for every (t, b), sum the discounted rewards
    forward from t until a done step (inclusive) or the end, where the bootstrap value is added."""
    rewards = np.asarray(rewards, dtype=np.float64)
    dones = np.asarray(dones, dtype=bool)
    bootstrap_values = np.asarray(bootstrap_values, dtype=np.float64)
    _check(rewards, dones, bootstrap_values, gamma)
    horizon, batch = rewards.shape
    returns = np.zeros((horizon, batch))
    for b in range(batch):
        for t in range(horizon):
            total = 0.0
            discount = 1.0
            finished = False
            for k in range(t, horizon):
                total += discount * float(rewards[k, b])
                discount *= gamma
                if dones[k, b]:
                    finished = True
                    break
            if not finished:
                total += discount * float(bootstrap_values[b])
            returns[t, b] = total
    return returns


def episode_segments(active: np.ndarray, dones: np.ndarray) -> int:
    """How many agent trajectories (pieces of one agent's episode) the ``[T, B]`` batch holds: an active
    sample starts one where it is the first step, or the step before it was inactive or ended (``dones``)."""
    starts = active.copy()
    starts[1:] &= ~active[:-1] | dones[:-1]
    return max(int(starts.sum()), 1)
