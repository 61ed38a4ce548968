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
                                             the ground; 0 where no particle voted or G is 0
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
import zipfile
from pathlib import Path

import numpy as np

from allogrid.atomic import atomic_path
from allogrid.errors import AllogridError
from allogrid.npy import NPZ_DAMAGED as DAMAGED

# 2: the per-view velocity arrays (a version-1 file lacks them: rerun `allogrid grids`)
FORMAT_VERSION = 2
# zlib level of the arrays: 1 writes a grid file 4.7x faster than numpy's fixed 6 for a file
# 28 % larger (``benchmarks/bench_grid_storage.py``; docs/grids.md, "How fast")
ZLIB_LEVEL = 1
# meta keys that describe the file's own scene; every other key records how the file was
# made and must agree between the grid files a later stage combines
PER_SCENE = frozenset({"scene", "scene_frames"})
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
        save_npz(tmp, {"meta": np.array(json.dumps(meta, sort_keys=True)), **arrays})


def save_npz(path: str | Path, arrays: dict[str, np.ndarray], level: int = ZLIB_LEVEL) -> None:
    """What ``np.savez_compressed`` writes (a zip of ``.npy`` members, deflated; ``np.load``
    reads it unchanged), at zlib ``level`` rather than its fixed 6."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=level) as zf:
        for name, array in arrays.items():
            with zf.open(f"{name}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(array), allow_pickle=False)


class GridFile:
    """A grid file opened for reading, each array decompressed only when asked for.

    A stage that needs one view of many scenes (the sequences stage) reads only that one.
    Damage anywhere becomes an AllogridError naming the file and the array.
    """

    def __init__(self, path: str | Path, required=()):
        self.path = Path(path)
        if not self.path.is_file():
            raise AllogridError(f"grid file not found: {self.path} (written by `allogrid grids`)")
        try:
            self._npz = np.load(self.path, allow_pickle=False)
        except DAMAGED as exc:
            raise AllogridError(f"{self.path} is not a readable .npz grid file, truncated or damaged ({type(exc).__name__}: {exc}); "
                                "expected a complete file written by `allogrid grids`: rerun it") from exc
        if not isinstance(self._npz, np.lib.npyio.NpzFile):
            raise AllogridError(f"{self.path} is a single .npy array, not a readable .npz grid file "
                                "(expected a file written by `allogrid grids`)")
        self.names = set(self._npz.files)
        try:
            # missing arrays first: they say more about an old file than its version number
            self.require([*required, "meta"])
            try:
                self.meta = json.loads(str(self["meta"]))
            except json.JSONDecodeError as exc:
                raise AllogridError(f"{self.path}: its meta record is not JSON ({exc})") from exc
            version = self.meta.get("format_version") if isinstance(self.meta, dict) else None
            if version != FORMAT_VERSION:
                raise AllogridError(f"{self.path} has grid format version {version}, expected {FORMAT_VERSION} "
                                    "(rerun `allogrid grids` for it)")
        except AllogridError:
            self.close()
            raise
        self.names.discard("meta")

    def require(self, names) -> None:
        missing = [name for name in names if name not in self.names]
        if missing:
            raise AllogridError(f"{self.path} lacks arrays {missing} (has {sorted(self.names)}; "
                                "expected a file of `allogrid grids`)")

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self._npz[name]
        except DAMAGED as exc:
            raise AllogridError(f"{self.path}: array {name!r} is damaged ({type(exc).__name__}: {exc}); "
                                "expected a complete file written by `allogrid grids`: rerun it") from exc

    def close(self) -> None:
        self._npz.close()

    def __enter__(self) -> GridFile:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read(path: str | Path) -> tuple[dict[str, np.ndarray], dict]:
    """All arrays and the parsed meta of a grid file; AllogridError if it is not one."""
    with GridFile(path, required=REQUIRED) as grid:
        arrays = {k: grid[k] for k in sorted(grid.names)}
        meta, path = grid.meta, grid.path
    s, t = arrays["ego"].shape[:2]
    for name in ("allo", "ego_velocity", "allo_velocity", "common_ego", "common_allo", "ego_pose", "timestamp_us"):
        if arrays[name].shape[:2] != (s, t):
            raise AllogridError(f"{path}: array {name} has shape {arrays[name].shape}, expected ({s}, {t}, ...)")
    return arrays, meta
