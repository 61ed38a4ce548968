"""Mean squared error per cell and channel on G and B inside the common region (Table I).

Table I reports it x 10^-2; the factor is applied by the report, never here.
"""

from __future__ import annotations

import torch

from allogrid.metrics.masking import SCORED_CHANNELS, scored


def mse_terms(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
              over: str = "mask") -> tuple[torch.Tensor, torch.Tensor]:
    """Sum of squared errors and the number of scored values, per frame.

    pred, target: (..., 3, H, W) in [0, 1]; mask: (..., H, W) bool. Errors outside the mask
    are dropped here whether or not the frames were masked before.
    ``over="mask"`` divides by the cells inside the common region (what "per cell inside
    the region" means); ``over="frame"`` by every cell, as a plain image MSE of the blacked
    out frames would. Returns (numerator, denominator), each shaped like ``mask[..., 0, 0]``.
    """
    err = (scored(pred) - scored(target)).square() * mask.unsqueeze(-3).to(pred.dtype)
    sq = err.sum(dim=(-3, -2, -1))
    n_channels = len(SCORED_CHANNELS)
    if over == "mask":
        cells = mask.sum(dim=(-2, -1)).to(sq.dtype)
    elif over == "frame":
        cells = torch.full_like(sq, mask.shape[-1] * mask.shape[-2])
    else:
        raise ValueError(f"mse over must be 'mask' or 'frame', got {over!r}")
    return sq, cells * n_channels


def mse(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor, over: str = "mask") -> torch.Tensor:
    """Per-frame MSE; NaN for a frame whose common region is empty."""
    num, den = mse_terms(pred, target, mask, over)
    return torch.where(den > 0, num / den.clamp(min=1), torch.full_like(num, float("nan")))
