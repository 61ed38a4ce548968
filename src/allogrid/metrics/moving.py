"""Scores of the moving part of the scene, which whole-grid MSE and SSIM dilute.

Most cells of a grid are static or free, so persistence scores well on the whole grid while
saying nothing about where the agents go. The 4-D occupancy forecasting literature reports
the moving part apart; here, inside the common region and with a cell *dynamic* when its
P(dynamic) (G) is at least ``DYNAMIC_THRESHOLD``:

- **dynamic MSE**: the squared error of G over the cells that are dynamic in the target or
  in the prediction (the union: a model is charged both for agents it loses and for agents
  it invents), per such cell.
- **dynamic recall**: the share of the target's dynamic cells with a predicted dynamic cell
  within one cell (8-neighbourhood, a 3 x 3 max-pool dilation of the prediction);
- **dynamic precision**: the share of the predicted dynamic cells with a target dynamic
  cell within one cell. The one-cell tolerance keeps a one-cell offset of an agent, which
  resizing and the filter's own quantisation make, from counting as a miss and a false
  alarm at once.

Each is a per-frame (numerator, denominator) pair of counts, as in ``occupancy.py``, so a
horizon's value over the test set is a ratio of sums. Empty cases have defined terms, never
NaN: a frame with no dynamic cell in target or prediction gives (0, 0) for the dynamic MSE;
a frame whose target has no dynamic cell gives recall (0, 0) (nothing to recall), and one
whose prediction has none gives precision (0, 0) (nothing claimed). Such a frame adds
nothing to the test set's ratio; only a test set where no frame has any is undefined (null
in the metrics JSON, as every ratio with a zero denominator).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from allogrid.metrics.masking import DYNAMIC

DYNAMIC_THRESHOLD = 0.5


def dynamic_cells(frames: torch.Tensor, mask: torch.Tensor, threshold: float = DYNAMIC_THRESHOLD) -> torch.Tensor:
    """(..., H, W) bool: P(dynamic) of (..., 3, H, W) frames at least ``threshold``, inside ``mask``."""
    return (frames[..., DYNAMIC, :, :] >= threshold) & mask


def within_one_cell(cells: torch.Tensor) -> torch.Tensor:
    """(..., H, W) bool: the cells with a True cell of ``cells`` in their 3 x 3 neighbourhood."""
    lead, (h, w) = cells.shape[:-2], cells.shape[-2:]
    flat = cells.reshape(-1, 1, h, w).to(torch.float32)
    return (F.max_pool2d(flat, kernel_size=3, stride=1, padding=1) > 0).reshape(*lead, h, w)


def moving_terms(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
                 threshold: float = DYNAMIC_THRESHOLD) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
    """(numerator, denominator) per frame of ``dyn_mse``, ``dyn_recall``, ``dyn_precision``.

    pred, target: (..., 3, H, W) in [0, 1]; mask: (..., H, W) bool, the common region.
    """
    pred_dyn = dynamic_cells(pred, mask, threshold)
    true_dyn = dynamic_cells(target, mask, threshold)
    union = (pred_dyn | true_dyn).to(pred.dtype)
    sq = (pred[..., DYNAMIC, :, :] - target[..., DYNAMIC, :, :]).square() * union
    recalled = true_dyn & within_one_cell(pred_dyn)
    confirmed = pred_dyn & within_one_cell(true_dyn)

    def count(cells: torch.Tensor) -> torch.Tensor:
        return cells.sum(dim=(-2, -1)).to(pred.dtype)

    return {
        "dyn_mse": (sq.sum(dim=(-2, -1)), union.sum(dim=(-2, -1))),
        "dyn_recall": (count(recalled), count(true_dyn)),
        "dyn_precision": (count(confirmed), count(pred_dyn)),
    }
