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
from allogrid.values import is_finite, is_integer

# 2: the per-view velocity arrays (a version-1 file lacks them: rerun `allogrid grids`)
FORMAT_VERSION = 2
# zlib level of the arrays: 1 writes a grid file 4.7x faster than numpy's fixed 6 for a file
# 28 % larger (``benchmarks/bench_grid_storage.py``; docs/grids.md, "How fast")
ZLIB_LEVEL = 1
# meta keys that describe the file's own scene; every other key records how the file was
# made and must agree between the grid files a later stage combines
PER_SCENE = frozenset({"scene", "scene_frames", "frame_gaps", "windows_dropped"})
REQUIRED = {
    "ego": np.uint8, "allo": np.uint8, "ego_velocity": np.float16, "allo_velocity": np.float16,
    "common_ego": np.bool_, "common_allo": np.bool_,
    "window_start": np.int32, "ego_pose": np.float64, "anchor_pose": np.float64,
    "timestamp_us": np.int64,
}
# the meta fields a reader turns into geometry or counts: finite numbers > 0 (``allo_behind_m``
# may be 0), whole numbers > 0 (``scene_frames`` may be 0), and the scene's name
POSITIVE_META = ("size_m", "resolution_m", "dt_s", "allo_ahead_m")
NONNEGATIVE_META = ("allo_behind_m",)
COUNT_META = ("frames_in", "frames_out", "window_stride")
# channels R, G, B = P(unknown), P(dynamic), P(static), each round(255 p), free = 1 - their
# sum: at most 255 and the three roundings (docs/grids.md, "File format")
MAX_CHANNEL_SUM = 255 + 3


# a window's frame, uncompressed, per pixel: two views of 3 uint8 channels, their two float16
# velocity channels each, two boolean common-region masks
RAW_BYTES_PER_PIXEL = 2 * 3 + 2 * 2 * 2 + 2
# the grid file's size over its arrays' raw size: the largest ratio of the default run's 16
# files at zlib level 1 is about 0.13 (``benchmarks/bench_grid_storage.py``); asked for twice
# that, so that a denser scene does not run out of space after the filter
SIZE_OVER_RAW = 0.25


def expected_bytes(n_windows: int, frames: int, cells: int) -> int:
    """About how large a grid file of ``n_windows`` windows of ``frames`` frames of
    ``cells`` x ``cells`` pixels is (``SIZE_OVER_RAW`` of the raw arrays)."""
    return int(n_windows * frames * cells * cells * RAW_BYTES_PER_PIXEL * SIZE_OVER_RAW) + 2**20


def check_free_space(path: str | Path, n_bytes: int) -> None:
    """Refuse, before the filter runs, a grid file the output's file system has no room for."""
    from allogrid.atomic import existing_folder, free_bytes, free_space_text

    folder = existing_folder(Path(path).parent)
    if free_bytes(folder) < n_bytes:
        raise AllogridError(f"not enough space to write {path}: about {n_bytes / 1e6:.1f} MB needed, "
                            f"{free_space_text(folder)} (free some space and rerun)")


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


def check_meta(path: str | Path, meta: dict, needs=()) -> dict:
    """A grid file's meta, checked to hold the fields ``needs`` names and every geometry and
    count field it holds in the type and range readers rely on (docs/grids.md); returned."""
    if not isinstance(meta, dict):
        raise AllogridError(f"{path}: its meta record is a JSON {type(meta).__name__}, expected an object "
                            "(a file of `allogrid grids`)")
    missing = [key for key in needs if key not in meta]
    if missing:
        raise AllogridError(f"{path}: its meta lacks {missing} (expected a file of `allogrid grids`: rerun it)")
    for key in POSITIVE_META:
        if key in meta and not (is_finite(meta[key]) and meta[key] > 0):
            raise AllogridError(f"{path}: meta {key} is {meta[key]!r}, expected a finite number > 0 "
                                "(a file of `allogrid grids`)")
    for key in NONNEGATIVE_META:
        if key in meta and not (is_finite(meta[key]) and meta[key] >= 0):
            raise AllogridError(f"{path}: meta {key} is {meta[key]!r}, expected a finite number >= 0 "
                                "(a file of `allogrid grids`)")
    for key in COUNT_META:
        if key in meta and not (is_integer(meta[key]) and meta[key] > 0):
            raise AllogridError(f"{path}: meta {key} is {meta[key]!r}, expected a whole number > 0 "
                                "(a file of `allogrid grids`)")
    if "scene_frames" in meta and not (is_integer(meta["scene_frames"]) and meta["scene_frames"] >= 0):
        raise AllogridError(f"{path}: meta scene_frames is {meta['scene_frames']!r}, expected a whole number >= 0 "
                            "(a file of `allogrid grids`)")
    if "scene" in meta and not isinstance(meta["scene"], str):
        raise AllogridError(f"{path}: meta scene is {meta['scene']!r}, expected the scene's name (a string)")
    return meta


def check_dtype(path: str | Path, name: str, array: np.ndarray) -> None:
    """``array`` has the dtype docs/grids.md gives array ``name``."""
    want = np.dtype(REQUIRED[name])
    if array.dtype != want:
        raise AllogridError(f"{path}: array {name!r} is {array.dtype}, expected {want} "
                            "(docs/grids.md, 'File format'; a file of `allogrid grids`)")


def _finite(path, name: str, array: np.ndarray) -> None:
    s = array.shape[0]
    finite = np.isfinite(array).reshape(s, -1).all(axis=1) if s else np.ones(0, bool)
    if not finite.all():
        raise AllogridError(f"{path}: array {name!r} holds NaN or infinite values in windows "
                            f"{np.flatnonzero(~finite)[:5].tolist()} (expected finite values)")


def check_view(path: str | Path, meta: dict, view: str, frames: np.ndarray, velocity: np.ndarray | None = None,
               mask: np.ndarray | None = None) -> None:
    """One view's arrays (``view`` is "allo" or "ego"), as docs/grids.md describes them.

    The images uint8 (S, T, 3, H, W), T = ``frames_in + frames_out`` and H = W =
    ``size_m / resolution_m`` where the meta gives them; at each pixel the three
    probabilities sum to at most one (``MAX_CHANNEL_SUM``); the velocity float16 (S, T, 2,
    H, W) and finite; the common region bool (S, T, H, W). Checked on the arrays as
    loaded, one window at a time, so a file costs about one pass over its images.
    """
    check_dtype(path, view, frames)
    if frames.ndim != 5 or frames.shape[2] != 3:
        raise AllogridError(f"{path}: array {view!r} has shape {frames.shape}, expected (S, T, 3, H, W): "
                            "3 channels P(unknown), P(dynamic), P(static)")
    s, t, _, h, w = frames.shape
    if is_integer(meta.get("frames_in")) and is_integer(meta.get("frames_out")) and t != meta["frames_in"] + meta["frames_out"]:
        raise AllogridError(f"{path}: array {view!r} holds windows of {t} frames, but its meta's frames_in + "
                            f"frames_out = {meta['frames_in'] + meta['frames_out']}")
    if is_finite(meta.get("size_m")) and is_finite(meta.get("resolution_m")):
        cells = int(round(meta["size_m"] / meta["resolution_m"]))
        if (h, w) != (cells, cells):
            raise AllogridError(f"{path}: array {view!r} is {h} x {w} cells, but its meta's size_m / resolution_m = "
                                f"{meta['size_m']:g} / {meta['resolution_m']:g} makes {cells} x {cells} "
                                "(resized or cut after `allogrid grids`?)")
    elif h != w:
        raise AllogridError(f"{path}: array {view!r} is {h} x {w} cells, expected a square view")
    for i in range(s):
        top = int(frames[i].sum(axis=1, dtype=np.uint16).max()) if frames[i].size else 0
        if top > MAX_CHANNEL_SUM:
            raise AllogridError(f"{path}: array {view!r}, window {i}: the channels P(unknown) + P(dynamic) + "
                                f"P(static) of a pixel sum to {top} / 255, expected at most 255 (+ 3 for "
                                "rounding): not probabilities quantised as docs/grids.md describes")
    if velocity is not None:
        name = f"{view}_velocity"
        check_dtype(path, name, velocity)
        if velocity.shape != (s, t, 2, h, w):
            raise AllogridError(f"{path}: array {name!r} has shape {velocity.shape}, expected {(s, t, 2, h, w)}")
        _finite(path, name, velocity)
    if mask is not None:
        name = f"common_{view}"
        check_dtype(path, name, mask)
        if mask.shape != (s, t, h, w):
            raise AllogridError(f"{path}: array {name!r} has shape {mask.shape}, expected {(s, t, h, w)}")


def check_window_start(path: str | Path, starts: np.ndarray) -> np.ndarray:
    """``window_start`` int32 (S,), increasing frame indices >= 0; returned as int64."""
    check_dtype(path, "window_start", starts)
    starts = starts.astype(np.int64)
    # windows in time order, each a distinct stretch of the scene: the test set's
    # disjointness test and meta.json's start frames rely on it
    if starts.ndim != 1 or (starts.size and (starts[0] < 0 or (np.diff(starts) <= 0).any())):
        raise AllogridError(f"{path}: window_start {starts.reshape(-1)[:8].tolist()} is not an increasing list of "
                            "frame indices >= 0 (expected a file of `allogrid grids`)")
    return starts


def check_pose(path: str | Path, name: str, pose: np.ndarray, shape: tuple[int, ...]) -> None:
    """``ego_pose`` (S, T, 3) or ``anchor_pose`` (S, 3): float64, finite."""
    check_dtype(path, name, pose)
    if pose.shape != shape:
        raise AllogridError(f"{path}: array {name!r} has shape {pose.shape}, expected {shape}")
    _finite(path, name, pose)


def check_contract(path: str | Path, arrays: dict[str, np.ndarray], meta: dict, needs=()) -> None:
    """Every array of a whole grid file (``read``) and its meta, as docs/grids.md describes
    them; ``needs``: the meta fields the reader uses."""
    check_meta(path, meta, needs)
    for view in ("allo", "ego"):
        check_view(path, meta, view, arrays[view], arrays[f"{view}_velocity"], arrays[f"common_{view}"])
    s, t = arrays["ego"].shape[:2]
    if arrays["allo"].shape != arrays["ego"].shape:
        raise AllogridError(f"{path}: array 'allo' has shape {arrays['allo'].shape}, but 'ego' {arrays['ego'].shape}")
    starts = check_window_start(path, arrays["window_start"])
    if starts.shape != (s,):
        raise AllogridError(f"{path}: array 'window_start' has shape {starts.shape}, expected {(s,)}")
    check_pose(path, "ego_pose", arrays["ego_pose"], (s, t, 3))
    check_pose(path, "anchor_pose", arrays["anchor_pose"], (s, 3))
    check_dtype(path, "timestamp_us", arrays["timestamp_us"])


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
