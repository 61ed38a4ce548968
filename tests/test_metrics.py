"""MSE, SSIM, occupancy measures, bootstrap and the batched evaluation loop."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from skimage.metrics import structural_similarity

from allogrid.errors import AllogridError
from allogrid.metrics.bootstrap import bootstrap_ratio, ratio
from allogrid.metrics.evaluate import evaluate_sequences, per_frame_table, score_batch, summarise
from allogrid.metrics.lpips import LPIPS
from allogrid.metrics.mse import mse
from allogrid.metrics.occupancy import dynamic_survival_terms, static_counts
from allogrid.metrics.ssim import ssim, ssim_per_channel
from allogrid.report.selection import heading_change_rad, qualitative_indices

FRAMES_IN, FRAMES_OUT = 10, 25


def persistence(inputs: torch.Tensor) -> torch.Tensor:
    return inputs[:, -1:].expand(-1, FRAMES_OUT, -1, -1, -1)


def test_mse_by_hand_inside_the_mask_on_g_and_b_only():
    pred = torch.zeros(3, 2, 2)
    target = torch.zeros(3, 2, 2)
    pred[0] = 1.0                      # R differs everywhere: must not count
    pred[1, 0, 0] = 0.5                # G error 0.5 in a masked-in cell
    pred[2, 1, 1] = 1.0                # B error 1.0 in a masked-in cell
    target[2, 0, 1] = 0.2              # B error 0.2, outside the mask
    mask = torch.tensor([[True, False], [False, True]])
    # 2 cells x 2 channels inside: (0.25 + 1.0) / 4; "frame" divides the same error by 4 x 2
    assert mse(pred, target, mask).item() == pytest.approx(1.25 / 4)
    assert mse(pred, target, mask, over="frame").item() == pytest.approx(1.25 / 8)


def test_mse_of_an_empty_common_region_is_nan():
    assert torch.isnan(mse(torch.rand(3, 4, 4), torch.rand(3, 4, 4), torch.zeros(4, 4, dtype=torch.bool)))


@pytest.mark.parametrize("size", [16, 64])
def test_ssim_equals_scikit_image(size):
    rng = np.random.default_rng(size)
    # grid-like content: sparse blobs on black plus a blurred copy, not just noise
    a = (rng.random((2, size, size)) > 0.85) * rng.random((2, size, size))
    b = np.clip(0.7 * a + 0.3 * np.roll(a, 1, axis=-1) + 0.05 * rng.random((2, size, size)), 0, 1)
    ours = ssim_per_channel(torch.from_numpy(a), torch.from_numpy(b)).mean().item()
    ref = structural_similarity(a, b, data_range=1.0, channel_axis=0)
    assert ours == pytest.approx(ref, abs=1e-10)
    ours32 = ssim_per_channel(torch.from_numpy(a).float(), torch.from_numpy(b).float()).mean().item()
    assert ours32 == pytest.approx(ref, abs=1e-5)


def test_ssim_frames_use_g_and_b_only():
    x = torch.rand(2, 3, 32, 32)
    y = x.clone()
    y[:, 0] = torch.rand(2, 32, 32)  # R only
    assert torch.allclose(ssim(x, y), torch.ones(2))
    y[:, 2] = 0
    assert (ssim(x, y) < 0.9).all()


def test_masks_apply_to_prediction_and_target():
    g = torch.Generator().manual_seed(0)
    pred = torch.rand(1, 4, 3, 32, 32, generator=g)
    target = torch.rand(1, 4, 3, 32, 32, generator=g)
    mask = torch.zeros(1, 4, 32, 32, dtype=torch.bool)
    mask[..., 4:20, 6:26] = True
    net = LPIPS()
    clean = score_batch(pred * mask[:, :, None], target * mask[:, :, None], mask, net, "mask", 0.5)
    noise = torch.rand(1, 4, 3, 32, 32, generator=g) * ~mask[:, :, None]
    dirty = score_batch(pred + noise, target + noise.flip(-1) * ~mask[:, :, None], mask, net, "mask", 0.5)
    for metric in clean:
        for a, b in zip(clean[metric], dirty[metric], strict=True):
            torch.testing.assert_close(a.float(), b.float(), msg=metric)
    # and the mask does matter: without it the same inputs score differently
    unmasked = score_batch(pred + noise, target, torch.ones_like(mask), net, "mask", 0.5)
    assert not torch.allclose(unmasked["mse"][0], clean["mse"][0])


def static_sequences(n=3, size=32, seed=0):
    rng = np.random.default_rng(seed)
    t = FRAMES_IN + FRAMES_OUT
    scene = np.zeros((n, 1, 3, size, size), np.uint8)
    scene[:, :, 2] = (rng.random((n, 1, size, size)) > 0.7) * 230   # static structure
    scene[:, :, 1, 10:14, 10:14] = 200                                 # a parked car
    mask = np.zeros((n, t, size, size), bool)
    mask[:, :, 2:30, 4:28] = True
    frames = np.repeat(scene, t, axis=1) * mask[:, :, None]
    return frames.astype(np.uint8), mask


def test_persistence_on_a_still_scene_scores_perfectly():
    frames, mask = static_sequences()
    terms = evaluate_sequences(persistence, frames, mask, FRAMES_IN, FRAMES_OUT, lpips_net=LPIPS(),
                               batch_size=2, keep=[1])
    summary = summarise(terms, 0.1, samples=50, seed=0)
    assert summary["mse"]["mean"] == 0
    assert summary["ssim"]["mean"] == pytest.approx(1.0)
    assert summary["lpips"]["mean"] == pytest.approx(0.0, abs=1e-6)
    assert summary["dyn_survival"]["mean"] == pytest.approx(1.0)
    assert summary["static_iou"]["mean"] == 1.0
    assert len(summary["mse"]["per_horizon"]) == FRAMES_OUT
    assert summary["mse"]["horizon_s"][-1] == pytest.approx(2.5)
    assert set(terms.kept) == {1} and terms.kept[1].shape == (FRAMES_OUT, 3, 32, 32)


def test_persistence_on_a_moving_agent_degrades_with_horizon():
    frames, mask = static_sequences(n=4)
    t = FRAMES_IN + FRAMES_OUT
    for k in range(t):                                  # an agent moving 1 cell per frame
        frames[:, k, 1, 3:6, 5 + k // 2: 8 + k // 2] = 255
    terms = evaluate_sequences(persistence, frames, mask, FRAMES_IN, FRAMES_OUT, lpips_net=None, batch_size=3)
    curve = np.asarray(summarise(terms, 0.1, samples=20, seed=0)["mse"]["per_horizon"])
    assert curve[0] < curve[-1] and (np.diff(curve) >= -1e-12).all()
    assert np.isnan(terms.per_frame("lpips")).all()
    lpips = summarise(terms, 0.1, samples=20, seed=0)["lpips"]
    assert lpips["mean"] is None and lpips["ci95"] == [None, None]   # JSON null, never NaN


def test_evaluation_rejects_a_wrongly_shaped_prediction():
    frames, mask = static_sequences(n=1)
    with pytest.raises(AllogridError, match="predictor returned"):
        evaluate_sequences(lambda x: x, frames, mask, FRAMES_IN, FRAMES_OUT, lpips_net=None)
    with pytest.raises(AllogridError, match="sequence.frames_in"):
        evaluate_sequences(persistence, frames[:, :30], mask[:, :30], FRAMES_IN, FRAMES_OUT, lpips_net=None)


def test_occupancy_measures_by_hand():
    pred = torch.zeros(3, 4, 4)
    target = torch.zeros(3, 4, 4)
    target[1, 0, :] = 1.0              # 4 dynamic cells
    pred[1, 0, :2] = 0.5               # half of them, at half probability
    target[2, 2, :] = 0.9              # 4 static cells
    pred[2, 2, :3] = 0.8               # 3 found
    pred[2, 3, 0] = 0.9                # 1 invented
    pred[2, 3, 3] = 0.9                # outside the mask
    mask = torch.ones(4, 4, dtype=torch.bool)
    mask[3, 3] = False
    num, den = dynamic_survival_terms(pred, target, mask)
    assert (num / den).item() == pytest.approx(1.0 / 4)
    tp, fp, fn = (int(v) for v in static_counts(pred, target, mask, 0.5))
    assert (tp, fp, fn) == (3, 1, 1)


def test_bootstrap_interval_brackets_the_estimate_and_is_reproducible():
    rng = np.random.default_rng(1)
    num = rng.normal(1.0, 0.3, size=(40, 5))
    den = np.ones_like(num)
    lo, hi = bootstrap_ratio(num, den, samples=500, seed=3)
    mid = ratio(num, den)
    assert (lo < mid).all() and (mid < hi).all()
    lo2, hi2 = bootstrap_ratio(num, den, samples=500, seed=3)
    np.testing.assert_array_equal(lo, lo2)
    # the interval of a mean of 40 draws of sd 0.3 is about +-1.96 * 0.3 / sqrt(40)
    assert np.median(hi - lo) == pytest.approx(2 * 1.96 * 0.3 / np.sqrt(40), rel=0.25)


def test_bootstrap_of_constant_data_has_zero_width_and_skips_empty_frames():
    num = np.full((6, 3), 2.0)
    den = np.ones((6, 3))
    den[:, 2] = 0
    lo, hi = bootstrap_ratio(num * den, den, samples=100, seed=0)
    np.testing.assert_allclose(lo[:2], 2.0)
    np.testing.assert_allclose(hi[:2], 2.0)
    assert np.isnan(lo[2]) and np.isnan(hi[2])


def test_per_frame_table_rows():
    frames, mask = static_sequences(n=2)
    terms = evaluate_sequences(persistence, frames, mask, FRAMES_IN, FRAMES_OUT, lpips_net=None)
    header, rows = per_frame_table(terms, 0.1)
    assert header[:3] == ["sequence", "frame", "horizon_s"] and "lpips" in header
    assert rows.shape == (2 * FRAMES_OUT, len(header))
    assert rows[FRAMES_OUT, 0] == 1 and rows[FRAMES_OUT - 1, 2] == pytest.approx(2.5)


def test_qualitative_selection_starts_with_the_turn():
    pose = np.zeros((6, 35, 3))
    pose[4, :, 2] = np.linspace(3.0, 3.0 + 1.2, 35)   # turns left across the +-pi wrap
    pose[4, :, 2] = (pose[4, :, 2] + np.pi) % (2 * np.pi) - np.pi
    pose[2, :, 2] = np.linspace(0, 0.3, 35)
    assert heading_change_rad(pose)[4] == pytest.approx(1.2)
    picks = qualitative_indices(6, 3, pose)
    assert picks[0] == 4 and len(set(picks)) == 3
    assert qualitative_indices(2, 5, None) == [0, 1]
    assert qualitative_indices(4, 0, pose) == []
