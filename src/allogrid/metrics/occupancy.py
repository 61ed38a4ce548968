"""Measures the paper argues with but does not tabulate (Section I and V-C).

- **Surviving dynamic occupancy**: sum of predicted P(dynamic) over the sum of the target's,
  inside the common region, at each horizon. 1 means the agents keep their mass; the
  paper's "vanishing agents" show as a curve falling towards 0.
- **Static structure**: the B channel thresholded at ``static_threshold`` in prediction and
  target; recall (how much of the target's static structure is still predicted) and IoU
  (also penalising static cells the prediction invents), per horizon. The paper's claim is
  that ego-centric grids lose this structure at turns.

Each is kept as per-frame numerator and denominator counts, so that a horizon's value over
the test set is a ratio of sums (a frame with little occupancy weighs little, and no
frame divides by zero).
"""

from __future__ import annotations

import torch

from allogrid.metrics.masking import DYNAMIC, STATIC


def dynamic_survival_terms(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor):
    """(sum predicted G, sum target G) inside ``mask``, per frame of (..., 3, H, W)."""
    m = mask.to(pred.dtype)
    return ((pred[..., DYNAMIC, :, :] * m).sum(dim=(-2, -1)),
            (target[..., DYNAMIC, :, :] * m).sum(dim=(-2, -1)))


def static_counts(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor, threshold: float):
    """(true positives, false positives, false negatives) of thresholded B inside ``mask``."""
    p = (pred[..., STATIC, :, :] > threshold) & mask
    t = (target[..., STATIC, :, :] > threshold) & mask
    tp = (p & t).sum(dim=(-2, -1))
    fp = (p & ~t).sum(dim=(-2, -1))
    fn = (~p & t).sum(dim=(-2, -1))
    return tp, fp, fn
