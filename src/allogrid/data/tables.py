"""nuScenes tables read one at a time into what the grid jobs need, and nothing else.

nuscenes-devkit builds every table of a version as Python dicts and cross-indexes them (for
v1.0-trainval: 2.6 million ``sample_data`` and ``ego_pose`` records, over 8 GB and about 40 s).
The grid jobs need only the LIDAR_TOP sweeps, their poses and calibration, and the boxes at the
keyframes. So this reader parses one table, keeps those columns as arrays and lets the table
go before it parses the next: the camera and radar records are dropped as soon as they are
read, and only the poses the lidar sweeps use are kept.

It applies the checks that ``allogrid.data.invariants`` describes to every scene it builds,
and follows the same conventions as the devkit: a sample's LIDAR_TOP keyframe is the key
sample_data record that names it; a scene's sweeps run along the ``next`` chain from its
first sample's keyframe up to its last sample's timestamp; annotations keep table order; an
annotation's velocity is the devkit's ``box_velocity`` (centred difference of its neighbours,
none beyond 1.5 s, 3 s when centred). A test compares the records with the devkit's.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from allogrid.data import invariants
from allogrid.data.scene_record import CHANNEL, FORMAT
from allogrid.errors import AllogridError

log = logging.getLogger(__name__)

# the 13 tables of the nuScenes schema; the devkit loads every one of them
TABLES = (
    "attribute", "calibrated_sensor", "category", "ego_pose", "instance", "log", "map",
    "sample", "sample_annotation", "sample_data", "scene", "sensor", "visibility",
)
MAX_VELOCITY_GAP_S = 1.5  # the devkit's box_velocity: no estimate across a longer gap (x2 centred)


def check_version_folder(table_root: Path, param: str = "dataset.version") -> None:
    """The version folder exists and holds the 13 tables."""
    if not table_root.is_dir():
        found = sorted(p.parent.name for p in table_root.parent.glob("*/scene.json"))
        raise AllogridError(
            f"nuScenes version folder not found: {table_root} ({param} is {table_root.name!r}; "
            f"the dataroot {table_root.parent} holds {found or 'no version folder'}): set {param} to one of them"
        )
    for table in TABLES:
        if not (table_root / f"{table}.json").is_file():
            raise AllogridError(f"nuScenes table missing: {table_root / table}.json")


def _parse(path: Path) -> list[dict]:
    import orjson

    try:
        content = orjson.loads(path.read_bytes())
    except OSError as exc:
        raise AllogridError(f"broken nuScenes table: {path} cannot be read ({exc.strerror or exc})") from exc
    except orjson.JSONDecodeError as exc:
        raise AllogridError(f"broken nuScenes table: {path} does not parse as JSON ({exc})") from exc
    if not isinstance(content, list):
        raise AllogridError(f"broken nuScenes table: {path} must hold a JSON list of records")
    if not all(isinstance(r, dict) for r in content):
        raise AllogridError(f"broken nuScenes table: {path} must hold a JSON list of records (objects)")
    return content


@contextlib.contextmanager
def _fields_of(path: Path) -> Iterator[None]:
    """A record without a field the schema has, or with a field of another type, named by table."""
    try:
        yield
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:
        raise AllogridError(
            f"broken nuScenes table: {path}: a record lacks a field of nuScenes' schema or holds one of "
            f"another type ({type(exc).__name__}: {exc})") from exc


def _strings(path: Path, records: list[dict], field: str) -> list[str]:
    with _fields_of(path):
        values = [r[field] for r in records]
    if not all(isinstance(v, str) for v in values):
        raise AllogridError(f"broken nuScenes table: {path}: the {field!r} of some record is not a string")
    return values


def _index(path: Path, tokens: list[str], what: str = "token") -> dict[str, int]:
    index = {tok: i for i, tok in enumerate(tokens)}
    if len(index) != len(tokens):
        invariants.check_unique(path, tokens, what)
    return index


def refer_error(root: Path, by: str, referrer: str, table: str, token: str, extra: str = "") -> AllogridError:
    return AllogridError(
        f"{root / (by + '.json')}: {referrer} refers to {table} token {token!r}, which "
        f"{root / (table + '.json')} does not hold{extra} (expected every reference to resolve)")


class VersionTables:
    """One version folder's scenes, their LIDAR_TOP chains, poses and boxes, as arrays."""

    def __init__(self, dataroot: str | Path, version: str, param: str = "dataset.version"):
        self.dataroot = Path(dataroot)
        self.version = version
        self.root = self.dataroot / version
        check_version_folder(self.root, param)
        self._read_scenes_and_samples()
        self._read_lidar()
        self._read_annotations()

    # ---- the tables, one at a time ------------------------------------------------------

    def _read_scenes_and_samples(self) -> None:
        path = self.root / "scene.json"
        self.scenes = _parse(path)
        _index(path, _strings(path, self.scenes, "token"))
        names = _strings(path, self.scenes, "name")
        self.scene_by_name = {s["name"]: s for s in self.scenes}
        invariants.check_unique(path, names, what="scene name")
        path = self.root / "sample.json"
        samples = _parse(path)
        self.sample_token = _strings(path, samples, "token")
        self.sample_index = _index(path, self.sample_token)
        with _fields_of(path):
            self.sample_next = _strings(path, samples, "next")
            self.sample_scene = _strings(path, samples, "scene_token")
            self.sample_time = [invariants.check_timestamp(path, s) for s in samples]

    def _read_lidar(self) -> None:
        path = self.root / "sensor.json"
        sensors = _parse(path)
        lidar_sensors = {tok for tok, ch in zip(_strings(path, sensors, "token"), _strings(path, sensors, "channel"), strict=True)
                         if ch == CHANNEL}
        path = self.root / "calibrated_sensor.json"
        calibs = _parse(path)
        tokens = _strings(path, calibs, "token")
        _index(path, tokens)
        self.calib = {}
        for tok, record in zip(tokens, calibs, strict=True):
            with _fields_of(path):
                if record["sensor_token"] in lidar_sensors:
                    self.calib[tok] = record
        path = self.root / "sample_data.json"
        records = _parse(path)
        _index(path, _strings(path, records, "token"))
        cal = _strings(path, records, "calibrated_sensor_token")
        # the cameras and radars (seven in eight records of a real version) go here
        lidar = [r for r, c in zip(records, cal, strict=True) if c in self.calib]
        del records, cal
        self.sd_token = _strings(path, lidar, "token")
        self.sd_index = {tok: i for i, tok in enumerate(self.sd_token)}
        with _fields_of(path):
            self.sd_next = _strings(path, lidar, "next")
            self.sd_pose = _strings(path, lidar, "ego_pose_token")
            self.sd_calib = _strings(path, lidar, "calibrated_sensor_token")
            self.sd_file = _strings(path, lidar, "filename")
            self.sd_sample = _strings(path, lidar, "sample_token")
            self.sd_key = [r["is_key_frame"] for r in lidar]
            self.sd_time = [invariants.check_timestamp(path, r) for r in lidar]
        if not all(isinstance(k, bool) for k in self.sd_key):
            raise AllogridError(f"broken nuScenes table: {path}: the 'is_key_frame' of some record is not true/false")
        # as the devkit's sample['data'][channel]: the (last) key record naming the sample
        self.key_lidar = {s: i for i, (s, k) in enumerate(zip(self.sd_sample, self.sd_key, strict=True)) if k}
        del lidar
        path = self.root / "ego_pose.json"
        poses = _parse(path)
        tokens = _strings(path, poses, "token")
        _index(path, tokens)
        needed = set(self.sd_pose)
        self.pose = {t: p for t, p in zip(tokens, poses, strict=True) if t in needed}

    def _read_annotations(self) -> None:
        path = self.root / "category.json"
        categories = _parse(path)
        category = dict(zip(_strings(path, categories, "token"), _strings(path, categories, "name"), strict=True))
        path = self.root / "instance.json"
        instances = _parse(path)
        inst_tokens = _strings(path, instances, "token")
        _index(path, inst_tokens)
        inst_cat = _strings(path, instances, "category_token")
        missing = next((c for c in inst_cat if c not in category), None)
        if missing is not None:
            raise refer_error(self.root, "instance", "an instance", "category", missing)
        inst_category = {t: category[c] for t, c in zip(inst_tokens, inst_cat, strict=True)}
        path = self.root / "sample_annotation.json"
        anns = _parse(path)
        tokens = _strings(path, anns, "token")
        index = _index(path, tokens)
        n = len(anns)
        with _fields_of(path):
            sample_of = _strings(path, anns, "sample_token")
            instance = _strings(path, anns, "instance_token")
            prev = np.array([index.get(t, -2) if t else -1 for t in _strings(path, anns, "prev")], dtype=np.int64)
            nxt = np.array([index.get(t, -2) if t else -1 for t in _strings(path, anns, "next")], dtype=np.int64)
            self.ann_translation = invariants.field_array(path, anns, "translation", 3)
            self.ann_size = invariants.field_array(path, anns, "size", 3)
            self.ann_rotation = invariants.field_array(path, anns, "rotation", 4)
        del anns
        for tok_list, table, name in ((sample_of, "sample", self.sample_index), (instance, "instance", inst_category)):
            bad = next((k for k, t in enumerate(tok_list) if t not in name), None)
            if bad is not None:
                raise refer_error(self.root, "sample_annotation", f"record {tokens[bad]!r}", table, tok_list[bad])
        bad = np.flatnonzero((prev == -2) | (nxt == -2))
        if len(bad):
            raise AllogridError(f"{path}: annotation {tokens[bad[0]]!r} has a prev or next token that the table "
                                "does not hold (expected every reference to resolve)")
        self.ann_token = tokens
        self.ann_instance = instance
        self.ann_category = [inst_category[t] for t in instance]
        ann_sample = np.array([self.sample_index[t] for t in sample_of], dtype=np.int64)
        self.ann_velocity = self._box_velocity(ann_sample, prev, nxt)
        # each sample's annotations, in table order (as the devkit's sample['anns'])
        self.ann_order = np.argsort(ann_sample, kind="stable")
        self.ann_bounds = np.searchsorted(ann_sample[self.ann_order], np.arange(len(self.sample_token) + 1))
        log.debug("%s: %d lidar sweeps, %d annotations", self.root, len(self.sd_token), n)

    def _box_velocity(self, ann_sample: np.ndarray, prev: np.ndarray, nxt: np.ndarray) -> np.ndarray:
        """The devkit's ``box_velocity`` (x, y) of every annotation at once."""
        me = np.arange(len(prev))
        first = np.where(prev >= 0, prev, me)
        last = np.where(nxt >= 0, nxt, me)
        times = np.array(self.sample_time, dtype=np.int64)
        dt_s = 1e-6 * times[ann_sample[last]] - 1e-6 * times[ann_sample[first]]
        limit = np.where((prev >= 0) & (nxt >= 0), 2 * MAX_VELOCITY_GAP_S, MAX_VELOCITY_GAP_S)
        with np.errstate(divide="ignore", invalid="ignore"):
            velocity = (self.ann_translation[last, :2] - self.ann_translation[first, :2]) / dt_s[:, None]
        velocity[(prev < 0) & (nxt < 0)] = np.nan
        velocity[dt_s > limit] = np.nan
        return velocity

    # ---- scenes -------------------------------------------------------------------------

    def scene_names(self) -> list[str]:
        return list(self.scene_by_name)

    def _sample(self, token: str, referrer: str, by: str) -> int:
        if token not in self.sample_index:
            raise refer_error(self.root, by, referrer, "sample", token)
        return self.sample_index[token]

    def _keyframe_chain(self, scene: dict, name: str) -> list[int]:
        where = f"scene {name!r}"
        path = self.root / "sample.json"
        chain = [self._sample(scene["first_sample_token"], f"{where} (first_sample_token)", "scene")]
        self._sample(scene["last_sample_token"], f"{where} (last_sample_token)", "scene")  # it must resolve
        while True:
            i = chain[-1]
            if self.sample_scene[i] != scene["token"] or (len(chain) > 1 and self.sample_time[i] <= self.sample_time[chain[-2]]):
                raise AllogridError(f"{path}: sample {self.sample_token[i]!r} in the chain of {where} belongs to "
                                    "another scene or is not later than the sample before it "
                                    "(expected the scene's keyframes in time order)")
            token = self.sample_next[i]
            if not token:
                break
            chain.append(self._sample(token, f"the sample chain of {where}", "sample"))
        invariants.check_chain_end(self.root / "scene.json", scene, [self.sample_token[i] for i in chain])
        return chain

    def _lidar_chain(self, name: str, keyframes: list[int]) -> list[int]:
        where = f"scene {name!r}"
        first = keyframes[0]
        if self.sample_token[first] not in self.key_lidar:
            raise AllogridError(f"scene {name!r} has no {CHANNEL} data")
        end_us = self.sample_time[keyframes[-1]]
        chain = [self.key_lidar[self.sample_token[first]]]
        while True:
            token = self.sd_next[chain[-1]]
            if not token:
                break
            if token not in self.sd_index:
                raise refer_error(self.root, "sample_data", f"the {CHANNEL} chain of {where}", "sample_data", token,
                             f" as a {CHANNEL} record")
            i = self.sd_index[token]
            if self.sd_time[i] > end_us:
                break
            # checked here, not after the walk: a chain whose `next` leads back would loop
            if self.sd_time[i] <= self.sd_time[chain[-1]]:
                invariants.check_increasing(self.root / "sample_data.json", [self.sd_token[chain[-1]], token],
                                            [self.sd_time[chain[-1]], self.sd_time[i]], f"the {CHANNEL} chain of {where}")
            chain.append(i)
        return chain

    def record(self, name: str) -> dict[str, Any]:
        """The scene's record (``allogrid.data.scene_record``), every invariant checked."""
        if name not in self.scene_by_name:
            raise AllogridError(f"scene {name!r} not found in {self.dataroot} (version {self.version})")
        scene = self.scene_by_name[name]
        where = f"scene {name!r}"
        with _fields_of(self.root / "scene.json"):
            keyframes = self._keyframe_chain(scene, name)
        sweeps = self._lidar_chain(name, keyframes)
        return {
            "format": FORMAT, "scene": name, "version": self.version,
            "sweeps": self._sweep_columns(sweeps, where),
            **self._box_columns(keyframes),
        }

    def _sweep_columns(self, chain: list[int], where: str) -> dict[str, Any]:
        root = self.root
        pose_tokens = [self.sd_pose[i] for i in chain]
        missing = next((k for k, t in enumerate(pose_tokens) if t not in self.pose), None)
        if missing is not None:
            raise refer_error(root, "sample_data", f"sweep {self.sd_token[chain[missing]]!r} of {where}", "ego_pose",
                         pose_tokens[missing])
        poses = [self.pose[t] for t in pose_tokens]
        calib_tokens = [self.sd_calib[i] for i in chain]
        calibs = [self.calib[t] for t in calib_tokens]
        times = np.array([self.sd_time[i] for i in chain], dtype=np.int64)
        table = root / "ego_pose.json"
        xyz = invariants.field_array(table, poses, "translation", 3)
        rot = invariants.field_array(table, poses, "rotation", 4)
        invariants.check_ego_poses(table, pose_tokens, xyz, rot, times)
        table = root / "calibrated_sensor.json"
        s_xyz = invariants.field_array(table, calibs, "translation", 3)
        s_rot = invariants.field_array(table, calibs, "rotation", 4)
        invariants.check_calibrations(table, calib_tokens, s_xyz, s_rot)
        return {
            "token": [self.sd_token[i] for i in chain], "timestamp_us": times,
            "filename": [self.sd_file[i] for i in chain], "is_key_frame": np.array([self.sd_key[i] for i in chain]),
            "ego_translation_m": xyz, "ego_rotation_wxyz": rot,
            "sensor_translation_m": s_xyz, "sensor_rotation_wxyz": s_rot,
        }

    def _box_columns(self, keyframes: list[int]) -> dict[str, Any]:
        rows = np.concatenate([self.ann_order[self.ann_bounds[k]:self.ann_bounds[k + 1]] for k in keyframes])
        counts = np.array([self.ann_bounds[k + 1] - self.ann_bounds[k] for k in keyframes], dtype=np.int64)
        tokens = [self.ann_token[i] for i in rows]
        table = self.root / "sample_annotation.json"
        invariants.check_boxes(table, tokens, self.ann_translation[rows], self.ann_rotation[rows], self.ann_size[rows])
        return {
            "keyframes": {
                "token": [self.sample_token[k] for k in keyframes],
                "timestamp_us": np.array([self.sample_time[k] for k in keyframes], dtype=np.int64),
                "first_box": np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64),
            },
            "boxes": {
                "instance": [self.ann_instance[i] for i in rows], "category": [self.ann_category[i] for i in rows],
                "translation_m": self.ann_translation[rows].reshape(-1, 3),
                "size_wlh_m": self.ann_size[rows].reshape(-1, 3),
                "rotation_wxyz": self.ann_rotation[rows].reshape(-1, 4),
                "velocity_xy_mps": self.ann_velocity[rows].reshape(-1, 2),
            },
        }


def versions_of(version: str, test_version: str | None) -> list[tuple[str, str, tuple[str, ...]]]:
    """(version folder, the parameter that names it, the splits it holds) of a dataset: with a
    test version (the paper's v1.0-test) it holds the test split and the main version the
    train split; otherwise the one version holds both."""
    if test_version:
        return [(version, "dataset.version", ("train",)), (test_version, "dataset.test_version", ("test",))]
    return [(version, "dataset.version", ("train", "test"))]


def scene_locations(dataroot: str | Path, version: str, param: str = "dataset.version") -> dict[str, str]:
    """Scene name -> the ``location`` of its log (nuScenes: boston-seaport,
    singapore-onenorth, singapore-queenstown, singapore-hollandvillage), in the order of the
    version's scene table; only the two small tables ``scene`` and ``log`` are read."""
    root = Path(dataroot) / version
    check_version_folder(root, param)
    scenes, logs = _parse(root / "scene.json"), _parse(root / "log.json")
    names = _strings(root / "scene.json", scenes, "name")
    log_tokens = _strings(root / "scene.json", scenes, "log_token")
    location_of = dict(zip(_strings(root / "log.json", logs, "token"), _strings(root / "log.json", logs, "location"),
                           strict=True))
    for name, token in zip(names, log_tokens, strict=True):
        if token not in location_of:
            raise refer_error(root, "scene", f"scene {name!r}", "log", token)
    return {name: location_of[token] for name, token in zip(names, log_tokens, strict=True)}


def find_scene(dataroot: str | Path, version: str, test_version: str | None, name: str) -> dict[str, Any]:
    """One scene's record, read from whichever version folder holds it (its small scene
    table says which, so the other version's large tables are not read)."""
    for v, param, _ in versions_of(version, test_version):
        root = Path(dataroot) / v
        check_version_folder(root, param)
        names = _strings(root / "scene.json", _parse(root / "scene.json"), "name")
        if name in names:
            return VersionTables(dataroot, v, param).record(name)
    raise AllogridError(f"scene {name!r} not found in {dataroot} "
                        f"(versions {[v for v, _, _ in versions_of(version, test_version)]})")
