"""Curricula that depend on the training step: PredRNN-V2's reverse scheduled sampling.

The official code counts in iterations (25k, 50k, time constant 5k of 80k). Our profiles
differ by orders of magnitude in length, so the constants are fractions of the run's total
number of steps; the paper profile's fractions reproduce the official proportions.
"""

from __future__ import annotations

import math

import torch


def reverse_sampling_probs(step: int, total: int, start: float, end: float, exp_frac: float) -> tuple[float, float]:
    """(r_eta, eta) at ``step``: the probabilities of feeding the true frame.

    r_eta (input part) rises from 0.5 to 1 exponentially between start and end; eta (output
    part) falls linearly from 0.5 to 0 (TPAMI 2022, Sec. 4.2, Eqs. 11-12).
    """
    s1, s2 = start * total, end * total
    if step < s1:
        return 0.5, 0.5
    if step < s2:
        r_eta = 1.0 - 0.5 * math.exp(-(step - s1) / max(exp_frac * total, 1e-9))
        eta = 0.5 - 0.5 * (step - s1) / max(s2 - s1, 1e-9)
        return r_eta, eta
    return 1.0, 0.0


def reverse_sampling_mask(batch: int, frames_in: int, frames_out: int, r_eta: float, eta: float,
                          generator: torch.Generator) -> torch.Tensor:
    """(batch, frames_in + frames_out - 2) float: 1 = feed the true frame t (entry t - 1)."""
    r = (torch.rand(batch, frames_in - 1, generator=generator) < r_eta).float()
    o = (torch.rand(batch, frames_out - 1, generator=generator) < eta).float()
    return torch.cat([r, o], dim=1)


def evaluation_mask(batch: int, frames_in: int, frames_out: int) -> torch.Tensor:
    """True inputs, own predictions after them: the mask PredRNN is evaluated with."""
    return torch.cat([torch.ones(batch, frames_in - 1), torch.zeros(batch, frames_out - 1)], dim=1)
