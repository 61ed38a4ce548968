"""Reverse scheduled sampling (PredRNN-V2, Sec. 4.2) and the loss of Eq. 1."""

from __future__ import annotations

import math

import pytest
import torch

from allogrid.training.losses import channel_weighted, occupancy_mse
from allogrid.training.schedules import (
    evaluation_mask,
    reverse_sampling_mask,
    reverse_sampling_probs,
)


def test_reverse_sampling_probabilities_follow_the_schedule():
    total, s1, s2, k = 1000, 0.25, 0.5, 0.05
    assert reverse_sampling_probs(0, total, s1, s2, k) == (0.5, 0.5)
    assert reverse_sampling_probs(249, total, s1, s2, k) == (0.5, 0.5)
    r, e = reverse_sampling_probs(300, total, s1, s2, k)
    assert r == pytest.approx(1 - 0.5 * math.exp(-50 / 50)) and e == pytest.approx(0.5 - 0.5 * 50 / 250)
    steps = range(250, 500, 10)
    rs, es = zip(*(reverse_sampling_probs(s, total, s1, s2, k) for s in steps), strict=True)
    assert all(a < b for a, b in zip(rs, rs[1:], strict=False))   # inputs: more and more truth
    assert all(a > b for a, b in zip(es, es[1:], strict=False))   # outputs: less and less
    assert reverse_sampling_probs(500, total, s1, s2, k) == (1.0, 0.0)


def test_reverse_sampling_mask_frequencies():
    gen = torch.Generator().manual_seed(0)
    m = reverse_sampling_mask(4000, 10, 25, 0.8, 0.3, gen)
    assert m.shape == (4000, 33)
    assert m[:, :9].mean().item() == pytest.approx(0.8, abs=0.02)
    assert m[:, 9:].mean().item() == pytest.approx(0.3, abs=0.02)
    assert torch.equal(evaluation_mask(2, 10, 25), reverse_sampling_mask(2, 10, 25, 1.0, 0.0, gen))


def test_channel_weighted_loss_weights_r_apart():
    pred = torch.zeros(2, 3, 3, 4, 4)
    target = torch.zeros_like(pred)
    target[:, :, 0] = 1.0       # error only in R
    assert channel_weighted("l2", pred, target, 0.2, 0.8).item() == pytest.approx(0.2)
    target[:, :, 1] = 0.5       # and in G
    assert channel_weighted("l1", pred, target, 0.2, 0.8).item() == pytest.approx(0.2 + 0.8 * 0.5)
    # the evaluation MSE ignores R
    assert occupancy_mse(pred, target).item() == pytest.approx(0.25 / 2)
