"""Which windows of which grid files make a split, checked to fit together, and the split's
counts (against the paper's, and the scenes left without a window)."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from allogrid.errors import AllogridError
from allogrid.grids import storage
from allogrid.values import is_count

log = logging.getLogger(__name__)

FRAME_KINDS = ("allo", "ego")

# the grid meta fields this stage reads (the rest of the grid contract: storage.check_view)
META_NEEDS = ("scene", "frames_in", "frames_out", "size_m", "dt_s")

# the paper's windows (Section V-A): 4,250 for training and 750 for testing, five 3.5 s
# sequences of each of the 850 trainval and 150 test scenes
PAPER_WINDOWS = {"train": 4250, "test": 750}


@dataclass(frozen=True)
class WindowRef:
    """One window of one scene's grid file."""

    scene: str
    path: Path
    index: int  # row in the file's window axis
    start_frame: int  # first frame's index among the scene's 10 Hz frames


def open_grid_file(path: Path) -> storage.GridFile:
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


def scene_of(path: Path) -> str:
    return path.name.removesuffix(".npz")


def list_windows(paths: Sequence[Path], window_len: int, disjoint_only: bool, per_scene: int | None,
                 split: str = "") -> tuple[list[WindowRef], dict]:
    """The windows to take from each file, and the split's window counts (``window_counts``).

    For the test set only windows that do not overlap are kept (``disjoint``: as the paper's
    five 3.5 s sequences per scene), at most ``per_scene`` of them; the training set takes every window the grids stage rendered.
    A scene left without a window (too short, or its windows dropped at gaps in its sweep
    chain) is logged and named in the counts, never left out silently.
    """
    refs: list[WindowRef] = []
    dropped = {"at_gap": 0, "at_scene_end": 0}
    empty: list[str] = []
    for path in paths:
        with open_grid_file(path) as grid:
            starts = storage.check_window_start(path, np.asarray(grid["window_start"]))
            grid_dropped = grid.meta.get("windows_dropped") if isinstance(grid.meta, dict) else None
            gaps_after = gap_frames(path, grid.meta)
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
            keep = disjoint(starts, gaps_after, window_len)
        idx = np.flatnonzero(keep)
        if per_scene is not None:
            idx = idx[:per_scene]
        refs.extend(WindowRef(scene_of(path), path, int(i), int(starts[i])) for i in idx)
    return refs, window_counts(split, len(refs), len(paths), empty, dropped)


def gap_frames(path: Path, meta: dict) -> np.ndarray:
    """The frames after which the grid file's scene has a gap in its sweep chain (meta
    ``frame_gaps``; none in a file without the key)."""
    gaps = meta.get("frame_gaps", []) if isinstance(meta, dict) else []
    if not (isinstance(gaps, list) and all(isinstance(g, dict) and is_count(g.get("after_frame")) for g in gaps)):
        raise AllogridError(f"{path}: meta frame_gaps is {str(gaps)[:80]!r}, expected a list of "
                            "{after_frame, step_s} records (written by `allogrid grids`)")
    return np.sort(np.array([g["after_frame"] for g in gaps], dtype=np.int64))


def disjoint(starts: np.ndarray, gaps_after: np.ndarray, window_len: int) -> np.ndarray:
    """Which windows to keep so that none overlaps another: starts a whole number of window
    lengths after the first start of their run of frames (the runs split at the gaps, after
    which the window starts begin again on their own stride)."""
    run = np.searchsorted(gaps_after, starts, side="left")  # the gaps before each start
    _, first, which = np.unique(run, return_index=True, return_inverse=True)
    return (starts - starts[first][which]) % window_len == 0


def window_counts(split: str, windows: int, scenes: int, empty: list[str], dropped: dict) -> dict:
    """A split's window counts against the paper's (``PAPER_WINDOWS``), as ``meta.json`` keeps them."""
    paper = PAPER_WINDOWS.get(split)
    log.info("%s: %d windows from %d scenes (the paper: %s); %d scene(s) without a window; the grids stage "
             "dropped %d window(s) at gaps in the sweep chain", split, windows, scenes,
             f"{paper:,}" if paper else "-", len(empty), dropped["at_gap"])
    return {"scenes": scenes, "scenes_without_window": empty, "grid_windows_dropped": dropped,
            "paper_count": paper}


def view_geometry(path: Path) -> dict:
    """``size_m`` (the views' side) and ``dt_s`` (the frame period) of a grid file, from its meta."""
    with storage.GridFile(path) as grid:
        meta = grid.meta
    try:
        return {"size_m": float(meta["size_m"]), "dt_s": float(meta["dt_s"])}
    except (KeyError, TypeError, ValueError) as exc:
        raise AllogridError(f"{path}: its meta lacks a numeric size_m or dt_s (expected a file of `allogrid grids`)") from exc


def window_shape(refs: Sequence[WindowRef], frame: str) -> tuple[int, int]:
    """Frames and channels of the windows (the first file's; ``check_made_alike`` makes them alike)."""
    with open_grid_file(refs[0].path) as grid:
        _, t, c, _, _ = grid[frame].shape
    return int(t), int(c)


def n_files(refs: Sequence[WindowRef]) -> int:
    return len({ref.path for ref in refs})
