"""One scene reader for real and synthetic nuScenes dataroots, on top of nuscenes-devkit.

For a scene it yields the LIDAR_TOP sweeps at a chosen rate (the paper's grids are 10 Hz:
every other 20 Hz sweep, picked by timestamp), each with its points in the ego frame
(through ``calibrated_sensor``), the lidar origin in the ego frame, the ego pose in the
global frame and the timestamp; and the annotated boxes at any time, interpolated between
the 2 Hz keyframes. Broken input (a truncated ``.pcd.bin``, a missing sweep file, a table
that does not parse or whose references dangle) raises ``AllogridError`` naming the file.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from allogrid.data import invariants
from allogrid.data import splits as splits_mod
from allogrid.errors import AllogridError

log = logging.getLogger(__name__)

CHANNEL = "LIDAR_TOP"
TABLES = (
    "attribute", "calibrated_sensor", "category", "ego_pose", "instance", "log", "map",
    "sample", "sample_annotation", "sample_data", "scene", "sensor", "visibility",
)
POINT_DIMS = 5  # x, y, z, intensity, ring: nuScenes' .pcd.bin layout
MAX_ABS_COORD_M = 1000.0  # no lidar return is a kilometre away: larger values mean garbage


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


def quaternion_matrix(wxyz) -> np.ndarray:
    """Rotation matrix of a nuScenes quaternion [w, x, y, z]."""
    w, x, y, z = np.asarray(wxyz, dtype=np.float64) / np.linalg.norm(wxyz)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def quaternion_yaw(wxyz) -> float:
    """Heading (rotation about z) of a nuScenes quaternion, CCW from +x."""
    rot = quaternion_matrix(wxyz)
    return float(np.arctan2(rot[1, 0], rot[0, 0]))


def read_points(path: str | Path) -> np.ndarray:
    """A ``.pcd.bin`` as (N, 5) float32, refusing truncated or non-finite files."""
    path = Path(path)
    if not path.is_file():
        raise AllogridError(f"lidar sweep file is missing: {path}")
    # the size on disk, not what fromfile read: a cut inside a float is dropped by fromfile
    size = path.stat().st_size
    if size % (POINT_DIMS * 4):
        raise AllogridError(
            f"lidar sweep {path} is truncated or corrupt: {size} bytes is not a whole "
            f"number of {POINT_DIMS} x float32 points (x, y, z, intensity, ring; {POINT_DIMS * 4} bytes each)"
        )
    if size == 0:
        raise AllogridError(f"lidar sweep {path} holds no points (expected {POINT_DIMS} x float32 per point)")
    points = np.fromfile(path, dtype=np.float32).reshape(-1, POINT_DIMS)
    if not np.isfinite(points).all() or (np.abs(points[:, :3]) > MAX_ABS_COORD_M).any():
        raise AllogridError(
            f"lidar sweep {path} is corrupt: non-finite or implausible coordinates "
            f"(expected |x|, |y|, |z| <= {MAX_ABS_COORD_M:g} m)"
        )
    return points


def _check_tables(table_root: Path, param: str = "dataset.version") -> None:
    if not table_root.is_dir():
        found = sorted(p.parent.name for p in table_root.parent.glob("*/scene.json"))
        raise AllogridError(
            f"nuScenes version folder not found: {table_root} ({param} is {table_root.name!r}; "
            f"the dataroot {table_root.parent} holds {found or 'no version folder'}): set {param} to one of them"
        )
    for table in TABLES:
        if not (table_root / f"{table}.json").is_file():
            raise AllogridError(f"nuScenes table missing: {table_root / table}.json")


def _find_broken_table(table_root: Path) -> str:
    for table in TABLES:
        path = table_root / f"{table}.json"
        try:
            content = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
            return f"{path} does not parse as JSON ({exc})"
        if not isinstance(content, list):
            return f"{path} must hold a JSON list of records"
    return f"the tables under {table_root} do not fit together"


def _load_nuscenes(dataroot: Path, version: str, param: str = "dataset.version"):
    from allogrid.data.devkit import nuscenes_class

    NuScenes = nuscenes_class()

    table_root = dataroot / version
    _check_tables(table_root, param)
    try:
        return NuScenes(version=version, dataroot=str(dataroot), verbose=False)
    except (json.JSONDecodeError, UnicodeDecodeError, TypeError, AttributeError) as exc:
        raise AllogridError(f"broken nuScenes table: {_find_broken_table(table_root)}") from exc
    except Exception as exc:  # the devkit signals dangling tokens with bare KeyError/assert
        detail = _find_broken_table(table_root)
        raise AllogridError(
            f"broken nuScenes table: {detail}: {type(exc).__name__}: {exc} "
            "(a record refers to a token that no table holds, or a field is missing)"
        ) from exc


class SceneReader:
    """Scenes of one dataroot; ``test_version`` adds a second version folder (the paper's
    v1.0-test next to v1.0-trainval) whose scenes form the test split."""

    def __init__(self, dataroot: str | Path, version: str, test_version: str | None = None):
        self.dataroot = Path(dataroot)
        if not self.dataroot.is_dir():
            raise AllogridError(f"dataroot not found: {self.dataroot} (dataset.root)")
        self.version = version
        self.test_version = test_version
        self._dbs: dict[str, object] = {}
        self._scene_db: dict[str, tuple[object, dict]] = {}
        self._keyframes: dict[str, dict] = {}
        self._sweeps: dict[str, list[dict]] = {}
        self.synthetic = splits_mod.is_synthetic(self.dataroot)

    def _db(self, version: str):
        if version not in self._dbs:
            param = "dataset.version" if version == self.version else "dataset.test_version"
            nusc = _load_nuscenes(self.dataroot, version, param)
            table_root = self.dataroot / version
            # the devkit indexes tokens in a dict, so of two records with one token it keeps
            # the last without a word; scene names are how every stage names a scene
            index = getattr(nusc, "_token2ind", {})
            for table in ("scene", "sample", "sample_data", "ego_pose", "calibrated_sensor",
                          "sample_annotation", "instance"):
                records = getattr(nusc, table)
                # the devkit's own index has one entry per distinct token: comparing sizes
                # costs nothing on trainval's millions of records; the records are read only
                # to name a duplicate (or where a devkit version keeps no such index)
                if table not in index or len(index[table]) != len(records):
                    invariants.check_unique(table_root / f"{table}.json", [r["token"] for r in records])
            names = [scene["name"] for scene in nusc.scene]
            invariants.check_unique(table_root / "scene.json", names, what="scene name")
            clash = sorted(set(names) & set(self._scene_db))
            if clash:
                raise AllogridError(f"{table_root / 'scene.json'}: scene {clash[0]!r} is also in another version "
                                    f"folder of {self.dataroot} (expected every scene name once)")
            self._dbs[version] = nusc
            for scene in nusc.scene:
                self._scene_db[scene["name"]] = (nusc, scene)
        return self._dbs[version]

    @staticmethod
    def _get(nusc, table: str, token: str, referrer: str, by: str):
        """``nusc.get(table, token)``, naming the record that refers to a missing token."""
        try:
            return nusc.get(table, token)
        except KeyError as exc:
            root = Path(nusc.table_root)
            raise AllogridError(
                f"{root / (by + '.json')}: {referrer} refers to {table} token {token!r}, which "
                f"{root / (table + '.json')} does not hold (expected every reference to resolve)"
            ) from exc

    def _versions(self) -> list[str]:
        return [self.version] + ([self.test_version] if self.test_version else [])

    def _scene(self, name: str):
        if name not in self._scene_db:
            for version in self._versions():
                self._db(version)
        if name not in self._scene_db:
            raise AllogridError(
                f"scene {name!r} not found in {self.dataroot} (versions {self._versions()})"
            )
        return self._scene_db[name]

    def scene_names(self, split: str) -> list[str]:
        """Scenes of ``split`` ("train" | "test") that this dataroot holds, in split order."""
        if split not in ("train", "test"):
            raise AllogridError(f"unknown split {split!r}: expected 'train' or 'test'")
        if self.synthetic:
            wanted = splits_mod.read_synth_splits(self.dataroot)[split]
        else:
            wanted = splits_mod.nuscenes_split(self.version, self.test_version, split)
        version = self.test_version if (split == "test" and self.test_version) else self.version
        present = {s["name"] for s in self._db(version).scene}
        return [name for name in wanted if name in present]

    def sweeps(self, scene_name: str) -> list[dict]:
        """The scene's LIDAR_TOP sample_data records in time order (keyframes and sweeps).

        Checked on the way (``allogrid.data.invariants``): every token resolves, timestamps
        increase, the ego poses and the lidar calibration are finite and plausible.
        """
        if scene_name in self._sweeps:
            return self._sweeps[scene_name]
        nusc, scene = self._scene(scene_name)
        where = f"scene {scene_name!r}"
        first = self._get(nusc, "sample", scene["first_sample_token"], f"{where} (first_sample_token)", "scene")
        last = self._get(nusc, "sample", scene["last_sample_token"], f"{where} (last_sample_token)", "scene")
        if CHANNEL not in first["data"]:
            raise AllogridError(f"scene {scene_name!r} has no {CHANNEL} data")
        root = Path(nusc.table_root)
        end_us = invariants.check_timestamp(root / "sample.json", last)
        records = []
        token = first["data"][CHANNEL]
        while token:
            record = self._get(nusc, "sample_data", token, f"the {CHANNEL} chain of {where}",
                               "sample_data" if records else "sample")
            # before any comparison: a string or NaN would fail it or pass it wrongly
            if invariants.check_timestamp(root / "sample_data.json", record) > end_us:
                break
            # checked here, not after the walk: a chain whose `next` leads back would loop
            if records and record["timestamp"] <= records[-1]["timestamp"]:
                invariants.check_increasing(Path(nusc.table_root) / "sample_data.json",
                                            [records[-1]["token"], record["token"]],
                                            [records[-1]["timestamp"], record["timestamp"]], f"the {CHANNEL} chain of {where}")
            records.append(record)
            token = record["next"]
        if not records:
            raise AllogridError(f"{Path(nusc.table_root) / 'sample_data.json'}: {where} has no {CHANNEL} sweep "
                                "between its first and last sample (expected a sweep every 0.05 s)")
        self._check_poses(nusc, records, where)
        self._sweeps[scene_name] = records
        return records

    def _check_poses(self, nusc, records: list[dict], where: str) -> None:
        """Ego poses and lidar calibrations of a scene's sweeps: resolvable, finite, plausible."""
        root = Path(nusc.table_root)
        poses = [self._get(nusc, "ego_pose", r["ego_pose_token"], f"sweep {r['token']!r} of {where}", "sample_data")
                 for r in records]
        calib_tokens = list(dict.fromkeys(r["calibrated_sensor_token"] for r in records))
        calibs = [self._get(nusc, "calibrated_sensor", t, f"a sweep of {where}", "sample_data") for t in calib_tokens]
        pose_tokens = [p["token"] for p in poses]
        table = root / "ego_pose.json"
        xyz = invariants.field_array(table, poses, "translation", 3)
        invariants.check_positions(table, pose_tokens, xyz, invariants.MAX_ABS_POSITION_M, "ego")
        invariants.check_rotations(table, pose_tokens, invariants.field_array(table, poses, "rotation", 4), "ego")
        invariants.check_ego_speed(table, pose_tokens, xyz[:, :2], np.array([r["timestamp"] for r in records]))
        table = root / "calibrated_sensor.json"
        invariants.check_positions(table, calib_tokens, invariants.field_array(table, calibs, "translation", 3),
                                   invariants.MAX_SENSOR_OFFSET_M, "sensor")
        invariants.check_rotations(table, calib_tokens, invariants.field_array(table, calibs, "rotation", 4), "sensor")

    def check_scene(self, scene_name: str) -> None:
        """Every record the reader would use for the scene, checked without reading its points."""
        self.sweeps(scene_name)
        self._scene_keyframes(scene_name)

    def frames(self, scene_name: str, rate_hz: float = 10.0) -> Iterator[Frame]:
        """The scene's sweeps at ``rate_hz``: for each tick of a clock starting at the first
        sweep, the sweep nearest in time (each sweep used at most once)."""
        nusc, _ = self._scene(scene_name)
        records = self.sweeps(scene_name)
        times = np.array([r["timestamp"] for r in records], dtype=np.int64)
        period_us = 1e6 / rate_hz
        ticks = times[0] + np.arange(0, times[-1] - times[0] + period_us / 2, period_us)
        pos = np.clip(np.searchsorted(times, ticks), 1, len(times) - 1)
        nearer_left = (ticks - times[pos - 1]) <= (times[pos] - ticks)
        chosen = np.unique(np.where(nearer_left, pos - 1, pos)) if len(times) > 1 else np.array([0])
        for i in chosen:
            yield self._frame(nusc, records[int(i)])

    def _frame(self, nusc, record: dict) -> Frame:
        calib = nusc.get("calibrated_sensor", record["calibrated_sensor_token"])
        pose = nusc.get("ego_pose", record["ego_pose_token"])
        points = read_points(self.dataroot / record["filename"])
        rot = quaternion_matrix(calib["rotation"])
        sensor_xyz = np.asarray(calib["translation"], dtype=np.float64)
        xyz_ego = points[:, :3].astype(np.float64) @ rot.T + sensor_xyz
        points_ego = np.concatenate([xyz_ego, points[:, 3:4]], axis=1).astype(np.float32)
        return Frame(
            timestamp_us=int(record["timestamp"]),
            points_ego=points_ego,
            sensor_xyz_ego_m=sensor_xyz,
            ego_xy_m=np.asarray(pose["translation"][:2], dtype=np.float64),
            ego_yaw_rad=quaternion_yaw(pose["rotation"]),
            sample_data_token=record["token"],
            is_key_frame=bool(record["is_key_frame"]),
        )

    def _scene_keyframes(self, scene_name: str) -> dict:
        """Per keyframe: timestamp and the annotations as arrays, velocity from neighbours."""
        if scene_name in self._keyframes:
            return self._keyframes[scene_name]
        nusc, scene = self._scene(scene_name)
        root = Path(nusc.table_root)
        where = f"scene {scene_name!r}"
        frames = []
        token, by = scene["first_sample_token"], "scene"
        while token:
            sample = self._get(nusc, "sample", token, f"the sample chain of {where}", by)
            by = "sample"
            invariants.check_timestamp(root / "sample.json", sample)
            if sample["scene_token"] != scene["token"] or (frames and sample["timestamp"] <= frames[-1]["timestamp_us"]):
                raise AllogridError(f"{root / 'sample.json'}: sample {sample['token']!r} in the chain of {where} "
                                    "belongs to another scene or is not later than the sample before it "
                                    "(expected the scene's keyframes in time order)")
            anns = [self._get(nusc, "sample_annotation", a, f"sample {sample['token']!r}", "sample") for a in sample["anns"]]
            ann_tokens = [a["token"] for a in anns]
            table = root / "sample_annotation.json"
            invariants.check_positions(table, ann_tokens, invariants.field_array(table, anns, "translation", 3),
                                       invariants.MAX_ABS_POSITION_M, "box")
            invariants.check_rotations(table, ann_tokens, invariants.field_array(table, anns, "rotation", 4), "box")
            invariants.check_sizes(table, ann_tokens, invariants.field_array(table, anns, "size", 3))
            try:
                # the devkit follows each annotation's prev/next for its velocity
                velocity = np.array([nusc.box_velocity(a["token"])[:2] for a in anns], dtype=np.float64).reshape(-1, 2)
            except KeyError as exc:
                raise AllogridError(f"{table}: an annotation of sample {sample['token']!r} has a prev or next "
                                    f"token that the table does not hold ({exc})") from exc
            frames.append({
                "timestamp_us": sample["timestamp"],
                "instance": [a["instance_token"] for a in anns],
                "category": [a["category_name"] for a in anns],
                "center": np.array([a["translation"][:2] for a in anns], dtype=np.float64).reshape(-1, 2),
                # nuScenes stores size as [width, length, height]
                "size_lw": np.array([[a["size"][1], a["size"][0]] for a in anns], dtype=np.float64).reshape(-1, 2),
                "yaw": np.array([quaternion_yaw(a["rotation"]) for a in anns], dtype=np.float64),
                "velocity": velocity,
            })
            token = sample["next"]
        self._keyframes[scene_name] = {"times": np.array([f["timestamp_us"] for f in frames]), "frames": frames}
        return self._keyframes[scene_name]

    def boxes(self, scene_name: str, timestamp_us: int) -> Boxes:
        """Ground-truth boxes at ``timestamp_us``: tracks annotated at both neighbouring
        keyframes are interpolated linearly (yaw along the shorter arc); a track annotated at
        only one of them appears while that keyframe is the nearer one. Outside the scene's
        keyframes, the first or last keyframe's boxes."""
        kf = self._scene_keyframes(scene_name)
        times, frames = kf["times"], kf["frames"]
        i1 = int(np.searchsorted(times, timestamp_us, side="left"))
        if i1 == 0 or i1 >= len(times):
            f = frames[0 if i1 == 0 else -1]
            return Boxes(f["center"], f["size_lw"], f["yaw"], f["velocity"], list(f["category"]), list(f["instance"]))
        i0 = i1 - 1
        f0, f1 = frames[i0], frames[i1]
        w = (timestamp_us - times[i0]) / (times[i1] - times[i0])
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
