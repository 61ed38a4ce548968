"""nuScenes tables at the size of v1.0-trainval (or v1.0-test), made here, for measuring.

The real trainval tables (850 scenes; 2.6 million ``sample_data`` and ``ego_pose`` records
over 6 cameras, 5 radars and the lidar; 1.17 million annotations) cannot be downloaded here,
and what a stage costs on them is decided by their size and shape, not by their content. So
this writes a version folder of that size and shape: the first scenes are copies of scenes
of a generated synthetic dataroot, with their real lidar sweeps (hard links) and
annotations; every other scene is metadata alone, a straight drive whose sweeps name files
that hold no points. Every scene has the camera and radar records a reader must skip, at
nuScenes' rates. ``sweep_drop_rate`` leaves out that share of the LIDAR_TOP sweeps that are
not keyframes, each on its own (a chain with a sweep missing now and then, as recordings
have: the grids stage makes no window across the gap, ``allogrid.data.frame_clock``); the
default 0 keeps every sweep. Scene names are the official ones of the version's split, so that a run of
the paper profile plans with them. ``v1.0-test`` is written as nuScenes ships it: without
annotations or instances.

    write_version(synth_root, "v1.0-synth", out_root, "v1.0-trainval", real_scenes=2)
"""

from __future__ import annotations

import logging
import os
import shutil
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from allogrid.data.tables import TABLES
from allogrid.errors import AllogridError

log = logging.getLogger(__name__)

# nuScenes' sensors and their rates [Hz] (the cameras 12, the radars about 13, the lidar 20)
CAMERAS = ("CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_RIGHT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_FRONT_LEFT")
RADARS = ("RADAR_FRONT", "RADAR_FRONT_LEFT", "RADAR_FRONT_RIGHT", "RADAR_BACK_LEFT", "RADAR_BACK_RIGHT")
RATES_HZ = {**{c: 12.0 for c in CAMERAS}, **{r: 13.0 for r in RADARS}, "LIDAR_TOP": 20.0}
SCENE_S = 20.0
KEYFRAME_HZ = 2.0
BOXES_PER_SAMPLE = 34    # 1,166,187 annotations over 34,149 samples
SAMPLES_PER_TRACK = 18   # 1,166,187 annotations over 64,386 instances
EGO_SPEED_MPS = 5.0
EMPTY_SWEEP = "sweeps/LIDAR_TOP/empty.pcd.bin"


def official_names(version: str) -> list[str]:
    """The scene names of ``version`` in nuScenes' official splits (train + val, or test)."""
    from allogrid.data.devkit import nuscenes_class

    nuscenes_class()
    from nuscenes.utils.splits import create_splits_scenes

    splits = create_splits_scenes()
    return splits["train"] + splits["val"] if version == "v1.0-trainval" else splits["test"]


def _tok(kind: int, scene: int, index) -> list[str]:
    """32-hex-digit tokens, unique per table kind, scene and index (as nuScenes' are)."""
    prefix = f"{kind:04x}{scene:08x}"
    return [f"{prefix}{int(i):020x}" for i in np.atleast_1d(index)]


def _link(tokens: list[str]) -> tuple[list[str], list[str]]:
    return [""] + tokens[:-1], tokens[1:] + [""]


class _Writer:
    """Accumulates the records of every table, scene after scene."""

    def __init__(self, shared: dict[str, list[dict]], sweep_drop_rate: float = 0.0):
        if not 0.0 <= sweep_drop_rate < 1.0:
            raise AllogridError(f"sweep_drop_rate is {sweep_drop_rate!r}, expected a share in [0, 1)")
        self.sweep_drop_rate = sweep_drop_rate
        self.tables: dict[str, list[dict]] = {t: [] for t in TABLES}
        for table in ("category", "attribute", "visibility"):
            self.tables[table] = list(shared[table])
        self.category = [c["token"] for c in shared["category"]]
        self.sensors = {ch: {"token": _tok(1, 0, i)[0], "channel": ch,
                             "modality": "lidar" if ch == "LIDAR_TOP" else "camera" if ch.startswith("CAM") else "radar"}
                        for i, ch in enumerate(RATES_HZ)}
        self.tables["sensor"] = list(self.sensors.values())

    def add_copied_scene(self, tables: dict[str, list[dict]], scene: dict, name: str, k: int, annotate: bool,
                         location: str | None = None) -> None:
        """A synthetic scene's own records, renamed, plus cameras and radars along its drive;
        its log's ``location`` replaced where one is given."""
        samples = _chain(tables["sample"], scene["first_sample_token"])
        sample_tokens = {s["token"] for s in samples}
        lidar = [r for r in tables["sample_data"] if r["sample_token"] in sample_tokens]
        if self.sweep_drop_rate:
            keep = self._kept(k, np.array([r["is_key_frame"] for r in lidar]))
            lidar = [{**r} for r, kept in zip(lidar, keep, strict=True) if kept]
            prev, nxt = _link([r["token"] for r in lidar])
            for r, p, n in zip(lidar, prev, nxt, strict=True):
                r["prev"], r["next"] = p, n
        poses = {p["token"]: p for p in tables["ego_pose"]}
        times = np.array([r["timestamp"] for r in lidar], dtype=np.int64)
        xy = np.array([poses[r["ego_pose_token"]]["translation"][:2] for r in lidar])
        yaw = np.array([2 * np.arctan2(poses[r["ego_pose_token"]]["rotation"][3], poses[r["ego_pose_token"]]["rotation"][0])
                        for r in lidar])
        self.tables["scene"].append({**scene, "name": name})
        self.tables["sample"].extend(samples)
        self.tables["sample_data"].extend(lidar)
        self.tables["ego_pose"].extend(poses[r["ego_pose_token"]] for r in lidar)
        calib = {c["token"]: c for c in tables["calibrated_sensor"]}[lidar[0]["calibrated_sensor_token"]]
        self.tables["calibrated_sensor"].append({**calib, "sensor_token": self.sensors["LIDAR_TOP"]["token"]})
        self.tables["log"].extend({**r, "location": location or r["location"]}
                                  for r in tables["log"] if r["token"] == scene["log_token"])
        if annotate:
            anns = [a for a in tables["sample_annotation"] if a["sample_token"] in sample_tokens]
            instance_tokens = {a["instance_token"] for a in anns}
            self.tables["sample_annotation"].extend(anns)
            self.tables["instance"].extend(i for i in tables["instance"] if i["token"] in instance_tokens)

        def pose_at(t_us):
            yaw_t = np.interp(t_us, times, np.unwrap(yaw))
            return np.stack([np.interp(t_us, times, xy[:, 0]), np.interp(t_us, times, xy[:, 1])], 1), yaw_t

        self._other_sensors(k, samples, pose_at, skip_lidar=True)

    def add_metadata_scene(self, name: str, k: int, t0_us: int, annotate: bool, location: str | None = None) -> None:
        """A straight 20 s drive: samples, every sensor's records, boxes along tracks; its
        log at ``location`` (default: synth-city)."""
        n_samples = int(SCENE_S * KEYFRAME_HZ)
        times = t0_us + np.arange(n_samples, dtype=np.int64) * int(1e6 / KEYFRAME_HZ)
        tokens = _tok(2, k, np.arange(n_samples))
        prev, nxt = _link(tokens)
        scene_token, log_token = _tok(3, k, 0)[0], _tok(4, k, 0)[0]
        samples = [{"token": t, "timestamp": int(ts), "prev": p, "next": n, "scene_token": scene_token}
                   for t, ts, p, n in zip(tokens, times, prev, nxt, strict=True)]
        self.tables["sample"].extend(samples)
        self.tables["scene"].append({"token": scene_token, "log_token": log_token, "nbr_samples": n_samples,
                                     "first_sample_token": tokens[0], "last_sample_token": tokens[-1], "name": name,
                                     "description": "metadata only (allogrid.data.synth.full_size)"})
        self.tables["log"].append({"token": log_token, "logfile": name, "vehicle": "synth-ego",
                                   "date_captured": "2018-08-01", "location": location or "synth-city"})
        offset = 100.0 * k  # drives of different scenes do not overlap

        def pose_at(t_us):
            s = EGO_SPEED_MPS * (np.asarray(t_us) - t0_us) / 1e6
            return np.stack([offset + s, np.full_like(s, offset)], 1), np.zeros_like(s)

        self._other_sensors(k, samples, pose_at, skip_lidar=False)
        if annotate:
            self._boxes(k, samples, pose_at)

    def _other_sensors(self, k: int, samples: list[dict], pose_at, skip_lidar: bool) -> None:
        t_first, t_last = samples[0]["timestamp"], samples[-1]["timestamp"]
        key_times = np.array([s["timestamp"] for s in samples])
        for c, channel in enumerate(RATES_HZ):
            if skip_lidar and channel == "LIDAR_TOP":
                continue
            rate = RATES_HZ[channel]
            times = t_first + np.round(np.arange(0, (t_last - t_first) / 1e6 + 0.5 / rate, 1 / rate) * 1e6).astype(np.int64)
            # each keyframe's record of this sensor: the one nearest it in time
            nearest = np.abs(times[:, None] - key_times[None, :])
            key_of = np.argmin(nearest, axis=1)
            is_key = np.zeros(len(times), bool)
            is_key[np.argmin(nearest, axis=0)] = True
            # a sweep belongs to the next keyframe at or after it (the devkit's convention)
            sample_of = np.clip(np.searchsorted(key_times, times), 0, len(samples) - 1)
            sample_of = np.where(is_key, key_of, sample_of)
            if channel == "LIDAR_TOP" and self.sweep_drop_rate:
                keep = self._kept(k, is_key)
                times, is_key, sample_of = times[keep], is_key[keep], sample_of[keep]
            sd_tokens = _tok(10 + c, k, np.arange(len(times)))
            pose_tokens = _tok(40 + c, k, np.arange(len(times)))
            calib_token = _tok(70 + c, k, 0)[0]
            self.tables["calibrated_sensor"].append({
                "token": calib_token, "sensor_token": self.sensors[channel]["token"],
                "translation": [0.94, 0.0, 1.84] if channel == "LIDAR_TOP" else [1.5, 0.0, 1.5],
                "rotation": [1.0, 0.0, 0.0, 0.0], "camera_intrinsic": []})
            xy, yaw = pose_at(times)
            prev, nxt = _link(sd_tokens)
            ext = "pcd.bin" if channel.startswith(("LIDAR", "RADAR")) else "jpg"
            fileformat, height, width = ("pcd", 0, 0) if ext == "pcd.bin" else ("jpg", 900, 1600)
            stamps, keys = times.tolist(), is_key.tolist()
            sample_tokens = [samples[i]["token"] for i in sample_of.tolist()]
            self.tables["sample_data"].extend({
                "token": tok, "sample_token": st, "ego_pose_token": pose, "calibrated_sensor_token": calib_token,
                "timestamp": t, "fileformat": fileformat, "is_key_frame": key, "height": height, "width": width,
                "filename": f"{'samples' if key else 'sweeps'}/{channel}/{k:05d}__{channel}__{t}.{ext}",
                "prev": p, "next": n,
            } for tok, st, pose, t, key, p, n in zip(sd_tokens, sample_tokens, pose_tokens, stamps, keys, prev, nxt,
                                                      strict=True))
            self.tables["ego_pose"].extend({
                "token": pose, "timestamp": t, "rotation": [c, 0.0, 0.0, sn], "translation": [x, y, 0.0],
            } for pose, t, c, sn, x, y in zip(pose_tokens, stamps, np.cos(yaw / 2).tolist(), np.sin(yaw / 2).tolist(),
                                              xy[:, 0].tolist(), xy[:, 1].tolist(), strict=True))

    def _kept(self, k: int, is_key: np.ndarray) -> np.ndarray:
        """Which of scene ``k``'s sweeps stay: every keyframe, the rest but ``sweep_drop_rate``."""
        rng = np.random.default_rng([k, 1])
        return is_key | (rng.random(len(is_key)) >= self.sweep_drop_rate)

    def _boxes(self, k: int, samples: list[dict], pose_at) -> None:
        n_tracks = BOXES_PER_SAMPLE * len(samples) // SAMPLES_PER_TRACK
        rng = np.random.default_rng(k)
        start = rng.integers(0, len(samples) - SAMPLES_PER_TRACK + 1, n_tracks)
        ego_xy, _ = pose_at(np.array([s["timestamp"] for s in samples]))
        ann_tokens = np.array(_tok(100, k, np.arange(n_tracks * SAMPLES_PER_TRACK))).reshape(n_tracks, SAMPLES_PER_TRACK)
        inst_tokens = _tok(101, k, np.arange(n_tracks))
        along = rng.uniform(-40, 40, n_tracks)
        side = rng.uniform(-15, 15, n_tracks)
        speed = rng.uniform(0, 8, n_tracks)
        for j in range(n_tracks):  # one record per track, ~18 annotations each
            tokens = list(ann_tokens[j])
            prev, nxt = _link(tokens)
            self.tables["instance"].append({
                "token": inst_tokens[j], "category_token": self.category[j % len(self.category)],
                "nbr_annotations": SAMPLES_PER_TRACK, "first_annotation_token": tokens[0],
                "last_annotation_token": tokens[-1]})
            for m in range(SAMPLES_PER_TRACK):
                s = start[j] + m
                x = float(ego_xy[s, 0] + along[j] + speed[j] * m / KEYFRAME_HZ)
                self.tables["sample_annotation"].append({
                    "token": tokens[m], "sample_token": samples[s]["token"], "instance_token": inst_tokens[j],
                    "visibility_token": "4", "attribute_tokens": [], "translation": [x, float(ego_xy[s, 1] + side[j]), 1.0],
                    "size": [1.9, 4.5, 1.6], "rotation": [1.0, 0.0, 0.0, 0.0], "prev": prev[m], "next": nxt[m],
                    "num_lidar_pts": 10, "num_radar_pts": 0})


def _chain(samples: list[dict], first: str) -> list[dict]:
    by_token = {s["token"]: s for s in samples}
    out = [by_token[first]]
    while out[-1]["next"]:
        out.append(by_token[out[-1]["next"]])
    return out


def write_version(synth_root: str | Path, synth_version: str, out_root: str | Path, version: str,
                  real_scenes: int = 2, scenes: int | None = None, copy_from: int = 0,
                  locations: Sequence[str] | None = None, sweep_drop_rate: float = 0.0) -> Path:
    """Write ``out_root/version`` at the size of nuScenes' ``version``; returns its folder.

    The first ``real_scenes`` scenes are copies of the synthetic dataroot's (lidar files
    linked); the rest are metadata alone, their LIDAR_TOP records naming files that exist
    (symbolic links to one empty file, so that a check that every file is present passes)
    but hold no points. The copies are of the synthetic scenes from the ``copy_from``-th in
    its scene table on. ``scenes`` caps the count (tests); default: the whole version.
    ``locations``: the ``log.location`` of the k-th scene is ``locations[k % len(locations)]``
    (a split by location, tested); default: the synthetic dataroot's (synth-city).
    ``sweep_drop_rate``: the share of non-keyframe LIDAR_TOP sweeps left out (module docstring)."""
    import orjson

    synth_root, out_root = Path(synth_root), Path(out_root)
    src = {t: orjson.loads((synth_root / synth_version / f"{t}.json").read_bytes()) for t in TABLES}
    names = official_names(version)[:scenes]
    annotate = version != "v1.0-test"
    writer = _Writer(src, sweep_drop_rate)
    base_t0 = 1_533_000_000_000_000
    copied = src["scene"][copy_from:copy_from + real_scenes]
    for k, name in enumerate(names):
        location = locations[k % len(locations)] if locations else None
        if k < len(copied):
            writer.add_copied_scene(src, copied[k], name, k, annotate, location)
        else:
            writer.add_metadata_scene(name, k, base_t0 + k * 10**9, annotate, location)
    tables = writer.tables
    tables["map"] = [{**src["map"][0], "log_tokens": [r["token"] for r in tables["log"]]}]
    folder = out_root / version
    folder.mkdir(parents=True, exist_ok=True)
    for table in TABLES:
        (folder / f"{table}.json").write_bytes(orjson.dumps(tables[table]))
    shutil.copy2(synth_root / src["map"][0]["filename"], _parent(out_root / src["map"][0]["filename"]))
    _link_lidar(synth_root, out_root, tables["sample_data"])
    log.info("%s: %d scenes, %d sample_data, %d annotations", folder, len(names), len(tables["sample_data"]),
             len(tables["sample_annotation"]))
    return folder


def _parent(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def _link_lidar(synth_root: Path, out_root: Path, sample_data: list[dict]) -> None:
    """The copied scenes' sweeps as hard links; every other LIDAR_TOP file a symbolic link
    to one empty file."""
    empty = _parent(out_root / EMPTY_SWEEP)
    empty.write_bytes(b"")
    for folder in ("samples", "sweeps"):
        (out_root / folder / "LIDAR_TOP").mkdir(parents=True, exist_ok=True)
    for record in sample_data:
        name = record["filename"]
        if "/LIDAR_TOP/" not in name:
            continue
        target, source = out_root / name, synth_root / name
        if target.exists() or target.is_symlink():
            continue
        if source.is_file():
            os.link(source, target)
        else:
            target.symlink_to(os.path.relpath(empty, target.parent))
