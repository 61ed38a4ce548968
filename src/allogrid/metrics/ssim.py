"""Structural similarity, batched in torch, equal to scikit-image's ``structural_similarity``.

Same definition as skimage's defaults (Wang et al. 2004 with a uniform window): a 7 x 7
uniform window, K1 = 0.01, K2 = 0.03, sample covariances (N / (N - 1)), data_range = 1,
and the mean over the windows that lie wholly inside the image (skimage computes the map
with reflected borders and then crops (7 - 1) / 2 cells on each side, which leaves exactly
the valid windows that ``avg_pool2d`` without padding produces). Channels are scored
separately and averaged, as skimage does with ``channel_axis``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from allogrid.metrics.masking import scored

WIN_SIZE = 7
K1, K2 = 0.01, 0.03


def ssim_per_channel(x: torch.Tensor, y: torch.Tensor, data_range: float = 1.0,
                     win_size: int = WIN_SIZE) -> torch.Tensor:
    """Mean SSIM of every (H, W) plane of ``x`` and ``y`` (..., H, W); returns (...)."""
    if x.shape != y.shape:
        raise ValueError(f"ssim: shapes differ, {tuple(x.shape)} vs {tuple(y.shape)}")
    h, w = x.shape[-2:]
    if h < win_size or w < win_size:
        raise ValueError(f"ssim: images of {h}x{w} are smaller than the {win_size}x{win_size} window")
    lead = x.shape[:-2]
    x = x.reshape(-1, 1, h, w)
    y = y.reshape(-1, 1, h, w)
    # one pooling call for the five local moments
    moments = F.avg_pool2d(torch.cat([x, y, x * x, y * y, x * y], dim=1), win_size, stride=1)
    ux, uy, uxx, uyy, uxy = moments.unbind(dim=1)
    cov_norm = win_size**2 / (win_size**2 - 1)
    vx = cov_norm * (uxx - ux * ux)
    vy = cov_norm * (uyy - uy * uy)
    vxy = cov_norm * (uxy - ux * uy)
    c1 = (K1 * data_range) ** 2
    c2 = (K2 * data_range) ** 2
    s = ((2 * ux * uy + c1) * (2 * vxy + c2)) / ((ux * ux + uy * uy + c1) * (vx + vy + c2))
    return s.mean(dim=(-2, -1)).reshape(lead)


def ssim(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Per-frame SSIM of (..., 3, H, W) frames in [0, 1]: mean over the G and B channels."""
    return ssim_per_channel(scored(pred), scored(target), data_range=1.0).mean(dim=-1)
