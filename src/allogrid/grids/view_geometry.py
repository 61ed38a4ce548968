"""Where a view's pixels lie: the square, heading-up frame of an ego or allo view.

The geometry of ``allogrid.grids.views`` without its rendering, in NumPy alone, so that the
readers of a grid file (Fig. 2, the common region) need no torch (docs/architecture.md, Conventions:
row 0 is the far edge ahead, column 0 the left edge).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ViewSpec:
    """Pixel centres of a view in its own frame: x forward, y left [m]."""

    size_m: float
    resolution_m: float
    ahead_m: float  # distance from the pose to the top edge

    @property
    def cells(self) -> int:
        return int(round(self.size_m / self.resolution_m))

    def forward_m(self) -> np.ndarray:  # (H,) per row
        return self.ahead_m - (np.arange(self.cells) + 0.5) * self.resolution_m

    def left_m(self) -> np.ndarray:  # (W,) per column
        return self.size_m / 2 - (np.arange(self.cells) + 0.5) * self.resolution_m

    def contains(self, fwd_m: np.ndarray, left_m: np.ndarray) -> np.ndarray:
        return ((fwd_m <= self.ahead_m) & (fwd_m > self.ahead_m - self.size_m)
                & (np.abs(left_m) <= self.size_m / 2))


def ego_spec(size_m: float, resolution_m: float) -> ViewSpec:
    return ViewSpec(size_m, resolution_m, size_m / 2)


def allo_spec(size_m: float, resolution_m: float, ahead_m: float) -> ViewSpec:
    return ViewSpec(size_m, resolution_m, ahead_m)


def pixel_world_xy(spec: ViewSpec, pose_xyyaw) -> np.ndarray:
    """Global x, y of every pixel centre, (H, W, 2) float64."""
    x0, y0, yaw = (float(v) for v in pose_xyyaw)
    fwd = spec.forward_m()[:, None]
    left = spec.left_m()[None, :]
    c, s = math.cos(yaw), math.sin(yaw)
    return np.stack(np.broadcast_arrays(x0 + c * fwd - s * left, y0 + s * fwd + c * left), axis=-1)


def world_to_view(spec: ViewSpec, pose_xyyaw, xy_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(forward, left) coordinates of global points ``xy_m`` (..., 2) in a view's frame."""
    x0, y0, yaw = (float(v) for v in pose_xyyaw)
    dx, dy = xy_m[..., 0] - x0, xy_m[..., 1] - y0
    c, s = math.cos(yaw), math.sin(yaw)
    return c * dx + s * dy, -s * dx + c * dy
