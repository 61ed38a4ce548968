"""Ground truth of synthetic scenes that nuScenes has no table for: the static structure.

``<dataroot>/synth_truth/<scene>.npz`` holds the scene's static obstacles (buildings, walls,
poles, parked vehicles, roundabout islands) rasterised in the global frame. The grid filter's
static channel is scored against it. Cell ``occupied[i, j]`` covers
``x in origin_x + [j, j+1) * resolution`` and ``y in origin_y + [i, i+1) * resolution``
(row index grows with y, north).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from allogrid.errors import AllogridError
from allogrid.npy import load_npz

TRUTH_DIR = "synth_truth"


@dataclass(frozen=True)
class StaticMap:
    origin_xy_m: np.ndarray  # (2,) float64: global x, y of the corner of cell [0, 0]
    resolution_m: float
    occupied: np.ndarray  # (H, W) bool, row = y index, column = x index

    def lookup(self, xy_m: np.ndarray) -> np.ndarray:
        """Occupancy at global points ``xy_m`` (..., 2); False outside the map."""
        ij = np.floor((np.asarray(xy_m, dtype=np.float64) - self.origin_xy_m) / self.resolution_m)
        col, row = ij[..., 0].astype(np.int64), ij[..., 1].astype(np.int64)
        h, w = self.occupied.shape
        inside = (row >= 0) & (row < h) & (col >= 0) & (col < w)
        out = np.zeros(inside.shape, dtype=bool)
        out[inside] = self.occupied[row[inside], col[inside]]
        return out


def truth_path(dataroot: str | Path, scene: str) -> Path:
    return Path(dataroot) / TRUTH_DIR / f"{scene}.npz"


def save_static_map(path: str | Path, static: StaticMap) -> None:
    np.savez_compressed(
        path,
        origin_xy_m=np.asarray(static.origin_xy_m, dtype=np.float64),
        resolution_m=np.float64(static.resolution_m),
        occupied=np.asarray(static.occupied, dtype=bool),
    )


def load_static_map(dataroot: str | Path, scene: str) -> StaticMap:
    """The rasterised static structure of synthetic scene ``scene``."""
    path = truth_path(dataroot, scene)
    if not path.is_file():
        raise AllogridError(
            f"no static ground truth for scene {scene!r}: {path} is missing "
            "(only synthetic dataroots written by `allogrid synth` have one)"
        )
    expected = "origin_xy_m, resolution_m, occupied, written by `allogrid synth`"
    z = load_npz(path, expected)
    try:
        origin = np.asarray(z["origin_xy_m"], dtype=np.float64)
        resolution = float(z["resolution_m"])
        occupied = np.asarray(z["occupied"], dtype=bool)
    except (KeyError, TypeError, ValueError) as exc:
        raise AllogridError(f"{path} is not a valid static map (expected {expected}): {exc}") from exc
    # a NaN origin would score every cell as outside the map, and the accuracy as perfect
    if origin.shape != (2,) or not np.isfinite(origin).all() or occupied.ndim != 2 or not resolution > 0:
        raise AllogridError(f"{path}: expected a finite origin_xy_m (2,), occupied (H, W) and resolution_m > 0, "
                            f"got origin {origin.tolist()}, occupied {occupied.shape}, resolution {resolution}")
    return StaticMap(origin, resolution, occupied)
