"""The sequences folder of one frame kind, written atomically after a check that its file
system has room for it: the train and test arrays at every input size (see the package)."""

from __future__ import annotations

import contextlib
import json
import logging
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from allogrid.atomic import atomic_path
from allogrid.errors import AllogridError
from allogrid.grids import storage
from allogrid.npy import NpyRowWriter
from allogrid.progress import progress
from allogrid.sequences.files import future_velocity_name, velocity_name
from allogrid.sequences.resize import resize_frames, resize_masks, resize_velocity
from allogrid.sequences.windows import (
    FRAME_KINDS,
    META_NEEDS,
    WindowRef,
    check_made_alike,
    list_windows,
    n_files,
    open_grid_file,
    view_geometry,
    window_shape,
)

log = logging.getLogger(__name__)


def _check_arrays(path: Path, meta: dict, frame: str, x: np.ndarray, v: np.ndarray, mask: np.ndarray | None,
                  pose: np.ndarray) -> None:
    """What the writer below relies on in one file's windows: the grid file's contract
    (``storage.check_view``: dtypes, shapes that fit the meta and stack, probabilities,
    finite velocities, a boolean mask) and finite poses."""
    storage.check_view(path, meta, frame, x, v, mask)
    storage.check_pose(path, "ego_pose", pose, x.shape[:2] + (3,))


def _load_windows(refs: Sequence[WindowRef], frame: str, with_mask: bool):
    """Yield one file's windows at a time, each compressed file decompressed once.

    Yielding per file keeps memory at one scene's windows, however many scenes there are.
    """
    by_path: dict[Path, list[int]] = {}
    for ref in refs:
        by_path.setdefault(ref.path, []).append(ref.index)
    for path, rows in by_path.items():
        with open_grid_file(path) as data:
            mask = np.asarray(data[f"common_{frame}"]) if with_mask else None
            x, v, pose = np.asarray(data[frame]), np.asarray(data[f"{frame}_velocity"]), np.asarray(data["ego_pose"])
            # each file against its own meta, which equals the others' (check_made_alike)
            file_meta = storage.check_meta(path, data.meta, needs=META_NEEDS)
        _check_arrays(path, file_meta, frame, x, v, mask, pose)
        yield path, x[rows], v[rows], (mask[rows] if with_mask else None), pose[rows]


def split_bytes(n: int, t: int, c: int, sizes: Sequence[int], masked: bool,
                future_velocity: tuple[int, int] | None = None) -> int:
    """The bytes ``build_split`` writes for ``n`` windows of ``t`` frames of ``c`` channels:
    per size the uint8 frames and the float16 velocity of the last input frame (2
    channels); with ``masked`` (the test split) also a bool mask per frame and the float64
    poses; with ``future_velocity`` = (frames, size) also the float16 velocity of that many
    future frames at that one size. 128 bytes of ``.npy`` header per file."""
    per_window = sum(t * c * s * s + 2 * 2 * s * s + (t * s * s if masked else 0) for s in sizes)
    per_window += t * 3 * 8 if masked else 0
    files = len(sizes) * (3 if masked else 2) + (1 if masked else 0)
    if future_velocity is not None:
        frames, size = future_velocity
        per_window += frames * 2 * 2 * size * size
        files += 1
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


def build_split(refs: Sequence[WindowRef], frame: str, sizes: Sequence[int], out_dir: Path, split: str, masked: bool,
                frames_in: int, future_velocity_size: int | None = None) -> dict:
    """Write ``<split>_<size>.npy`` and ``<split>_last_input_velocity_<size>.npy`` (and, when
    ``masked``, masks and poses) into ``out_dir``; with ``future_velocity_size`` (one of
    ``sizes``) also ``<split>_future_velocity_<size>.npy``, the velocity of every frame after
    the inputs at that size.

    Of the velocity of the input frames only the last one's is kept (frame ``frames_in - 1``):
    it is all that the extrapolation baseline and the networks with an extrapolation base
    read. The future frames' velocity is the reference of the velocity end-point error of
    the models that predict one (``allogrid.metrics.velocity_error``): kept for the test
    split at the baselines' size alone, as those models are baselines.
    Arrays are written one scene at a time with plain writes (``allogrid.npy.NpyRowWriter``), so a split
    larger than memory (the paper's 4,250 training windows at 192 px are 16 GB) streams to
    disk and the stage's resident memory stays at one scene's windows.
    ``out_dir`` is the temporary folder of an atomic write, so no file here needs its own.
    """
    if not refs:
        raise AllogridError(f"no {split} windows found: check the {split} scenes and the sequence.* lengths")
    if future_velocity_size is not None and future_velocity_size not in sizes:
        raise AllogridError(f"future velocity asked at {future_velocity_size} px, expected one of the sizes {list(sizes)}")
    t, c = window_shape(refs, frame)
    n = len(refs)
    last = frames_in - 1
    poses = np.zeros((n, t, 3), dtype=np.float64)
    row = 0
    with contextlib.ExitStack() as files:
        def writer(name, dtype, shape):
            return files.enter_context(NpyRowWriter(out_dir / name, dtype, shape))

        frames_out = {s: writer(f"{split}_{s}.npy", np.uint8, (n, t, c, s, s)) for s in sizes}
        masks_out = {s: writer(f"{split}_mask_{s}.npy", bool, (n, t, s, s)) for s in sizes} if masked else {}
        velocity_out = {s: writer(velocity_name(split, s), np.float16, (n, 2, s, s)) for s in sizes}
        future_out = {s: writer(future_velocity_name(split, s), np.float16, (n, t - frames_in, 2, s, s))
                      for s in sizes if s == future_velocity_size}
        for _path, x, v, mask, pose in progress(_load_windows(refs, frame, with_mask=masked), total=n_files(refs),
                                                desc=f"sequences {frame} {split}", unit="scene"):
            k = x.shape[0]
            if masked:
                x = x * mask[:, :, None]
                v = v * mask[:, :, None]
            for s in sizes:
                xs = resize_frames(x, s)
                vs = resize_velocity(v[:, last : last + 1], x[:, last : last + 1], s)[:, 0]
                future = resize_velocity(v[:, frames_in:], x[:, frames_in:], s) if s in future_out else None
                if masked:
                    ms = resize_masks(mask, s)
                    # re-applied at the target size so nothing outside the region survives resampling
                    xs = xs * ms[:, :, None]
                    vs = vs * ms[:, last, None]
                    future = None if future is None else future * ms[:, frames_in:, None]
                    masks_out[s].write(ms)
                frames_out[s].write(xs)
                velocity_out[s].write(vs)
                if future is not None:
                    future_out[s].write(future)
            poses[row : row + k] = pose
            row += k
    if masked:
        np.save(out_dir / f"{split}_ego_pose.npy", poses)
    return {
        "count": n,
        "frames": int(t),
        "windows": [{"scene": r.scene, "start_frame": r.start_frame} for r in refs],
    }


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
    frames_in = int(made_with["frames_in"])
    # the reference of the velocity end-point error, at the baselines' size (the largest:
    # evaluate.baseline_input_size's default)
    future_size = sizes[-1]
    check_free_space(out_dir, frame, {"train": split_bytes(len(train_refs), t, c, sizes, masked=False),
                                      "test": split_bytes(len(test_refs), t, c, sizes, masked=True,
                                                          future_velocity=(t - frames_in, future_size))})
    with atomic_path(out_dir, directory=True) as tmp_dir:
        train = build_split(train_refs, frame, sizes, tmp_dir, "train", masked=False, frames_in=frames_in)
        test = build_split(test_refs, frame, sizes, tmp_dir, "test", masked=True, frames_in=frames_in,
                           future_velocity_size=future_size)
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
            "future_velocity": {"split": "test", "size": future_size, "first_frame": frames_in,
                                "frames": int(t - frames_in), "dtype": "float16", "unit": "m/s",
                                "shape": "(N, frames_out, 2, size, size): every frame after the inputs, as velocity"},
            "train": {**train, **train_counts},
            "test": {**test, **test_counts},
            # what every grid file was made with (storage.PER_SCENE keys aside), for the
            # stages downstream to compare against
            "grids": made_with,
        }
        (tmp_dir / "meta.json").write_text(json.dumps(meta, indent=1))
    log.info("%s: %d train and %d test windows at sizes %s", frame, meta["train"]["count"], meta["test"]["count"], sizes)
    return meta
