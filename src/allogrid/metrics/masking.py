"""Which part of a predicted frame is scored: the G and B channels inside the common region.

Paper, Section V-A: both grids are blacked out outside the region that the allo-centric
and the ego-centric grids have in common, so that neither is scored on cells the other
never saw. The sequences stage already zeroes the test frames there; the prediction is
zeroed here too, or a network would be charged for (or rewarded by) what it paints outside.
"""

from __future__ import annotations

import torch

# RGB = P(unknown), P(dynamic), P(static) (docs/architecture.md, Conventions); R is left out of the
# metrics because a zeroed R channel would score perfectly and inflate the mean.
DYNAMIC, STATIC = 1, 2
SCORED_CHANNELS = (DYNAMIC, STATIC)


def apply_mask(frames: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Zero ``frames`` (..., 3, H, W) outside ``mask`` (..., H, W)."""
    return frames * mask.unsqueeze(-3).to(frames.dtype)


def scored(frames: torch.Tensor) -> torch.Tensor:
    """The G and B channels of (..., 3, H, W) frames, as (..., 2, H, W)."""
    return frames[..., list(SCORED_CHANNELS), :, :]


def zero_unknown(frames: torch.Tensor) -> torch.Tensor:
    """(..., 3, H, W) frames with R set to 0: LPIPS needs three channels but must not see R."""
    out = frames.clone()
    out[..., 0, :, :] = 0
    return out
