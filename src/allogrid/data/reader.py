"""The reference scene reader: a scene's record built through nuscenes-devkit.

The pipeline reads tables with ``allogrid.data.tables`` (one table at a time, only what the
grid jobs need); this reader builds the same record (``allogrid.data.scene_record``) through
the official devkit's ``NuScenes``, which loads and cross-indexes every table of a version.
It is what the fast reader is tested against, and it refuses the same broken input
(``allogrid.data.invariants``) with ``AllogridError`` naming the file.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from allogrid.data import invariants
from allogrid.data import splits as splits_mod
from allogrid.data.scene_record import CHANNEL, FORMAT, IndexedScene
from allogrid.data.tables import TABLES, check_version_folder, refer_error
from allogrid.errors import AllogridError

log = logging.getLogger(__name__)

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
    check_version_folder(table_root, param)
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
        self._records: dict[str, dict] = {}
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
            raise refer_error(Path(nusc.table_root), by, referrer, table, token) from exc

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
        increase; ``record`` checks their poses and calibration.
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
        self._sweeps[scene_name] = records
        return records

    def check_scene(self, scene_name: str) -> None:
        """Every record the reader would use for the scene, checked without reading its points."""
        self.record(scene_name)

    def record(self, scene_name: str) -> dict:
        """The scene's record (``allogrid.data.scene_record``), as the devkit reads the tables."""
        if scene_name not in self._records:
            nusc, _ = self._scene(scene_name)
            records = self.sweeps(scene_name)
            where = f"scene {scene_name!r}"
            poses = [self._get(nusc, "ego_pose", r["ego_pose_token"], f"sweep {r['token']!r} of {where}", "sample_data")
                     for r in records]
            calibs = [self._get(nusc, "calibrated_sensor", r["calibrated_sensor_token"], f"a sweep of {where}",
                                "sample_data") for r in records]
            root = Path(nusc.table_root)
            pose_xyz = invariants.field_array(root / "ego_pose.json", poses, "translation", 3)
            pose_rot = invariants.field_array(root / "ego_pose.json", poses, "rotation", 4)
            times = np.array([r["timestamp"] for r in records], dtype=np.int64)
            invariants.check_ego_poses(root / "ego_pose.json", [p["token"] for p in poses], pose_xyz, pose_rot, times)
            calib_xyz = invariants.field_array(root / "calibrated_sensor.json", calibs, "translation", 3)
            calib_rot = invariants.field_array(root / "calibrated_sensor.json", calibs, "rotation", 4)
            invariants.check_calibrations(root / "calibrated_sensor.json", [c["token"] for c in calibs], calib_xyz, calib_rot)
            self._records[scene_name] = {
                "format": FORMAT, "scene": scene_name, "version": Path(nusc.table_root).name,
                "sweeps": {
                    "token": [r["token"] for r in records],
                    "timestamp_us": times,
                    "filename": [r["filename"] for r in records],
                    "is_key_frame": np.array([bool(r["is_key_frame"]) for r in records]),
                    "ego_translation_m": pose_xyz, "ego_rotation_wxyz": pose_rot,
                    "sensor_translation_m": calib_xyz, "sensor_rotation_wxyz": calib_rot,
                },
                **self._scene_keyframes(scene_name),
            }
        return self._records[scene_name]

    def frames(self, scene_name: str, rate_hz: float = 10.0) -> Iterator:
        """The scene's sweeps at ``rate_hz`` (``IndexedScene.frames``)."""
        return IndexedScene(self.record(scene_name), self.dataroot).frames(rate_hz)

    def boxes(self, scene_name: str, timestamp_us: int):
        """Ground-truth boxes at ``timestamp_us`` (``IndexedScene.boxes``)."""
        return IndexedScene(self.record(scene_name), self.dataroot).boxes(timestamp_us)

    def _scene_keyframes(self, scene_name: str) -> dict:
        """The keyframes and boxes columns of the scene's record, velocity from the devkit."""
        nusc, scene = self._scene(scene_name)
        root = Path(nusc.table_root)
        where = f"scene {scene_name!r}"
        samples, anns = [], []
        token, by = scene["first_sample_token"], "scene"
        while token:
            sample = self._get(nusc, "sample", token, f"the sample chain of {where}", by)
            by = "sample"
            invariants.check_timestamp(root / "sample.json", sample)
            if sample["scene_token"] != scene["token"] or (samples and sample["timestamp"] <= samples[-1]["timestamp"]):
                raise AllogridError(f"{root / 'sample.json'}: sample {sample['token']!r} in the chain of {where} "
                                    "belongs to another scene or is not later than the sample before it "
                                    "(expected the scene's keyframes in time order)")
            samples.append(sample)
            anns.append([self._get(nusc, "sample_annotation", a, f"sample {sample['token']!r}", "sample")
                         for a in sample["anns"]])
            token = sample["next"]
        invariants.check_chain_end(root / "scene.json", scene, [s["token"] for s in samples])
        flat = [a for per_sample in anns for a in per_sample]
        tokens = [a["token"] for a in flat]
        table = root / "sample_annotation.json"
        xyz = invariants.field_array(table, flat, "translation", 3)
        rot = invariants.field_array(table, flat, "rotation", 4)
        size = invariants.field_array(table, flat, "size", 3)
        invariants.check_boxes(table, tokens, xyz, rot, size)
        try:
            # the devkit follows each annotation's prev/next for its velocity
            velocity = np.array([nusc.box_velocity(t)[:2] for t in tokens], dtype=np.float64).reshape(-1, 2)
        except KeyError as exc:
            raise AllogridError(f"{table}: an annotation of {where} has a prev or next "
                                f"token that the table does not hold ({exc})") from exc
        counts = np.array([len(a) for a in anns], dtype=np.int64)
        return {
            "keyframes": {
                "token": [s["token"] for s in samples],
                "timestamp_us": np.array([s["timestamp"] for s in samples], dtype=np.int64),
                "first_box": np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64),
            },
            "boxes": {
                "instance": [a["instance_token"] for a in flat], "category": [a["category_name"] for a in flat],
                "translation_m": xyz, "size_wlh_m": size, "rotation_wxyz": rot, "velocity_xy_mps": velocity,
            },
        }
