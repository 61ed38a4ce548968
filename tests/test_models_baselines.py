"""Baselines and the prediction API (no checkpoint needed)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from allogrid.errors import AllogridError
from allogrid.models import registry
from allogrid.models.baselines import phase_correlation_shift, translate
from allogrid.models.predict import load_predictor
from allogrid.models.toy import moving_boxes


def test_persistence_repeats_last_frame():
    x = moving_boxes(2, 12, 24, seed=1)
    p = load_predictor("persistence", "allo", frames_in=10, frames_out=5)
    y = p.predict(x[:, :10])
    assert y.shape == (2, 5, 3, 24, 24) and y.dtype == torch.float32
    last = torch.from_numpy(x[:, 9]).float() / 255
    for k in range(5):
        assert torch.equal(y[:, k], last)


def test_translate_and_phase_correlation_recover_a_shift():
    rng = np.random.default_rng(0)
    img = torch.from_numpy((rng.random((3, 32, 32)) > 0.9).astype(np.float32))
    shift = torch.tensor([[2, -3], [0, 1], [-1, 0]])
    moved = translate(img, shift)
    assert torch.equal(phase_correlation_shift(img, moved, max_shift=5), shift)
    # zeros come in at the border instead of wrapping round
    assert moved[0, :2].sum() == 0


def test_constant_velocity_follows_a_single_moving_box():
    x = np.zeros((1, 12, 3, 32, 32), np.uint8)
    for t in range(12):
        x[0, t, 1, 10:14, 2 + t:6 + t] = 255  # one box, one pixel per frame to the right
    x[0, :, 2, 25:30, 25:30] = 255             # a static block
    y = load_predictor("cv", "allo", frames_in=10, frames_out=2).predict(x[:, :10])
    target = torch.from_numpy(x[:, 10:12]).float() / 255
    assert torch.equal(y[:, :, 1:], target[:, :, 1:])
    persistence = load_predictor("persistence", "allo", frames_in=10, frames_out=2).predict(x[:, :10])
    assert ((y - target) ** 2).mean() < ((persistence - target) ** 2).mean()


def test_baselines_registered_as_untrainable():
    assert {"persistence", "cv"} <= set(registry.names(trainable=False))
    with pytest.raises(AllogridError, match="unknown network"):
        registry.create("nope")


def test_predictor_rejects_wrong_shape():
    p = load_predictor("persistence", "allo", input_size=16)
    with pytest.raises(AllogridError, match="trained at"):
        p.predict(np.zeros((1, 10, 3, 8, 8), np.uint8))
