"""Reading a sequences folder (``resources/sequences/<frame>/``), as training, evaluation and
the report do: its ``meta.json`` checked to describe the frame kind and this run's
horizon, the filter's velocity at each window's last input frame in pixels per frame, and
the filter's velocity at every future frame of the test windows (the reference of the
velocity end-point error).
The folder is written by ``allogrid sequences`` (``allogrid.sequences.build``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from allogrid.errors import AllogridError
from allogrid.jsonfile import read_json
from allogrid.values import is_count, is_finite


def velocity_pixels_per_frame(velocity_mps: np.ndarray, size_m: float, dt_s: float, size: int) -> np.ndarray:
    """Velocities [m/s] of a ``size_m`` view stored at ``size`` px -> pixels per frame of ``dt_s``, float32."""
    return np.asarray(velocity_mps, dtype=np.float32) * np.float32(dt_s * size / size_m)


def velocity_name(split: str, size: int) -> str:
    """The file of a split's last-input-frame velocity at ``size`` px."""
    return f"{split}_last_input_velocity_{size}.npy"


def future_velocity_name(split: str, size: int) -> str:
    """The file of a split's velocity at every frame after the inputs, at ``size`` px."""
    return f"{split}_future_velocity_{size}.npy"


def future_velocity_record(meta: dict, meta_path: Path) -> dict:
    """``meta.json``'s ``future_velocity``: at which ``size`` and from which ``first_frame``
    the folder keeps the test windows' future velocity; refused, with what to do, when a
    folder of an older ``allogrid sequences`` has none."""
    kept = meta.get("future_velocity")
    if not (isinstance(kept, dict) and is_count(kept.get("size"), 1) and is_count(kept.get("first_frame"))):
        raise AllogridError(f"{meta_path}: no future_velocity (size, first_frame) of the test windows, the reference "
                            "of the velocity end-point error: a folder of an older `allogrid sequences`, which kept "
                            f"no velocity of the future frames: rerun `allogrid sequences`; got {str(kept)[:80]}")
    return kept


def open_future_velocity(frame_dir: Path, size: int, frames_in: int, frames_shape, *, frame: str) -> np.ndarray:
    """The filter's velocity at every future frame of the test windows, (N, frames_out, 2,
    size, size) float16 m/s (v_col, v_row), opened as a memory map (2.8 GB in the paper
    profile) and checked against the windows' ``frames_shape`` (N, T, 3, size, size) and
    ``frames_in``: the reference of the velocity end-point error. The sequences stage writes
    it at one size, its largest (``meta.json``'s ``future_velocity.size``); a folder of an
    older ``allogrid sequences`` has none. Values are checked batch by batch where read."""
    from allogrid.npy import open_npy

    frame_dir = Path(frame_dir)
    path, meta_path = frame_dir / future_velocity_name("test", size), frame_dir / "meta.json"
    kept = future_velocity_record(read_meta(frame_dir, frame), meta_path)
    if kept["size"] != size or kept["first_frame"] != frames_in:
        raise AllogridError(f"{meta_path}: future_velocity is at {kept['size']} px from frame {kept['first_frame']}, "
                            f"expected {size} px from frame {frames_in} (frames_in): rerun `allogrid sequences` "
                            "with these parameters")
    if not path.is_file():
        raise AllogridError(f"missing {path}: the sequences stage writes it beside {meta_path.name} (the reference of "
                            "the velocity end-point error): rerun `allogrid sequences`")
    want = (frames_shape[0], frames_shape[1] - frames_in, 2, size, size)
    velocity = open_npy(path, f"float16 {want}, written by `allogrid sequences`")
    if velocity.dtype != np.float16 or velocity.shape != want:
        raise AllogridError(f"{path}: expected float16 {want} (the future frames of test_{size}.npy), "
                            f"got {velocity.dtype} {velocity.shape}: rerun `allogrid sequences`")
    return velocity


def load_last_input_velocity(frame_dir: Path, split: str, size: int, frames_in: int, frames_shape, *,
                             frame: str | None = None) -> np.ndarray:
    """The filter's velocity at the last input frame of every ``split`` window, (N, 2, size, size)
    float32 pixels per frame (v_col, v_row), checked against the windows' ``frames_shape``
    (N, T, 3, size, size) and against ``frames_in`` (the folder's meta names the frame it
    kept): what the ``extrapolation`` baseline and the networks with
    ``residual_base: extrapolation`` read. ``frame``: the frame kind ("allo" or "ego") the
    folder's meta.json must describe, which the commands pass (``--sequences`` may name a
    folder of any name); without it, the folder's name (resources/sequences/<frame>)."""
    from allogrid.npy import open_npy

    frame_dir = Path(frame_dir)
    path, meta_path = frame_dir / velocity_name(split, size), frame_dir / "meta.json"
    if not path.is_file():
        raise AllogridError(f"missing {path}: the sequences stage writes it (a folder of an older `allogrid sequences` "
                            "kept the velocity of every frame as <split>_velocity_<size>.npy: rerun `allogrid sequences`)")
    meta = read_meta(frame_dir, frame_dir.name if frame is None else frame)
    if "size_m" not in meta or "dt_s" not in meta:
        raise AllogridError(f"{meta_path}: needs the views' size_m and dt_s to turn {path.name} into pixels per frame "
                            "(written by `allogrid sequences`)")
    kept = meta.get("velocity", {}).get("frame") if isinstance(meta.get("velocity"), dict) else None
    if kept != frames_in - 1:
        raise AllogridError(f"{meta_path}: velocity.frame is {kept!r}, expected {frames_in - 1} (the last of "
                            f"frames_in = {frames_in} input frames): rerun `allogrid sequences` with these parameters")
    velocity = open_npy(path, f"float16 (N, 2, {size}, {size}), written by `allogrid sequences`")
    want = (frames_shape[0], 2, size, size)
    if velocity.dtype != np.float16 or velocity.shape != want:
        raise AllogridError(f"{path}: expected float16 {want} (beside {split}_{size}.npy), "
                            f"got {velocity.dtype} {velocity.shape}")
    out = velocity_pixels_per_frame(velocity, meta["size_m"], meta["dt_s"], size)
    if not np.isfinite(out).all():
        bad = np.flatnonzero(~np.isfinite(out).all(axis=(1, 2, 3)))[:5].tolist()
        raise AllogridError(f"{path}: velocities of windows {bad} are not finite (expected m/s from the grid filter)")
    return out


def read_meta(folder: Path, frame: str) -> dict:
    """The ``meta.json`` of a sequences folder, checked to describe ``frame`` sequences."""
    path = Path(folder) / "meta.json"
    if not path.is_file():
        raise AllogridError(f"{path} is missing (written by `allogrid sequences` with the arrays beside it)")
    meta = read_json(path, "the record of `allogrid sequences`")
    if not isinstance(meta, dict) or meta.get("frame") != frame:
        found = meta.get("frame") if isinstance(meta, dict) else None
        raise AllogridError(f"{path} describes {found!r} sequences, expected {frame!r} (a folder of another frame kind?)")
    # the views' side and frame period turn the velocities into pixels per frame: a negative
    # side would flip their sign
    for key, what in (("size_m", "the views' side [m]"), ("dt_s", "the frame period [s]")):
        value = meta.get(key)
        if key in meta and not (is_finite(value) and value > 0):
            raise AllogridError(f"{path}: {key} is {value!r}, expected {what} as a finite number > 0 "
                                "(written by `allogrid sequences`)")
    # the rows of the arrays, in order: the evaluation counts them, the report pairs the
    # two frames' test windows and names the scene of each panel
    for split in ("train", "test"):
        part = meta.get(split)
        if part is None:
            continue
        count = part.get("count") if isinstance(part, dict) else None
        windows = part.get("windows") if isinstance(part, dict) else None
        if not (is_count(count) and isinstance(windows, list)
                and len(windows) == count
                and all(isinstance(w, dict) and isinstance(w.get("scene"), str) for w in windows)):
            raise AllogridError(f"{path}: `{split}` must hold a `count` and as many `windows`, each with its "
                                f"`scene` (written by `allogrid sequences`); got {str(part)[:120]}")
    return meta


def check_meta_fits_run(meta: dict, folder: Path, seq: dict, split: str, frames_per_window: int,
                        params_path: str | Path = "params.yaml", *, check_dt: bool = True) -> None:
    """Refuse a sequences folder made with another ``sequence`` section than this run's.

    The evaluation labels its horizons with this run's ``dt_s`` while the filter's
    velocities were converted with the folder's: a folder of another period or horizon
    would be scored under the wrong times. ``frames_per_window`` is the arrays' T.
    """
    path = Path(folder) / "meta.json"
    dt_s = meta.get("dt_s")
    if check_dt and dt_s is not None and abs(float(dt_s) - float(seq["dt_s"])) > 1e-9:
        raise AllogridError(f"{path}: the sequences were made at dt_s = {dt_s} s, but sequence.dt_s = {seq['dt_s']} "
                            f"in {params_path}: rerun `allogrid sequences` with these parameters")
    grids = meta.get("grids") if isinstance(meta.get("grids"), dict) else {}
    for key in ("frames_in", "frames_out"):
        if key in grids and grids[key] != seq[key]:
            raise AllogridError(f"{path}: the sequences were made with {key} = {grids[key]!r}, but sequence.{key} = "
                                f"{seq[key]} in {params_path}: rerun `allogrid sequences` with these parameters")
    part = meta.get(split) if isinstance(meta.get(split), dict) else {}
    listed = part.get("frames")
    if listed is not None and listed != frames_per_window:
        raise AllogridError(f"{path} lists windows of {listed!r} frames, but the {split} arrays beside it hold "
                            f"{frames_per_window}: the folder mixes two runs of `allogrid sequences`")
