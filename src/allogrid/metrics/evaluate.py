"""Scoring a predictor on the test sequences: every metric, every predicted frame, batched.

The predictor is any callable from (B, frames_in, 3, H, W) float in [0, 1] to
(B, frames_out, 3, H, W); the command wraps ``allogrid.models.predict``. Given ``velocity``
(the filter's, at the last input frame), it is called with the batch's velocity as a
second argument; given ``ego_motion`` (the future ego poses in the last input's view, for the
oracle of the ego's own motion), with the batch's as the keyword ``ego_motion``. Given
``predict_velocity`` and ``future_velocity`` (for the models that predict a velocity field,
and the filter's velocity at the future frames), the velocity end-point error is scored too
(``velocity_error.py``); without, its terms are 0 / 0 (null). Per sequence and
predicted frame each metric is kept as a numerator and a denominator (see
``bootstrap.py``), so that the per-horizon values, the 2.5 s averages of Table I and their
bootstrap intervals all come from one array per metric.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from allogrid.errors import AllogridError
from allogrid.metrics.bootstrap import bootstrap_ratio, ratio
from allogrid.metrics.lpips import LPIPS, lpips_distance
from allogrid.metrics.masking import apply_mask, zero_unknown
from allogrid.metrics.moving import moving_terms
from allogrid.metrics.mse import mse
from allogrid.metrics.names import METRICS
from allogrid.metrics.occupancy import dynamic_survival_terms, static_counts
from allogrid.metrics.ssim import ssim
from allogrid.metrics.velocity_error import velocity_error_terms
from allogrid.progress import progress

log = logging.getLogger(__name__)

Predict = Callable[[torch.Tensor], torch.Tensor]
# (inputs, velocity) -> the predicted velocity (B, frames_out, 2, H, W) in m/s and where it has one (B, frames_out, H, W)
PredictVelocity = Callable[[torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


@dataclass
class Terms:
    """Per-sequence, per-predicted-frame numerators and denominators, (N, frames_out) each."""

    num: dict[str, np.ndarray]
    den: dict[str, np.ndarray]
    kept: dict[int, np.ndarray] = field(default_factory=dict)  # sequence -> (frames_out, 3, H, W) uint8

    def per_frame(self, metric: str) -> np.ndarray:
        d = self.den[metric]
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(d > 0, self.num[metric] / np.where(d > 0, d, 1), np.nan)


def score_batch(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor, lpips_net: LPIPS | None,
                mse_over: str, static_threshold: float) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
    """(numerator, denominator) per metric for frames (B, T, 3, H, W), mask (B, T, H, W)."""
    pred = apply_mask(pred, mask)
    target = apply_mask(target, mask)
    valid = mask.any(dim=(-2, -1)).to(pred.dtype)
    out = {
        "mse": (torch.nan_to_num(mse(pred, target, mask, over=mse_over)) * valid, valid),
        "ssim": (ssim(pred, target) * valid, valid),
    }
    if lpips_net is not None:
        out["lpips"] = (lpips_distance(lpips_net, zero_unknown(pred), zero_unknown(target)) * valid, valid)
    out["dyn_survival"] = dynamic_survival_terms(pred, target, mask)
    tp, fp, fn = static_counts(pred, target, mask, static_threshold)
    out["static_recall"] = (tp, tp + fn)
    out["static_iou"] = (tp, tp + fp + fn)
    out.update(moving_terms(pred, target, mask))
    return out


def velocity_batch_terms(predict_velocity: PredictVelocity, inputs: torch.Tensor, velocity: torch.Tensor,
                         reference: np.ndarray, target: torch.Tensor, mask: torch.Tensor,
                         start: int) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
    """The end-point error terms of one batch, ``reference`` its rows of the future velocity
    (m/s, float16 as stored), refused if not finite (rows from ``start``)."""
    ref = torch.from_numpy(np.array(reference, np.float32)).to(target.device)
    bad = ~torch.isfinite(ref).flatten(1).all(dim=1)
    if bad.any():
        rows = (torch.nonzero(bad).flatten()[:5] + start).tolist()
        raise AllogridError(f"the filter's future velocities of test sequences {rows} are not finite "
                            "(test_future_velocity_<size>.npy: expected m/s from the grid filter)")
    pred_velocity, covered = predict_velocity(inputs, velocity)
    if pred_velocity.shape != ref.shape or covered.shape != ref.shape[:2] + ref.shape[3:]:
        raise AllogridError(f"the predictor's velocity is {tuple(pred_velocity.shape)} (where it has one: "
                            f"{tuple(covered.shape)}), expected {tuple(ref.shape)}")
    return velocity_error_terms(pred_velocity.to(target.device).float(), covered.to(target.device), ref, target, mask)


def evaluate_sequences(predict: Predict, frames_u8: np.ndarray, masks: np.ndarray, frames_in: int,
                       frames_out: int, *, lpips_net: LPIPS | None, batch_size: int = 8,
                       device: str | torch.device = "cpu", mse_over: str = "mask",
                       static_threshold: float = 0.5, keep: Sequence[int] = (),
                       velocity: np.ndarray | None = None, ego_motion: np.ndarray | None = None,
                       predict_velocity: PredictVelocity | None = None,
                       future_velocity: np.ndarray | None = None) -> Terms:
    """Score ``predict`` on test sequences ``frames_u8`` (N, T, 3, H, W) uint8 and ``masks`` (N, T, H, W).

    ``keep``: sequence indices whose (masked) predictions are returned, for the figures.
    ``velocity``: (N, 2, H, W) pixels per frame at the last input frame, for predictors that
    read the filter's velocity (``predict(inputs, velocity)``).
    ``ego_motion``: (N, frames_out, 3), for predictors given the future ego poses
    (``predict(inputs, ego_motion=...)``).
    ``predict_velocity``, ``future_velocity``: for a predictor of a velocity field,
    ``predict_velocity(inputs, velocity)`` and the reference (N, frames_out, 2, H, W) m/s.
    """
    n, t = frames_u8.shape[:2]
    if t < frames_in + frames_out:
        raise AllogridError(f"test sequences have {t} frames, but sequence.frames_in + sequence.frames_out "
                            f"= {frames_in + frames_out}")
    if masks.shape != (n, t, *frames_u8.shape[-2:]):
        raise AllogridError(f"test masks {masks.shape} do not match the test frames {frames_u8.shape}")
    if velocity is not None and velocity.shape != (n, 2, *frames_u8.shape[-2:]):
        raise AllogridError(f"test velocities {velocity.shape} do not match the test frames {frames_u8.shape}")
    if ego_motion is not None and ego_motion.shape != (n, frames_out, 3):
        raise AllogridError(f"test ego motions {ego_motion.shape} do not match (N, frames_out, 3) = {(n, frames_out, 3)}")
    if predict_velocity is not None and (velocity is None or future_velocity is None
                                         or future_velocity.shape != (n, frames_out, 2, *frames_u8.shape[-2:])):
        raise AllogridError(f"a velocity predictor is scored with the last input's velocity and the future frames' "
                            f"(N, frames_out, 2, H, W) = {(n, frames_out, 2, *frames_u8.shape[-2:])}, got "
                            f"{None if future_velocity is None else future_velocity.shape}")
    device = torch.device(device)
    if lpips_net is not None:
        lpips_net = lpips_net.to(device)
    num = {m: np.zeros((n, frames_out)) for m in METRICS}
    den = {m: np.zeros((n, frames_out)) for m in METRICS}
    kept: dict[int, np.ndarray] = {}
    keep = set(int(k) for k in keep)
    target_slice = slice(frames_in, frames_in + frames_out)
    for start in progress(range(0, n, batch_size), desc="evaluate", unit="batch"):
        stop = min(start + batch_size, n)
        chunk = torch.from_numpy(np.array(frames_u8[start:stop]))  # memmaps are read-only
        inputs = chunk[:, :frames_in].to(device).float() / 255.0
        target = chunk[:, target_slice].to(device).float() / 255.0
        mask = torch.from_numpy(np.array(masks[start:stop, target_slice])).to(device)
        with torch.inference_mode():
            extra = () if velocity is None else (torch.from_numpy(np.array(velocity[start:stop], np.float32)).to(device),)
            poses = {} if ego_motion is None else {"ego_motion": torch.from_numpy(
                np.array(ego_motion[start:stop], np.float32)).to(device)}
            pred = predict(inputs, *extra, **poses).to(device).float().clamp(0.0, 1.0)
            if pred.shape != target.shape:
                raise AllogridError(f"the predictor returned {tuple(pred.shape)}, expected {tuple(target.shape)} "
                                    "(was it trained with other sequence.frames_out?)")
            terms = score_batch(pred, target, mask, lpips_net, mse_over, static_threshold)
            if predict_velocity is not None:
                terms.update(velocity_batch_terms(predict_velocity, inputs, extra[0], future_velocity[start:stop],
                                                  target, mask, start))
        for metric, (a, b) in terms.items():
            num[metric][start:stop] = a.cpu().double().numpy()
            den[metric][start:stop] = b.cpu().double().numpy()
        for i in keep.intersection(range(start, stop)):
            frames = apply_mask(pred[i - start], mask[i - start])
            kept[i] = (frames * 255).round().to(torch.uint8).cpu().numpy()
    if lpips_net is None:
        num["lpips"][:] = np.nan
        den["lpips"][:] = 0
    return Terms(num, den, kept)


def _finite(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def summarise(terms: Terms, dt_s: float, samples: int, seed: int) -> dict:
    """Horizon average with its 95% interval, and per-horizon curves with bands, per metric."""
    out = {}
    for metric in METRICS:
        num, den = terms.num[metric], terms.den[metric]
        frames_out = num.shape[1]
        # sequence-level sums: the 2.5 s average is over every scored frame of every sequence
        seq_num, seq_den = num.sum(axis=1), den.sum(axis=1)
        lo, hi = bootstrap_ratio(seq_num, seq_den, samples, seed)
        h_lo, h_hi = bootstrap_ratio(num, den, samples, seed)
        out[metric] = {
            "mean": _finite(ratio(seq_num, seq_den)),
            "ci95": [_finite(lo), _finite(hi)],
            "horizon_s": [round((k + 1) * dt_s, 6) for k in range(frames_out)],
            "per_horizon": [_finite(v) for v in ratio(num, den)],
            "per_horizon_ci95": [[_finite(v) for v in h_lo], [_finite(v) for v in h_hi]],
            # the horizon sums of every test sequence, so that two models scored on the same
            # sequences (allo and ego) can be compared pair by pair (report: allo - ego)
            "per_sequence": {"num": [float(v) for v in seq_num], "den": [float(v) for v in seq_den]},
        }
    return out


def per_frame_table(terms: Terms, dt_s: float) -> tuple[list[str], np.ndarray]:
    """Header and (N * frames_out, 3 + len(METRICS)) rows of the per-frame CSV."""
    n, frames_out = terms.num["mse"].shape
    seq, frame = np.meshgrid(np.arange(n), np.arange(1, frames_out + 1), indexing="ij")
    columns = [seq, frame, np.round(frame * dt_s, 6), *(terms.per_frame(m) for m in METRICS)]
    return ["sequence", "frame", "horizon_s", *METRICS], np.stack([c.ravel() for c in columns], axis=1)
