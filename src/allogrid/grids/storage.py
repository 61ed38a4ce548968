"""The per-scene grid file: one compressed ``.npz`` that numpy alone can read.

Arrays (S windows of T frames, H x W pixels; see docs/grids.md for the full description):

=================  =======  ==============  ==============================================
name               dtype    shape           meaning
=================  =======  ==============  ==============================================
``ego``            uint8    (S, T, 3, H, W)  ego view; R, G, B = P(unknown), P(dynamic),
                                             P(static), x255 rounded
``allo``           uint8    (S, T, 3, H, W)  allo view of the window's anchor, same channels
``ego_velocity``   float16  (S, T, 2, H, W)  the filter's per-cell velocity in the ego view's
                                             image axes (v_col right, v_row down), m/s over
                                             the ground; 0 where no particle voted
``allo_velocity``  float16  (S, T, 2, H, W)  the same in the allo view's image axes
``common_ego``     bool     (S, T, H, W)     common region in ego pixels
``common_allo``    bool     (S, T, H, W)     common region in allo pixels
``window_start``   int32    (S,)             first frame of each window (10 Hz frame index)
``ego_pose``       float64  (S, T, 3)        ego x, y [m], yaw [rad], global frame
``anchor_pose``    float64  (S, 3)           pose the allo view hangs from (= ego_pose[:, 0])
``timestamp_us``   int64    (S, T)           lidar sweep time of every frame
``meta``           str      ()               JSON: format version, geometry, parameters
=================  =======  ==============  ==============================================

Row 0 is the far edge ahead, column 0 the left edge. Written atomically (complete or
absent).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from allogrid.atomic import atomic_path
from allogrid.errors import AllogridError

# 2: the per-view velocity arrays (a version-1 file lacks them: rerun `allogrid grids`)
FORMAT_VERSION = 2
REQUIRED = {
    "ego": np.uint8, "allo": np.uint8, "ego_velocity": np.float16, "allo_velocity": np.float16,
    "common_ego": np.bool_, "common_allo": np.bool_,
    "window_start": np.int32, "ego_pose": np.float64, "anchor_pose": np.float64,
    "timestamp_us": np.int64,
}


def write(path: str | Path, arrays: dict[str, np.ndarray], meta: dict) -> None:
    for name, dtype in REQUIRED.items():
        if name not in arrays:
            raise ValueError(f"grid file needs array {name!r}")
        arrays[name] = np.asarray(arrays[name], dtype=dtype)
    meta = {"format_version": FORMAT_VERSION, **meta}
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, meta=np.array(json.dumps(meta, sort_keys=True)), **arrays)


def read(path: str | Path) -> tuple[dict[str, np.ndarray], dict]:
    """All arrays and the parsed meta of a grid file; AllogridError if it is not one."""
    path = Path(path)
    if not path.is_file():
        raise AllogridError(f"grid file not found: {path} (written by `allogrid grids`)")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise AllogridError(f"{path} is not a readable .npz grid file: {exc}") from exc
    missing = [k for k in [*REQUIRED, "meta"] if k not in arrays]
    if missing:
        raise AllogridError(f"{path} lacks arrays {missing} (expected a file of `allogrid grids`)")
    meta = json.loads(str(arrays.pop("meta")))
    if meta.get("format_version") != FORMAT_VERSION:
        raise AllogridError(
            f"{path} has grid format version {meta.get('format_version')}, expected {FORMAT_VERSION} "
            "(rerun `allogrid grids` for it)")
    s, t = arrays["ego"].shape[:2]
    for name in ("allo", "ego_velocity", "allo_velocity", "common_ego", "common_allo", "ego_pose", "timestamp_us"):
        if arrays[name].shape[:2] != (s, t):
            raise AllogridError(f"{path}: array {name} has shape {arrays[name].shape}, expected ({s}, {t}, ...)")
    return arrays, meta
