"""One scene's records in the compact form a grid job reads: its lidar chain, poses,
calibration and boxes, and nothing of the rest of the dataroot.

nuScenes' tables describe every sensor of every scene of a version at once (v1.0-trainval:
2.6 million ``sample_data`` and ``ego_pose`` records). A grid job needs one scene's LIDAR_TOP
sweeps, so the data stage reads the tables once (``allogrid.data.tables``) and writes, for each
scene, a small JSON file of this form; a grid job then opens its scene in milliseconds
instead of loading the whole database. The same record can be built through nuscenes-devkit
(``allogrid.data.reader``, the reference reader), and the two are tested to agree.

A record (``FORMAT``) holds, per LIDAR_TOP sweep in time order: token, timestamp [us], file
name, keyframe flag, the ego pose (global frame) and the lidar calibration (ego frame); per
keyframe: token, timestamp and the slice of the box table annotated there; per box: instance,
category, centre [m, global], size [w, l, h, m], rotation [w, x, y, z] and the devkit's
velocity estimate [m/s] (null where it has none).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from allogrid.atomic import write_text_atomic
from allogrid.data import frame_clock
from allogrid.data.points import read_points
from allogrid.data.quaternions import quaternion_matrix, quaternion_yaw, quaternion_yaws
from allogrid.errors import AllogridError
from allogrid.values import is_count

FORMAT = "allogrid-scene-record/1"
CHANNEL = "LIDAR_TOP"

# field: (width, kind) of each column; width 0 is a scalar column
SWEEP_FIELDS = {
    "token": (0, "str"), "timestamp_us": (0, "int"), "filename": (0, "str"), "is_key_frame": (0, "bool"),
    "ego_translation_m": (3, "float"), "ego_rotation_wxyz": (4, "float"),
    "sensor_translation_m": (3, "float"), "sensor_rotation_wxyz": (4, "float"),
}
KEYFRAME_FIELDS = {"token": (0, "str"), "timestamp_us": (0, "int"), "first_box": (0, "int")}
BOX_FIELDS = {
    "instance": (0, "str"), "category": (0, "str"), "translation_m": (3, "float"),
    "size_wlh_m": (3, "float"), "rotation_wxyz": (4, "float"), "velocity_xy_mps": (2, "float"),
}


@dataclass(frozen=True)
class Frame:
    timestamp_us: int
    points_ego: np.ndarray  # (N, 4) float32: x, y, z [m] in the ego frame, intensity
    sensor_xyz_ego_m: np.ndarray  # (3,) float64: lidar origin in the ego frame
    ego_xy_m: np.ndarray  # (2,) float64: ego position, global frame
    ego_yaw_rad: float  # ego heading, global frame, CCW from +x (east)
    sample_data_token: str
    is_key_frame: bool


@dataclass(frozen=True)
class Boxes:
    """Annotated objects at one instant; K rows, all arrays in the global frame."""

    center_xy_m: np.ndarray  # (K, 2) float64
    size_lw_m: np.ndarray  # (K, 2) float64: length (along heading), width
    yaw_rad: np.ndarray  # (K,) float64
    velocity_xy_mps: np.ndarray  # (K, 2) float64; NaN where a track has one annotation
    category: list[str]
    instance_token: list[str]

    def __len__(self) -> int:
        return len(self.instance_token)


def _jsonable(column: Any) -> Any:
    """A column as JSON lists, NaN as null (JSON has no NaN)."""
    if isinstance(column, list):
        return column
    arr = np.asarray(column)
    if arr.dtype.kind != "f":
        return arr.tolist()
    obj = arr.astype(object)
    obj[~np.isfinite(arr)] = None
    return obj.tolist()


def to_text(record: dict[str, Any]) -> str:
    """The record as JSON text (the bytes a digest is taken of)."""
    out = {"format": FORMAT, "scene": record["scene"], "version": record["version"]}
    for table in ("sweeps", "keyframes", "boxes"):
        out[table] = {name: _jsonable(col) for name, col in record[table].items()}
    return json.dumps(out, separators=(",", ":"))


def write(path: str | Path, record: dict[str, Any]) -> str:
    """Write ``record`` atomically; returns the sha256 of the bytes written."""
    text = to_text(record)
    write_text_atomic(path, text)
    return hashlib.sha256(text.encode()).hexdigest()


def _column(path: Path, table: str, name: str, values: Any, width: int, kind: str, rows: int | None):
    where = f"{path}: {table}.{name}"
    if not isinstance(values, list) or (rows is not None and len(values) != rows):
        raise AllogridError(f"{where} must be a list of {rows if rows is not None else 'the'} entries "
                            f"(one per {table[:-1]}), got {type(values).__name__} of {len(values) if isinstance(values, list) else '-'}")
    if kind == "str":
        if not all(isinstance(v, str) for v in values):
            raise AllogridError(f"{where} must hold strings")
        return list(values)
    if kind == "bool":
        if not all(isinstance(v, bool) for v in values):
            raise AllogridError(f"{where} must hold true/false")
        return np.array(values, dtype=bool)
    if kind == "int":
        if not all(is_count(v) for v in values):
            raise AllogridError(f"{where} must hold whole numbers >= 0")
        return np.array(values, dtype=np.int64)
    ok = all(isinstance(v, list) and len(v) == width and all(x is None or (isinstance(x, (int, float)) and not isinstance(x, bool)) for x in v)
             for v in values)
    if not ok:
        raise AllogridError(f"{where} must hold lists of {width} numbers")
    arr = np.array([[np.nan if x is None else x for x in v] for v in values], dtype=np.float64).reshape(len(values), width)
    return arr


def _table(path: Path, content: dict, table: str, fields: dict, rows: int | None = None) -> dict[str, Any]:
    block = content.get(table)
    if not isinstance(block, dict) or set(block) != set(fields):
        raise AllogridError(f"{path}: {table!r} must hold the columns {sorted(fields)}")
    first = next(iter(fields))
    n = len(block[first]) if rows is None and isinstance(block[first], list) else rows
    return {name: _column(path, table, name, block[name], width, kind, n) for name, (width, kind) in fields.items()}


def read(path: str | Path, expect_sha256: str | None = None) -> dict[str, Any]:
    """A record written by ``write``, checked for shape and, when given, its digest."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise AllogridError(f"scene record {path} cannot be read ({exc.strerror or exc}); "
                            "expected the file `allogrid data` writes for the scene: rerun `allogrid data`") from exc
    if expect_sha256 is not None and hashlib.sha256(raw).hexdigest() != expect_sha256:
        raise AllogridError(f"scene record {path} is not the one `allogrid data` wrote (its sha256 differs from the "
                            "dataset manifest's): rerun `allogrid data`")
    try:
        content = json.loads(raw)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise AllogridError(f"scene record {path} is not valid JSON ({exc}); expected the file `allogrid data` writes") from exc
    if not isinstance(content, dict) or content.get("format") != FORMAT:
        raise AllogridError(f"{path}: not a scene record of format {FORMAT!r}: rerun `allogrid data`")
    for key in ("scene", "version"):
        if not isinstance(content.get(key), str):
            raise AllogridError(f"{path}: {key!r} must be a string")
    record = {key: content[key] for key in ("format", "scene", "version")}
    record["sweeps"] = _table(path, content, "sweeps", SWEEP_FIELDS)
    record["keyframes"] = _table(path, content, "keyframes", KEYFRAME_FIELDS)
    record["boxes"] = _table(path, content, "boxes", BOX_FIELDS)
    _check_consistent(path, record)
    return record


def _check_consistent(path: Path, record: dict[str, Any]) -> None:
    sweeps, keyframes, boxes = record["sweeps"], record["keyframes"], record["boxes"]
    if not len(sweeps["token"]):
        raise AllogridError(f"{path}: the scene has no {CHANNEL} sweep")
    for name, table in (("sweeps", sweeps), ("keyframes", keyframes)):
        if len(table["timestamp_us"]) > 1 and (np.diff(table["timestamp_us"]) <= 0).any():
            raise AllogridError(f"{path}: {name}.timestamp_us must increase")
    for name in ("ego_translation_m", "ego_rotation_wxyz", "sensor_translation_m", "sensor_rotation_wxyz"):
        if not np.isfinite(sweeps[name]).all():
            raise AllogridError(f"{path}: sweeps.{name} holds a missing or non-finite number")
    starts = keyframes["first_box"]
    n_boxes = len(boxes["instance"])
    if len(starts) and (starts[0] != 0 or (np.diff(starts) < 0).any() or starts[-1] > n_boxes):
        raise AllogridError(f"{path}: keyframes.first_box must rise from 0 to at most the {n_boxes} boxes")
    for name in ("translation_m", "size_wlh_m", "rotation_wxyz"):
        if not np.isfinite(boxes[name]).all():
            raise AllogridError(f"{path}: boxes.{name} holds a missing or non-finite number")


class IndexedScene:
    """A scene's frames and boxes, from its record; the lidar files are read from ``dataroot``."""

    def __init__(self, record: dict[str, Any], dataroot: str | Path):
        self.record = record
        self.name = record["scene"]
        self.dataroot = Path(dataroot)
        kf = record["keyframes"]
        boxes = record["boxes"]
        bounds = np.append(kf["first_box"], len(boxes["instance"]))
        wlh = boxes["size_wlh_m"]
        yaw = quaternion_yaws(boxes["rotation_wxyz"])
        self._times = kf["timestamp_us"]
        # one dict per keyframe, as the interpolation below reads it
        self._frames = [{
            "instance": boxes["instance"][a:b],
            "category": boxes["category"][a:b],
            "center": boxes["translation_m"][a:b, :2],
            # nuScenes stores size as [width, length, height]
            "size_lw": wlh[a:b][:, [1, 0]],
            "yaw": yaw[a:b],
            "velocity": boxes["velocity_xy_mps"][a:b],
        } for a, b in zip(bounds[:-1], bounds[1:], strict=True)]

    @property
    def n_sweeps(self) -> int:
        return len(self.record["sweeps"]["token"])

    def n_frames(self, rate_hz: float = 10.0) -> int:
        """How many frames ``frames(rate_hz)`` yields (without reading a lidar file)."""
        return len(frame_clock.frame_sweeps(self.record["sweeps"]["timestamp_us"], 1.0 / rate_hz))

    def frames(self, rate_hz: float = 10.0) -> Iterator[Frame]:
        """The scene's sweeps at ``rate_hz``: for each tick of a clock starting at the first
        sweep, the sweep nearest in time if it is within half a sweep period of the tick
        (``allogrid.data.frame_clock``; a tick in a gap of the chain has no frame)."""
        for i in frame_clock.frame_sweeps(self.record["sweeps"]["timestamp_us"], 1.0 / rate_hz):
            yield self.frame(int(i))

    def frame(self, i: int) -> Frame:
        s = self.record["sweeps"]
        points = read_points(self.dataroot / s["filename"][i])
        rot = quaternion_matrix(s["sensor_rotation_wxyz"][i])
        sensor_xyz = np.array(s["sensor_translation_m"][i], dtype=np.float64)
        xyz_ego = points[:, :3].astype(np.float64) @ rot.T + sensor_xyz
        return Frame(
            timestamp_us=int(s["timestamp_us"][i]),
            points_ego=np.concatenate([xyz_ego, points[:, 3:4]], axis=1).astype(np.float32),
            sensor_xyz_ego_m=sensor_xyz,
            ego_xy_m=np.array(s["ego_translation_m"][i][:2], dtype=np.float64),
            ego_yaw_rad=quaternion_yaw(s["ego_rotation_wxyz"][i]),
            sample_data_token=s["token"][i],
            is_key_frame=bool(s["is_key_frame"][i]),
        )

    def boxes(self, timestamp_us: int) -> Boxes:
        """Ground-truth boxes at ``timestamp_us``: tracks annotated at both neighbouring
        keyframes are interpolated linearly (yaw along the shorter arc); a track annotated at
        only one of them appears while that keyframe is the nearer one. Outside the scene's
        keyframes, the first or last keyframe's boxes."""
        times, frames = self._times, self._frames
        if not frames:
            empty = np.zeros((0, 2))
            return Boxes(empty, empty, np.zeros(0), empty, [], [])
        i1 = int(np.searchsorted(times, timestamp_us, side="left"))
        if i1 == 0 or i1 >= len(times):
            f = frames[0 if i1 == 0 else -1]
            return Boxes(f["center"], f["size_lw"], f["yaw"], f["velocity"], list(f["category"]), list(f["instance"]))
        f0, f1 = frames[i1 - 1], frames[i1]
        w = (timestamp_us - times[i1 - 1]) / (times[i1] - times[i1 - 1])
        index1 = {tok: k for k, tok in enumerate(f1["instance"])}
        both0 = np.array([k for k, tok in enumerate(f0["instance"]) if tok in index1], dtype=np.int64)
        both1 = np.array([index1[f0["instance"][k]] for k in both0], dtype=np.int64)
        dyaw = np.angle(np.exp(1j * (f1["yaw"][both1] - f0["yaw"][both0])))
        parts = [(
            (1 - w) * f0["center"][both0] + w * f1["center"][both1],
            (1 - w) * f0["size_lw"][both0] + w * f1["size_lw"][both1],
            np.angle(np.exp(1j * (f0["yaw"][both0] + w * dyaw))),
            (1 - w) * f0["velocity"][both0] + w * f1["velocity"][both1],
            [f0["category"][k] for k in both0],
            [f0["instance"][k] for k in both0],
        )]
        lone, lone_src = (f0, set(f0["instance"]) - set(f1["instance"])) if w < 0.5 else (f1, set(f1["instance"]) - set(f0["instance"]))
        idx = np.array([k for k, tok in enumerate(lone["instance"]) if tok in lone_src], dtype=np.int64)
        parts.append((lone["center"][idx], lone["size_lw"][idx], lone["yaw"][idx], lone["velocity"][idx],
                      [lone["category"][k] for k in idx], [lone["instance"][k] for k in idx]))
        return Boxes(
            np.concatenate([p[0] for p in parts]).reshape(-1, 2),
            np.concatenate([p[1] for p in parts]).reshape(-1, 2),
            np.concatenate([p[2] for p in parts]),
            np.concatenate([p[3] for p in parts]).reshape(-1, 2),
            [c for p in parts for c in p[4]],
            [t for p in parts for t in p[5]],
        )
