"""Lidar sweep files: nuScenes' ``.pcd.bin`` (float32 x, y, z, intensity, ring per point)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from allogrid.errors import AllogridError

POINT_DIMS = 5  # x, y, z, intensity, ring: nuScenes' .pcd.bin layout
MAX_ABS_COORD_M = 1000.0  # no lidar return is a kilometre away: larger values mean garbage


def read_points(path: str | Path) -> np.ndarray:
    """A ``.pcd.bin`` as (N, 5) float32, refusing truncated or non-finite files."""
    path = Path(path)
    if not path.is_file():
        raise AllogridError(f"lidar sweep file is missing: {path}")
    # the size on disk, not what fromfile read: a cut inside a float is dropped by fromfile
    size = path.stat().st_size
    if size % (POINT_DIMS * 4):
        raise AllogridError(
            f"lidar sweep {path} is truncated or corrupt: {size} bytes is not a whole "
            f"number of {POINT_DIMS} x float32 points (x, y, z, intensity, ring; {POINT_DIMS * 4} bytes each)"
        )
    if size == 0:
        raise AllogridError(f"lidar sweep {path} holds no points (expected {POINT_DIMS} x float32 per point)")
    points = np.fromfile(path, dtype=np.float32).reshape(-1, POINT_DIMS)
    if not np.isfinite(points).all() or (np.abs(points[:, :3]) > MAX_ABS_COORD_M).any():
        raise AllogridError(
            f"lidar sweep {path} is corrupt: non-finite or implausible coordinates "
            f"(expected |x|, |y|, |z| <= {MAX_ABS_COORD_M:g} m)"
        )
    return points
