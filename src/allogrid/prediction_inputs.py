"""The windows `allogrid predict` feeds a trained network, prepared as training and
evaluation prepare theirs.

Two sources: one scene's grid file (``resources/grids/<scene>.npz``, or a user's own file
of that format) and a sequences folder (``resources/sequences/<frame>/``). A grid file's
windows go through the sequences stage's own test-set writer (``allogrid.sequences.build_split``,
into a temporary folder): blacked out outside the common region, resized to the model's
input size, the region re-applied at that size, exactly as the windows `allogrid evaluate`
scores. A sequences folder's test windows are read as the evaluation reads them, its
training windows as the training does (not masked: training never masks).

Before any window is read, the source's record of how its grids were made is compared
with what the model expects (``expected_geometry``): a grid of another resolution, side,
frame period or horizon is refused by name, since the network would predict it at the
wrong scale without a complaint.
"""

from __future__ import annotations

import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from allogrid.errors import AllogridError


@dataclass
class Windows:
    """Windows ready for the network, at its input size."""

    frames: np.ndarray  # uint8 (N, T, 3, size, size): inputs, then the truth
    masks: np.ndarray  # bool (N, T, size, size): the common region (all True where nothing is masked)
    velocity: np.ndarray | None  # float32 (N, 2, size, size) px/frame at the last input, if the model reads it
    indices: np.ndarray  # int64 (N,): each window's row in its source
    scenes: list[str]  # each window's scene
    start_frames: np.ndarray  # int64 (N,): each window's first frame among its scene's 10 Hz frames
    masked: bool  # whether the common region was applied (test windows, grid files)


def expected_geometry(params: dict, frames_in: int, frames_out: int, params_name: str) -> dict[str, tuple[str, object]]:
    """Grid meta key -> (where the expectation comes from, value) for a model trained in
    this run: the view geometry and period of its ``grids`` and ``sequence`` sections (a
    ``model.pt`` does not record them), the horizon of the model file itself."""
    grids, seq = params["grids"], params["sequence"]
    keys = {key: (f"grids.{key} in {params_name}", grids[key])
            for key in ("resolution_m", "size_m", "allo_behind_m", "allo_ahead_m")}
    keys["dt_s"] = (f"sequence.dt_s in {params_name}", seq["dt_s"])
    keys["frames_in"] = ("its model.pt", frames_in)
    keys["frames_out"] = ("its model.pt", frames_out)
    return keys


def check_geometry(source: Path, meta: dict, expect: dict[str, tuple[str, object]]) -> None:
    """Refuse a grid record (a grid file's meta, a sequences folder's ``grids``) that differs
    from ``expect`` in any key, naming what it holds and what the model expects."""
    for key, (where, want) in expect.items():
        found = meta.get(key)
        same = (isinstance(found, (int, float)) and not isinstance(found, bool)
                and abs(float(found) - float(want)) <= 1e-9 * max(1.0, abs(float(want))))
        if not same:
            raise AllogridError(f"{source} holds grids of {key} = {found!r}, but the model expects {key} = {want!r} "
                                f"({where}): predict from grids made as the model's training grids were")


def chosen_rows(choice: Sequence[int] | None, count: int, source: Path, what: str) -> np.ndarray:
    """The rows ``choice`` names (``None``: all ``count``), refused unless each exists."""
    if count == 0:
        raise AllogridError(f"{source} holds no {what}")
    rows = np.arange(count) if choice is None else np.asarray(list(choice), dtype=np.int64)
    bad = rows[(rows < 0) | (rows >= count)]
    if bad.size:
        raise AllogridError(f"--windows {bad[0]}: {source} holds {count} {what} (0 to {count - 1})")
    return rows


def from_grid_file(path: Path, frame: str, size: int, expect: dict[str, tuple[str, object]],
                   choice: Sequence[int] | None, needs_velocity: bool) -> Windows:
    """Windows ``choice`` of a grid file's ``frame`` view, prepared as the test set is."""
    from allogrid.grids import storage
    from allogrid.sequences.build import build_split
    from allogrid.sequences.files import velocity_name, velocity_pixels_per_frame
    from allogrid.sequences.windows import WindowRef, view_geometry

    path = Path(path)
    with storage.GridFile(path, required=(frame, f"{frame}_velocity", f"common_{frame}", "window_start",
                                          "ego_pose")) as grid:
        meta = storage.check_meta(path, grid.meta, needs=("scene", *expect))
        starts = storage.check_window_start(path, np.asarray(grid["window_start"]))
    check_geometry(path, meta, expect)
    rows = chosen_rows(choice, starts.size, path, "windows")
    refs = [WindowRef(meta["scene"], path, int(i), int(starts[i])) for i in rows]
    with tempfile.TemporaryDirectory(prefix="allogrid-predict-") as tmp:
        build_split(refs, frame, [size], Path(tmp), "test", masked=True, frames_in=expect["frames_in"][1])
        frames = np.load(Path(tmp) / f"test_{size}.npy")
        masks = np.load(Path(tmp) / f"test_mask_{size}.npy")
        velocity = None
        if needs_velocity:
            geometry = view_geometry(path)
            mps = np.load(Path(tmp) / velocity_name("test", size))
            velocity = velocity_pixels_per_frame(mps, geometry["size_m"], geometry["dt_s"], size)
    return Windows(frames, masks, velocity, rows, [meta["scene"]] * len(rows),
                   starts[rows].astype(np.int64), masked=True)


def from_sequences(folder: Path, frame: str, split: str, size: int, expect: dict[str, tuple[str, object]],
                   choice: Sequence[int] | None, needs_velocity: bool, params_name: str) -> Windows:
    """Windows ``choice`` of a sequences folder's ``split``: the test windows as the
    evaluation reads them (masked), the training windows as the training does."""
    from allogrid.commands.evaluate import load_test_set
    from allogrid.sequences.files import check_meta_fits_run, load_last_input_velocity, read_meta
    from allogrid.training.trainer import load_windows

    folder = Path(folder)
    meta = read_meta(folder, frame)
    grids = meta.get("grids") if isinstance(meta.get("grids"), dict) else {}
    check_geometry(folder / "meta.json", grids, expect)
    frames_in, frames_out = expect["frames_in"][1], expect["frames_out"][1]
    if split == "test":
        frames, masks, _pose = load_test_set(folder, size)
    else:
        path = folder / f"train_{size}.npy"
        if not path.is_file():
            raise AllogridError(f"missing {path}: the model takes {size} px windows (the sequences stage writes "
                                "train_<size>.npy for every models.<net>.input_size)")
        frames = load_windows(path, frames_in + frames_out, size)
        masks = None
    seq = {"frames_in": frames_in, "frames_out": frames_out, "dt_s": expect["dt_s"][1]}
    check_meta_fits_run(meta, folder, seq, split, frames.shape[1], params_name)
    listed = meta.get(split, {}).get("windows", [])
    if len(listed) != len(frames):
        raise AllogridError(f"{folder / f'{split}_{size}.npy'} holds {len(frames)} {split} windows but "
                            f"{folder / 'meta.json'} lists {len(listed)}: the folder mixes two runs of "
                            "`allogrid sequences`")
    rows = chosen_rows(choice, len(frames), folder, f"{split} windows")
    velocity = (load_last_input_velocity(folder, split, size, frames_in, frames.shape, frame=frame)[rows]
                if needs_velocity else None)
    picked = np.asarray(frames[rows])
    region = np.asarray(masks[rows]) if masks is not None else np.ones(picked.shape[:2] + picked.shape[3:], bool)
    return Windows(picked, region, velocity, rows, [str(listed[i]["scene"]) for i in rows],
                   np.asarray([int(listed[i].get("start_frame", -1)) for i in rows], np.int64),
                   masked=split == "test")
