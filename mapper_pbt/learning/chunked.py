"""An A2C update's forward and backward in chunks of active samples (``a2c.update_chunk``), whose gradients add up
to the one pass of ``A2CLearner.update``: for Monte-Carlo updates of crowds, whose one pass holds every sample's
activations at once (docs/ARCHITECTURE.md, "Learning options"). The learner hands over its forward, its samples'
actions and return targets and its loss weights; this module knows nothing else of it."""

from __future__ import annotations

from collections.abc import Callable

import torch
import torch.nn.functional as F

#: ``forward(part)``: (logits, values) in fp32 of the active samples ``part`` (a slice), with graph.
Forward = Callable[[slice], tuple[torch.Tensor, torch.Tensor]]


def chunked_backward(forward: Forward, actions: torch.Tensor, target: torch.Tensor, chunk: int, *,
                     standardise: bool, value_coef: float, entropy_coef: float, bonus_count: int,
                     critic_only: bool = False) -> dict[str, torch.Tensor]:
    """The one-pass loss's backward (``A2CLearner.losses``: policy term, ``value_coef`` x value term, minus
    ``entropy_coef`` x the entropy summed over the batch and divided by ``bonus_count``; or the value term alone)
    in passes of at most ``chunk`` samples, gradients accumulating into the network's ``.grad`` (zeroed by the
    caller): every term is a sum over samples divided by a count of the whole batch. Standardised advantages
    (``standardise``) need every sample's value first: a forward without graph over the batch, chunk by chunk; raw
    ones are each chunk's own. Returns the detached terms, as ``A2CLearner.losses``."""
    n = len(target)
    parts = [slice(start, min(n, start + chunk)) for start in range(0, n, chunk)]
    advantage = None  # raw advantages (the paper's and the code's recipe): each chunk's own, from its forward
    if standardise and n > 1:  # over the whole batch: every value first
        with torch.no_grad():
            advantage = target - torch.cat([forward(part)[1] for part in parts])
        advantage = (advantage - advantage.mean()) / (advantage.std() + 1e-8)
    sums = {"policy_loss": 0.0, "value_loss": 0.0, "entropy": 0.0, "value_mean": 0.0}
    for part in parts:
        logits, values = forward(part)
        log_probs = F.log_softmax(logits, dim=1)
        entropies = -(log_probs.exp() * log_probs).sum(dim=1)
        chosen = advantage[part] if advantage is not None else (target[part] - values).detach()
        policy_sum = -(log_probs.gather(1, actions[part, None]).squeeze(1) * chosen).sum()
        value_sum = (target[part] - values).pow(2).sum()
        if critic_only:
            loss = value_sum / n
        else:
            loss = policy_sum / n + value_coef * value_sum / n - entropy_coef * entropies.sum() / bonus_count
        loss.backward()
        for name, value in (("policy_loss", policy_sum), ("value_loss", value_sum),
                            ("entropy", entropies.sum()), ("value_mean", values.sum())):
            sums[name] += float(value.detach())
    terms = {name: torch.tensor(value / n) for name, value in sums.items()}
    terms["return_mean"] = target.mean().detach()
    return terms
