"""Ego-centric and allo-centric images rendered from one filter state.

Both views are square, ``size_m`` wide, ``resolution_m`` per pixel, heading up: row 0 is
the far edge ahead, column 0 the left edge (docs/architecture.md, Conventions). They differ only in
the pose they hang from:

- **ego**: the ego pose of the frame itself, the ego at the image centre;
- **allo**: the ego pose of the sequence's first frame (the anchor), with
  ``allo_behind_m`` behind it and ``allo_ahead_m`` ahead (paper, Section IV-A).

Each pixel centre is placed in the world and the filter's probability grids are sampled
there (bilinear by default: both views are resamplings of the same world-aligned state,
so a rotated view must interpolate; ``nearest`` keeps hard cell edges). Pixels beyond the
filter grid are unknown. Channels: R = P(unknown), G = P(dynamic), B = P(static), as
float in [0, 1]; ``quantise`` turns them into the stored uint8.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import torch
import torch.nn.functional as F

# the geometry lives apart so that readers of a grid file need no torch; these names stay here too
from allogrid.grids.view_geometry import (  # noqa: F401
    ViewSpec,
    allo_spec,
    ego_spec,
    pixel_world_xy,
    world_to_view,
)

UNKNOWN, DYNAMIC, STATIC = 0, 1, 2


@functools.lru_cache(maxsize=16)
def _axes(spec: ViewSpec, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """A view's (H, 1) forward and (1, W) left pixel offsets on ``device``, uploaded once."""
    fwd = torch.as_tensor(spec.forward_m(), dtype=torch.float32, device=device)
    left = torch.as_tensor(spec.left_m(), dtype=torch.float32, device=device)
    return fwd[:, None], left[None, :]


def sample_grid(filt, spec: ViewSpec, pose_xyyaw) -> torch.Tensor:
    """(1, H, W, 2) ``grid_sample`` coordinates of a view's pixel centres in the filter grid."""
    # pixel centres in the filter's local frame, built where the state lives: the pose
    # enters as host scalars (relative to the scene's reference, so float32 keeps mm)
    x0, y0, yaw = (float(v) for v in pose_xyyaw)
    x0 -= float(filt.reference_xy_m[0])
    y0 -= float(filt.reference_xy_m[1])
    c, s = math.cos(yaw), math.sin(yaw)
    fwd, left = _axes(spec, filt.device)
    xy_local = torch.stack(torch.broadcast_tensors(x0 + c * fwd - s * left, y0 + s * fwd + c * left), dim=-1)
    return filt.geom.normalised(xy_local)[None]


def image_layers(filt) -> tuple[torch.Tensor, ...]:
    """Four (n, n) layers an image samples from the filter state: R, G, B and the coverage
    (ones: a pixel partly beyond the grid samples less than one of it)."""
    return filt.unknown, filt.dynamic, filt.static, torch.ones_like(filt.static)


def image_from_samples(out: torch.Tensor) -> torch.Tensor:
    """(3, H, W) float image from the (4, H, W) samples of :func:`image_layers`: what the
    pixel did not cover is unknown."""
    image = out[:3].clone()
    image[UNKNOWN] += 1.0 - out[3]
    return image.clamp_(0.0, 1.0)


def sample_views(filt, layers: torch.Tensor, views, mode: str = "bilinear") -> list[torch.Tensor]:
    """``layers`` (C, n, n) of the filter grid sampled at the pixel centres of each
    ``(spec, pose)`` in ``views``: a list of (C, H, W).

    Views of one size share a single ``grid_sample`` call (their sample grids stacked along
    the rows), so the layers are built once per frame, not once per view; every pixel is
    sampled exactly as it would be alone.
    """
    grids = [sample_grid(filt, spec, pose) for spec, pose in views]
    out = []
    k = 0
    while k < len(grids):  # runs of consecutive views of one size
        j = k + 1
        while j < len(grids) and grids[j].shape == grids[k].shape:
            j += 1
        stacked = torch.cat(grids[k:j], dim=1)
        sampled = F.grid_sample(layers[None], stacked, mode=mode, padding_mode="zeros", align_corners=False)[0]
        out.extend(sampled.split(grids[k].shape[1], dim=1))
        k = j
    return out


def render(filt, spec: ViewSpec, pose_xyyaw, mode: str = "bilinear") -> torch.Tensor:
    """(3, H, W) float image (R unknown, G dynamic, B static) of the filter's state."""
    (out,) = sample_views(filt, torch.stack(image_layers(filt)), [(spec, pose_xyyaw)], mode)
    return image_from_samples(out)


def quantise(image: torch.Tensor) -> np.ndarray:
    """Probabilities in [0, 1] to uint8 x255, rounded."""
    return (image * 255.0 + 0.5).clamp_(0, 255).to(torch.uint8).cpu().numpy()
