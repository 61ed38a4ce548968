"""The velocity end-point error (allogrid.metrics.velocity_error) on hand-made grids: a blob
moving at a known velocity, predicted by the filter's extrapolation with the right and a wrong one."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from allogrid.errors import AllogridError
from allogrid.metrics.evaluate import evaluate_sequences, per_frame_table, summarise
from allogrid.metrics.velocity_error import velocity_error_terms
from allogrid.models.baselines import MIN_MOVED_MASS, extrapolated_velocity, filter_extrapolation

H = W = 24
N, FIN, FOUT = 2, 2, 4
V = (1.0, 0.0)  # the blob's velocity, px a frame (v_col, v_row); here 1 px a frame is 1 m/s


def blob_windows(v=V):
    """N windows of FIN + FOUT frames: a 6 x 6 blob of P(dynamic) = 1 moving at ``v`` px a
    frame from column 4, row 8, and the filter's velocity ``v`` on it at every frame (m/s)."""
    t = FIN + FOUT
    frames = np.zeros((N, t, 3, H, W), np.uint8)
    velocity = np.zeros((N, t, 2, H, W), np.float16)
    for k in range(t):
        c, r = 4 + round(k * v[0]), 8 + round(k * v[1])
        frames[:, k, 1, r:r + 6, c:c + 6] = 255
        velocity[:, k, 0, r:r + 6, c:c + 6] = v[0]
        velocity[:, k, 1, r:r + 6, c:c + 6] = v[1]
    return frames, np.ones((N, t, H, W), bool), velocity


def scored(predicted_v, frames=None, masks=None, velocity=None, samples=20):
    """EPE and coverage of the extrapolation given ``predicted_v`` at the last input frame."""
    frames, masks, velocity = (blob_windows() if frames is None else (frames, masks, velocity))
    last_v = np.zeros((N, 2, H, W), np.float32)
    last_v[:, 0], last_v[:, 1] = predicted_v
    last_v *= frames[:, FIN - 1, 1] > 0

    def predict(x, v):
        return filter_extrapolation(x[:, -1], v, FOUT)

    def predict_velocity(x, v):
        return extrapolated_velocity(x[:, -1], v, FOUT)

    terms = evaluate_sequences(predict, frames, masks, FIN, FOUT, lpips_net=None, velocity=last_v,
                               predict_velocity=predict_velocity, future_velocity=velocity[:, FIN:])
    return terms, summarise(terms, 0.1, samples=samples, seed=0)


def test_the_right_velocity_has_no_end_point_error():
    _, out = scored(V)
    assert out["epe"]["per_horizon"] == [pytest.approx(0.0, abs=1e-6)] * FOUT
    assert out["epe"]["ci95"] == [pytest.approx(0.0, abs=1e-6)] * 2
    # the moved blob lies on the true one: every true moving cell has a predicted velocity
    assert out["epe_coverage"]["per_horizon"] == [1.0] * FOUT


def test_a_wrong_velocity_is_off_by_the_difference_where_it_is_predicted():
    # half a pixel a frame too fast downwards: the carried velocity is (1, 0.5) wherever the moved
    # mass lands (bilinear shares of one velocity), so the error is 0.5 on every covered cell
    terms, out = scored((1.0, 0.5))
    assert out["epe"]["per_horizon"] == [pytest.approx(0.5, abs=1e-5)] * FOUT
    assert out["epe"]["mean"] == pytest.approx(0.5, abs=1e-5)
    # the blob drifts off the true one, half a row a frame: the true cells it still covers shrink
    cov = out["epe_coverage"]["per_horizon"]
    assert cov[0] == 1.0 and all(a >= b for a, b in zip(cov, cov[1:], strict=False)) and cov[-1] < 1.0
    assert terms.den["epe_coverage"][0].tolist() == [36.0] * FOUT  # the true blob's cells, every frame
    header, rows = per_frame_table(terms, 0.1)
    assert header[-2:] == ["epe", "epe_coverage"]
    assert rows[:FOUT, -2] == pytest.approx([0.5] * FOUT, abs=1e-5)


def test_a_model_without_a_velocity_prediction_has_null_not_zero():
    frames, masks, velocity = blob_windows()
    terms = evaluate_sequences(lambda x: x[:, -1:].expand(-1, FOUT, -1, -1, -1), frames, masks, FIN, FOUT,
                               lpips_net=None)
    out = summarise(terms, 0.1, samples=20, seed=0)
    for metric in ("epe", "epe_coverage"):
        assert out[metric]["mean"] is None and out[metric]["ci95"] == [None, None]
        assert out[metric]["per_horizon"] == [None] * FOUT
    assert out["mse"]["mean"] is not None
    _, rows = per_frame_table(terms, 0.1)
    assert np.isnan(rows[:, -2:]).all()  # empty in the per-frame CSV


def test_terms_count_only_dynamic_cells_with_a_reference_and_a_prediction():
    target = torch.zeros(3, H, W)
    target[1, 2:4, 2:6] = 1.0                    # 8 dynamic cells
    target[1, 10, 10] = 0.4                      # below the threshold: not scored
    ref = torch.zeros(2, H, W)
    ref[0, 2:4, 2:5] = 3.0                       # the reference has no estimate at column 5
    ref[0, 10, 10] = 3.0
    pred = torch.zeros(2, H, W)
    pred[1, 2:4, 2:6] = 4.0                      # (0, 4) against (3, 0): 5 m/s off
    covered = torch.zeros(H, W, dtype=torch.bool)
    covered[2, 2:6] = True                       # the prediction has a velocity on row 2 only
    mask = torch.ones(H, W, dtype=torch.bool)
    mask[2, 4] = False                           # outside the common region
    terms = {k: (float(a), float(b)) for k, (a, b) in velocity_error_terms(pred, covered, ref, target, mask).items()}
    # scored: rows 2-3, columns 2-4, less (2, 4) = 5 cells; covered among them: (2, 2), (2, 3)
    assert terms == {"epe": (10.0, 2.0), "epe_coverage": (2.0, 5.0)}
    empty = velocity_error_terms(pred, covered, ref, torch.zeros(3, H, W), mask)
    assert {k: (float(a), float(b)) for k, (a, b) in empty.items()} == {"epe": (0.0, 0.0), "epe_coverage": (0.0, 0.0)}


def test_extrapolated_velocity_is_the_mass_weighted_mean_and_ignores_cells_without_an_estimate():
    last = torch.zeros(1, 3, H, W)
    last[0, 1, 5, 5] = 1.0
    last[0, 1, 5, 7] = 0.5
    last[0, 1, 12, 12] = 1.0                     # no estimate: held in place, but given no velocity
    v = torch.zeros(1, 2, H, W)
    v[0, 0, 5, 5] = 2.0                          # lands on (5, 7) at step 1
    v[0, 1, 5, 7] = 1.0                          # lands on (6, 7) at step 1
    v[0, 0, 5, 7] = 0.0
    field, covered = extrapolated_velocity(last, v, 2)
    assert field.shape == (1, 2, 2, H, W) and covered.shape == (1, 2, H, W)
    assert covered[0, 0].sum() == 2 and covered[0, 0, 5, 7] and covered[0, 0, 6, 7] and not covered[0, 0, 12, 12]
    assert field[0, 0, :, 5, 7].tolist() == [2.0, 0.0] and field[0, 0, :, 6, 7].tolist() == [0.0, 1.0]
    # two masses landing on one cell: their mass-weighted mean velocity
    v2 = torch.zeros(1, 2, H, W)
    v2[0, 0, 5, 5] = 1.0                         # mass 1 to (5, 6)
    v2[0, 0, 5, 7] = -1.0                        # mass 0.5 to (5, 6)
    field, covered = extrapolated_velocity(last, v2, 1)
    assert field[0, 0, 0, 5, 6].item() == pytest.approx((1.0 - 0.5) / 1.5)
    # where the moved mass is below the threshold, no velocity
    tiny = last.clone()
    tiny[0, 1, 5, 5] = MIN_MOVED_MASS / 2
    _, covered = extrapolated_velocity(tiny, v, 1)
    assert not covered[0, 0, 5, 7] and covered[0, 0, 6, 7]


def test_a_future_velocity_of_another_shape_or_not_finite_is_refused():
    frames, masks, velocity = blob_windows()
    with pytest.raises(AllogridError, match=r"\(N, frames_out, 2, H, W\) = \(2, 4, 2, 24, 24\)"):
        evaluate_sequences(lambda x, v: x[:, -1:].expand(-1, FOUT, -1, -1, -1), frames, masks, FIN, FOUT,
                           lpips_net=None, velocity=np.zeros((N, 2, H, W), np.float32),
                           predict_velocity=lambda x, v: extrapolated_velocity(x[:, -1], v, FOUT),
                           future_velocity=velocity[:, FIN + 1:])
    bad = velocity.copy()
    bad[1, FIN + 2, 0, 0, 0] = np.inf
    with pytest.raises(AllogridError, match=r"future velocities of test sequences \[1\] are not finite"):
        scored(V, frames, masks, bad)
