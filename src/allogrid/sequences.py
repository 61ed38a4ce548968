"""From per-scene grid windows to the train and test sets the networks read.

The grids stage renders, for every scene, windows of ``frames_in + frames_out`` frames in
both views. This module gathers them into one array per split and frame kind, at every
input size a network asks for, and prepares the test set as the paper does (Section V-A):
outside the common region of each frame both grids are blacked out, inputs and targets
alike, so allo- and ego-centric predictions are scored on the same part of the scene.

Outputs (one folder per frame kind, see docs/file-formats.md), only what a later stage reads:

- ``train_<size>.npy``  uint8 (N, T, 3, size, size), all windows of the training scenes
- ``test_<size>.npy``   uint8 (N, T, 3, size, size), the disjoint test windows, masked
- ``test_mask_<size>.npy`` bool (N, T, size, size), the common region at that size
- ``train_last_input_velocity_<size>.npy``, ``test_last_input_velocity_<size>.npy``
  float16 (N, 2, size, size): the filter's per-cell velocity (v_col, v_row) [m/s] at each
  window's last input frame (the only frame the extrapolation baseline and the hybrid heads
  read), in the view's image axes, resized with the images (magnitudes stay m/s: a pixel's
  displacement per frame is ``v * dt_s / (size_m / size)``) and, in the test set, zero
  outside the common region
- ``test_ego_pose.npy`` float64 (N, T, 3), ego x, y [m] and yaw [rad] in the global frame
- ``meta.json``         which scene and window every row came from, sizes, counts (against
  the paper's, and the scenes left without a window), the views' side ``size_m`` and
  ``dt_s`` (to turn the velocities into pixels per frame)

Before writing, the output's file system is checked for room for the whole folder
(``split_bytes``).

What reads these folders (training, evaluation, the report) is in allogrid.sequence_files.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from allogrid.atomic import atomic_path
from allogrid.errors import AllogridError
from allogrid.grids import storage
from allogrid.progress import progress
from allogrid.sequence_files import velocity_name
from allogrid.values import is_count

log = logging.getLogger(__name__)

FRAME_KINDS = ("allo", "ego")
# the grid meta fields this stage reads (the rest of the grid contract: storage.check_view)
META_NEEDS = ("scene", "frames_in", "frames_out", "size_m", "dt_s")
# the paper's windows (Section V-A): 850 trainval scenes x 5 for training, 150 test scenes x 5
PAPER_WINDOWS = {"train": 4250, "test": 750}


@dataclass(frozen=True)
class WindowRef:
    """One window of one scene's grid file."""

    scene: str
    path: Path
    index: int  # row in the file's window axis
    start_frame: int  # first frame's index among the scene's 10 Hz frames


def _open_grid_file(path: Path) -> storage.GridFile:
    return storage.GridFile(path, required=("ego", "allo", "ego_velocity", "allo_velocity", "common_ego",
                                            "common_allo", "window_start", "ego_pose"))


def check_made_alike(paths: Sequence[Path], window_len: int, expect: dict[str, tuple[str, object]] | None = None) -> dict:
    """The meta the grid files share, after checking that they can be combined.

    Windows of scenes filtered at different resolutions or frame periods would stack into
    one array without complaint and train a network on a mixture, so every file's meta must
    equal the first's except for the keys that describe its own scene
    (``storage.PER_SCENE``); each must describe the scene its name says; its windows must
    have the length the networks are given; and ``expect`` (meta key -> (parameter, value))
    names values the parameters of this run fix.
    """
    shared, first = None, None
    for path in paths:
        with storage.GridFile(path) as grid:
            meta = storage.check_meta(path, grid.meta, needs=META_NEEDS)
        if meta.get("scene") != scene_of(path):
            raise AllogridError(f"{path} holds the grids of scene {meta.get('scene')!r}, expected {scene_of(path)!r} "
                                "(its file name): a renamed or misplaced grid file")
        frames = meta["frames_in"] + meta["frames_out"]
        if frames != window_len:
            raise AllogridError(f"{path}: its windows hold frames_in + frames_out = {frames} frames, expected "
                                f"{window_len} (sequence.frames_in + sequence.frames_out): rerun `allogrid grids`")
        for key, (param, value) in (expect or {}).items():
            if meta.get(key) != value:
                raise AllogridError(f"{path} was made with {key} = {meta.get(key)!r}, but {param} is {value!r}: "
                                    "rerun `allogrid grids` for it")
        made_with = {k: v for k, v in meta.items() if k not in storage.PER_SCENE}
        if shared is None:
            shared, first = made_with, path
            continue
        differ = sorted(k for k in shared.keys() | made_with.keys() if shared.get(k) != made_with.get(k))
        if differ:
            key = differ[0]
            raise AllogridError(
                f"{path} and {first} were made with different parameters ({', '.join(differ[:5])}; "
                f"{key}: {made_with.get(key)!r} against {shared.get(key)!r}): the sequences stage combines "
                "grid files of one run only; rerun `allogrid grids` for the older ones"
            )
    return shared or {}


def _check_arrays(path: Path, meta: dict, frame: str, x: np.ndarray, v: np.ndarray, mask: np.ndarray | None,
                  pose: np.ndarray) -> None:
    """What the writer below relies on in one file's windows: the grid file's contract
    (``storage.check_view``: dtypes, shapes that fit the meta and stack, probabilities,
    finite velocities, a boolean mask) and finite poses."""
    storage.check_view(path, meta, frame, x, v, mask)
    storage.check_pose(path, "ego_pose", pose, x.shape[:2] + (3,))


def scene_of(path: Path) -> str:
    return path.name.removesuffix(".npz")


def list_windows(paths: Sequence[Path], window_len: int, disjoint_only: bool, per_scene: int | None,
                 split: str = "") -> tuple[list[WindowRef], dict]:
    """The windows to take from each file, and the split's window counts (``window_counts``).

    For the test set only windows that do not overlap are kept (starts a multiple of the
    window length after the first, as the paper's five 3.5 s sequences per scene), at most
    ``per_scene`` of them; the training set takes every window the grids stage rendered.
    A scene left without a window (too short, or its windows dropped at gaps in its sweep
    chain) is logged and named in the counts, never left out silently.
    """
    refs: list[WindowRef] = []
    dropped = {"at_gap": 0, "at_scene_end": 0}
    empty: list[str] = []
    for path in paths:
        with _open_grid_file(path) as grid:
            starts = storage.check_window_start(path, np.asarray(grid["window_start"]))
            grid_dropped = grid.meta.get("windows_dropped") if isinstance(grid.meta, dict) else None
        for why in dropped:
            count = grid_dropped.get(why) if isinstance(grid_dropped, dict) else None
            dropped[why] += count if is_count(count) else 0
        if starts.size == 0:
            log.warning("%s scene %s has no window (too short for one sequence of %d frames, or its windows were "
                        "dropped at gaps in its sweep chain: %s)", split, scene_of(path), window_len, grid_dropped)
            empty.append(scene_of(path))
            continue
        keep = np.ones(starts.size, dtype=bool)
        if disjoint_only:
            keep = (starts - starts[0]) % window_len == 0
        idx = np.flatnonzero(keep)
        if per_scene is not None:
            idx = idx[:per_scene]
        refs.extend(WindowRef(scene_of(path), path, int(i), int(starts[i])) for i in idx)
    return refs, window_counts(split, len(refs), len(paths), empty, dropped)


def window_counts(split: str, windows: int, scenes: int, empty: list[str], dropped: dict) -> dict:
    """A split's window counts against the paper's (``PAPER_WINDOWS``), as ``meta.json`` keeps them."""
    paper = PAPER_WINDOWS.get(split)
    log.info("%s: %d windows from %d scenes (the paper: %s); %d scene(s) without a window; the grids stage "
             "dropped %d window(s) at gaps in the sweep chain", split, windows, scenes,
             f"{paper:,}" if paper else "-", len(empty), dropped["at_gap"])
    return {"scenes": scenes, "scenes_without_window": empty, "grid_windows_dropped": dropped,
            "paper_count": paper}


def resize_frames(frames_u8: np.ndarray, size: int) -> np.ndarray:
    """(N, T, C, H, W) uint8 -> (N, T, C, size, size) uint8, area-averaged when shrinking.

    Area averaging keeps probabilities meaningful (a 4x4 block's mean occupancy) where
    nearest-neighbour sampling would drop thin structure such as poles and walls.
    """
    import torch
    import torch.nn.functional as F

    n, t, c, h, w = frames_u8.shape
    if (h, w) == (size, size):
        return np.ascontiguousarray(frames_u8)
    x = torch.from_numpy(np.ascontiguousarray(frames_u8)).reshape(n * t, c, h, w).float()
    mode = "area" if size <= min(h, w) else "bilinear"
    kwargs = {} if mode == "area" else {"align_corners": False}
    y = F.interpolate(x, size=(size, size), mode=mode, **kwargs)
    return y.round().clamp(0, 255).to(torch.uint8).reshape(n, t, c, size, size).numpy()


def resize_masks(masks: np.ndarray, size: int) -> np.ndarray:
    """(N, T, H, W) bool -> (N, T, size, size) bool: a cell is in when most of it is."""
    frac = resize_frames(masks[:, :, None].astype(np.uint8) * 255, size)[:, :, 0]
    return frac >= 128


def resize_velocity(velocity: np.ndarray, frames_u8: np.ndarray, size: int) -> np.ndarray:
    """(N, T, 2, H, W) velocity [m/s] -> (N, T, 2, size, size) float16, resized like the images.

    A resized cell's velocity is the mean over the cells it covers that carry an estimate,
    weighted by their dynamic occupancy (``frames_u8``' G channel): the mean velocity of
    the dynamic mass there, as the filter defines it per cell. A plain area average would
    count the cells without an estimate (stored as zero) as standing still and shrink the
    speed of every agent towards its edges. Magnitudes stay in m/s.
    """
    import torch
    import torch.nn.functional as F

    n, t, c, h, w = velocity.shape
    if (h, w) == (size, size):
        return np.ascontiguousarray(velocity, dtype=np.float16)
    v = torch.from_numpy(np.ascontiguousarray(velocity, dtype=np.float32)).reshape(n * t, c, h, w)
    has = (v.abs().sum(1, keepdim=True) > 0).float()
    weight = torch.from_numpy(np.ascontiguousarray(frames_u8[:, :, 1])).reshape(n * t, 1, h, w).float() * has
    mode = "area" if size <= min(h, w) else "bilinear"
    kwargs = {} if mode == "area" else {"align_corners": False}
    num = F.interpolate(v * weight, size=(size, size), mode=mode, **kwargs)
    den = F.interpolate(weight, size=(size, size), mode=mode, **kwargs)
    out = torch.where(den > 0, num / den.clamp_min(1e-6), torch.zeros_like(num))
    return out.to(torch.float16).reshape(n, t, c, size, size).numpy()


def view_geometry(path: Path) -> dict:
    """``size_m`` (the views' side) and ``dt_s`` (the frame period) of a grid file, from its meta."""
    with storage.GridFile(path) as grid:
        meta = grid.meta
    try:
        return {"size_m": float(meta["size_m"]), "dt_s": float(meta["dt_s"])}
    except (KeyError, TypeError, ValueError) as exc:
        raise AllogridError(f"{path}: its meta lacks a numeric size_m or dt_s (expected a file of `allogrid grids`)") from exc


def _load_windows(refs: Sequence[WindowRef], frame: str, with_mask: bool):
    """Yield one file's windows at a time, each compressed file decompressed once.

    Yielding per file keeps memory at one scene's windows, however many scenes there are.
    """
    by_path: dict[Path, list[int]] = {}
    for ref in refs:
        by_path.setdefault(ref.path, []).append(ref.index)
    for path, rows in by_path.items():
        with _open_grid_file(path) as data:
            mask = np.asarray(data[f"common_{frame}"]) if with_mask else None
            x, v, pose = np.asarray(data[frame]), np.asarray(data[f"{frame}_velocity"]), np.asarray(data["ego_pose"])
            # each file against its own meta, which equals the others' (check_made_alike)
            file_meta = storage.check_meta(path, data.meta, needs=META_NEEDS)
        _check_arrays(path, file_meta, frame, x, v, mask, pose)
        yield path, x[rows], v[rows], (mask[rows] if with_mask else None), pose[rows]


def split_bytes(n: int, t: int, c: int, sizes: Sequence[int], masked: bool) -> int:
    """The bytes ``build_split`` writes for ``n`` windows of ``t`` frames of ``c`` channels:
    per size the uint8 frames and the float16 velocity of the last input frame (2
    channels); with ``masked`` (the test split) also a bool mask per frame and the float64
    poses. 128 bytes of ``.npy`` header per file."""
    per_window = sum(t * c * s * s + 2 * 2 * s * s + (t * s * s if masked else 0) for s in sizes)
    per_window += t * 3 * 8 if masked else 0
    files = len(sizes) * (3 if masked else 2) + (1 if masked else 0)
    return n * per_window + 128 * files


def check_free_space(out_dir: Path, frame: str, needed: dict[str, int]) -> None:
    """Refuse, before anything is written, a sequences folder its file system has no room for."""
    from allogrid.atomic import existing_folder, free_bytes

    folder = existing_folder(Path(out_dir).parent)
    free, total = free_bytes(folder), sum(needed.values())
    log.info("%s: writing about %.2f GB (%s) into %s, %.2f GB free", frame, total / 1e9,
             ", ".join(f"{split} {n / 1e9:.2f} GB" for split, n in needed.items()), out_dir, free / 1e9)
    if free < total:
        raise AllogridError(f"not enough space to write the {frame} sequences to {out_dir}: about {total / 1e9:.2f} GB "
                            f"needed ({', '.join(f'{split} {n / 1e9:.2f} GB' for split, n in needed.items())}), "
                            f"{free / 1e9:.2f} GB free on the file system of {folder} (free some space, or put "
                            "resources/ on a larger file system, and rerun)")


def window_shape(refs: Sequence[WindowRef], frame: str) -> tuple[int, int]:
    """Frames and channels of the windows (the first file's; ``check_made_alike`` makes them alike)."""
    with _open_grid_file(refs[0].path) as grid:
        _, t, c, _, _ = grid[frame].shape
    return int(t), int(c)


def build_split(refs: Sequence[WindowRef], frame: str, sizes: Sequence[int], out_dir: Path, split: str, masked: bool,
                frames_in: int) -> dict:
    """Write ``<split>_<size>.npy`` and ``<split>_last_input_velocity_<size>.npy`` (and, when
    ``masked``, masks and poses) into ``out_dir``.

    Of the velocity only the last input frame's is kept (frame ``frames_in - 1``): it is
    all that the extrapolation baseline and the networks with an extrapolation base read.
    Arrays are written through memory maps one scene at a time, so a split larger than
    memory (the paper's 4,250 training windows at 192 px are 16 GB) streams to disk.
    ``out_dir`` is the temporary folder of an atomic write, so no file here needs its own.
    """
    if not refs:
        raise AllogridError(f"no {split} windows found: check the {split} scenes and the sequence.* lengths")
    t, c = window_shape(refs, frame)
    n = len(refs)
    last = frames_in - 1

    def memmap(name, dtype, shape):
        return np.lib.format.open_memmap(out_dir / name, mode="w+", dtype=dtype, shape=shape)

    frames_out = {s: memmap(f"{split}_{s}.npy", np.uint8, (n, t, c, s, s)) for s in sizes}
    masks_out = {s: memmap(f"{split}_mask_{s}.npy", bool, (n, t, s, s)) for s in sizes} if masked else {}
    velocity_out = {s: memmap(velocity_name(split, s), np.float16, (n, 2, s, s)) for s in sizes}
    poses = np.zeros((n, t, 3), dtype=np.float64)
    row = 0
    for _path, x, v, mask, pose in progress(_load_windows(refs, frame, with_mask=masked), total=n_files(refs),
                                            desc=f"sequences {frame} {split}", unit="scene"):
        k = x.shape[0]
        if masked:
            x = x * mask[:, :, None]
            v = v * mask[:, :, None]
        for s in sizes:
            xs = resize_frames(x, s)
            vs = resize_velocity(v[:, last : last + 1], x[:, last : last + 1], s)[:, 0]
            if masked:
                ms = resize_masks(mask, s)
                # re-applied at the target size so nothing outside the region survives resampling
                xs = xs * ms[:, :, None]
                vs = vs * ms[:, last, None]
                masks_out[s][row : row + k] = ms
            frames_out[s][row : row + k] = xs
            velocity_out[s][row : row + k] = vs
        poses[row : row + k] = pose
        row += k
    for arr in [*frames_out.values(), *masks_out.values(), *velocity_out.values()]:
        arr.flush()
    if masked:
        np.save(out_dir / f"{split}_ego_pose.npy", poses)
    return {
        "count": n,
        "frames": int(t),
        "windows": [{"scene": r.scene, "start_frame": r.start_frame} for r in refs],
    }


def n_files(refs: Sequence[WindowRef]) -> int:
    return len({ref.path for ref in refs})


def _no_windows(split: str, paths: Sequence[Path], window_len: int) -> None:
    names = [str(p) for p in paths]
    if not names:
        raise AllogridError(f"no {split} windows found: the {split} split has no scene (check the scene split)")
    raise AllogridError(
        f"no {split} windows found: {', '.join(names[:3])}{f' and {len(names) - 3} more' if len(names) > 3 else ''} "
        f"hold{'s' if len(names) == 1 else ''} no window (an empty window axis; expected at least one "
        f"window of sequence.frames_in + frames_out = {window_len} frames): a scene too short for one "
        "sequence, its windows dropped at gaps in its sweep chain, or a grid file cut after `allogrid grids`")


def build_sequences(
    train_paths: Sequence[Path],
    test_paths: Sequence[Path],
    frame: str,
    sizes: Sequence[int],
    window_len: int,
    test_per_scene: int,
    out_dir: Path,
    expect: dict[str, tuple[str, object]] | None = None,
) -> dict:
    """Write the train and test sets of one frame kind into ``out_dir`` (atomically).

    ``expect``: grid meta values this run's parameters fix (see ``check_made_alike``).
    """
    if frame not in FRAME_KINDS:
        raise AllogridError(f"unknown frame kind {frame!r}: expected one of {FRAME_KINDS}")
    sizes = sorted({int(s) for s in sizes})
    out_dir = Path(out_dir)
    # before the output folder exists: a mismatch is found in seconds and leaves nothing
    made_with = check_made_alike([Path(p) for p in [*train_paths, *test_paths]], window_len, expect)
    train_refs, train_counts = list_windows([Path(p) for p in train_paths], window_len, disjoint_only=False,
                                            per_scene=None, split="train")
    test_refs, test_counts = list_windows([Path(p) for p in test_paths], window_len, disjoint_only=True,
                                          per_scene=test_per_scene, split="test")
    for split, refs, paths in (("train", train_refs, train_paths), ("test", test_refs, test_paths)):
        if not refs:
            _no_windows(split, paths, window_len)
    t, c = window_shape(test_refs, frame)
    check_free_space(out_dir, frame, {"train": split_bytes(len(train_refs), t, c, sizes, masked=False),
                                      "test": split_bytes(len(test_refs), t, c, sizes, masked=True)})
    frames_in = int(made_with["frames_in"])
    with atomic_path(out_dir, directory=True) as tmp_dir:
        train = build_split(train_refs, frame, sizes, tmp_dir, "train", masked=False, frames_in=frames_in)
        test = build_split(test_refs, frame, sizes, tmp_dir, "test", masked=True, frames_in=frames_in)
        meta = {
            "frame": frame,
            "sizes": sizes,
            "channels": ["unknown", "dynamic", "static"],
            # the views' side and frame period turn the velocities into pixels per frame
            **view_geometry(test_refs[0].path),
            "velocity": {"channels": ["v_col", "v_row"], "dtype": "float16", "unit": "m/s",
                         "frame": frames_in - 1, "shape": "(N, 2, size, size): the last input frame's",
                         "axes": "image axes: v_col along increasing column (right), v_row along increasing "
                                 "row (down); over the ground; 0 where the filter has no estimate"},
            "train": {**train, **train_counts},
            "test": {**test, **test_counts},
            # what every grid file was made with (storage.PER_SCENE keys aside), for the
            # stages downstream to compare against
            "grids": made_with,
        }
        (tmp_dir / "meta.json").write_text(json.dumps(meta, indent=1))
    log.info("%s: %d train and %d test windows at sizes %s", frame, meta["train"]["count"], meta["test"]["count"], sizes)
    return meta
