"""A simulated scene written as nuScenes records and ``.pcd.bin`` files.

Tokens are derived from names (md5 of "scene/kind/key"), so a scene's records are the same
whichever process writes them and in whatever order. Shared records (sensor, categories,
attributes, visibility levels, the map) come from ``shared_tables``.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from allogrid.data.synth.lidar import LidarModel
from allogrid.data.synth.scene import (
    LIDAR_XYZ_EGO_M,
    LIDAR_YAW_IN_EGO_RAD,
    SPLIT_CODE,
    SceneSim,
    scene_rng,
    sweep_points,
)

KEYFRAME_EVERY = 10  # 20 Hz sweeps, 2 Hz keyframes, as nuScenes
BASE_TIMESTAMP_US = 1_600_000_000_000_000
SCENE_SPACING_US = 1_000_000_000  # scenes 1000 s apart on the clock
MAP_FILE = "maps/synth-city.png"
CATEGORIES = ("vehicle.car", "vehicle.bus.rigid", "vehicle.bicycle", "human.pedestrian.adult")
ATTRIBUTES = ("vehicle.moving", "vehicle.stopped", "vehicle.parked", "cycle.with_rider",
              "pedestrian.moving", "pedestrian.standing")
VISIBILITY = (("1", "v0-40"), ("2", "v40-60"), ("3", "v60-80"), ("4", "v80-100"))
MOVING_MPS = 0.3


def token(*parts) -> str:
    return hashlib.md5("/".join(str(p) for p in parts).encode()).hexdigest()


def yaw_quaternion(yaw: float) -> list[float]:
    return [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))]


def shared_tables(log_tokens: list[str]) -> dict[str, list[dict]]:
    return {
        "sensor": [{"token": token("sensor", "LIDAR_TOP"), "channel": "LIDAR_TOP", "modality": "lidar"}],
        "category": [{"token": token("category", c), "name": c, "description": f"synthetic {c}"} for c in CATEGORIES],
        "attribute": [{"token": token("attribute", a), "name": a, "description": f"synthetic {a}"} for a in ATTRIBUTES],
        "visibility": [{"token": t, "level": lv, "description": f"visibility {lv}"} for t, lv in VISIBILITY],
        "map": [{"token": token("map", "synth-city"), "log_tokens": log_tokens, "category": "semantic_prior",
                 "filename": MAP_FILE}],
    }


def _visibility(n_points: int) -> str:
    return "1" if n_points == 0 else "2" if n_points < 5 else "3" if n_points < 20 else "4"


def _attribute(kind: str, speed: float) -> str:
    if kind == "parked":
        return "vehicle.parked"
    if kind == "cyclist":
        return "cycle.with_rider"
    if kind == "pedestrian":
        return "pedestrian.moving" if speed > MOVING_MPS else "pedestrian.standing"
    return "vehicle.moving" if speed > MOVING_MPS else "vehicle.stopped"


def _link(records: list[dict]) -> None:
    for k, rec in enumerate(records):
        rec["prev"] = records[k - 1]["token"] if k else ""
        rec["next"] = records[k + 1]["token"] if k + 1 < len(records) else ""


def write_scene(sim: SceneSim, name: str, split: str, index: int, cfg: dict, dataroot: Path) -> dict[str, list[dict]]:
    """Write the sweeps of ``sim`` under ``dataroot`` and return its table records."""
    model = LidarModel.from_params(cfg)
    rng = scene_rng(cfg["seed"], split, index, 1)
    static = sim.world.segments()
    t0 = BASE_TIMESTAMP_US + (SPLIT_CODE[split] * 10_000 + index) * SCENE_SPACING_US
    stamps = t0 + np.round(sim.times_s * 1e6).astype(np.int64)
    scene_tok, log_tok, calib_tok = token(name, "scene"), token(name, "log"), token(name, "calib")
    key_idx = np.arange(0, sim.n_sweeps, KEYFRAME_EVERY)
    samples = [{"token": token(name, "sample", int(k)), "timestamp": int(stamps[k]), "scene_token": scene_tok} for k in key_idx]
    _link(samples)
    for folder in ("samples", "sweeps"):
        (dataroot / folder / "LIDAR_TOP").mkdir(parents=True, exist_ok=True)

    sample_data, ego_poses = [], []
    key_hits: dict[int, np.ndarray] = {}
    n_agents = len(sim.population.kind)
    for k in range(sim.n_sweeps):
        points, hit = sweep_points(sim, k, model, static, rng)
        is_key = k % KEYFRAME_EVERY == 0
        folder = "samples" if is_key else "sweeps"
        filename = f"{folder}/LIDAR_TOP/{name}__LIDAR_TOP__{int(stamps[k])}.pcd.bin"
        points.tofile(dataroot / filename)
        if is_key:
            key_hits[k] = np.bincount(hit[hit >= 0], minlength=n_agents + len(sim.world.parked))
        xy, yaw = sim.xy_m[k, 0], float(sim.yaw_rad[k, 0])
        pose_tok = token(name, "ego_pose", k)
        ego_poses.append({"token": pose_tok, "timestamp": int(stamps[k]), "rotation": yaw_quaternion(yaw),
                          "translation": [float(xy[0]), float(xy[1]), 0.0]})
        sample_data.append({
            "token": token(name, "sample_data", k), "sample_token": samples[k // KEYFRAME_EVERY]["token"],
            "ego_pose_token": pose_tok, "calibrated_sensor_token": calib_tok, "timestamp": int(stamps[k]),
            "fileformat": "pcd", "is_key_frame": bool(is_key), "height": 0, "width": 0, "filename": filename,
        })
    _link(sample_data)

    instances, annotations = _annotations(sim, name, samples, key_idx, key_hits, cfg)
    return {
        "scene": [{"token": scene_tok, "log_token": log_tok, "nbr_samples": len(samples),
                   "first_sample_token": samples[0]["token"], "last_sample_token": samples[-1]["token"],
                   "name": name, "description": f"synthetic urban scene, split {split}, seed {cfg['seed']}"}],
        "log": [{"token": log_tok, "logfile": name, "vehicle": "synth-ego", "date_captured": "2020-09-13",
                 "location": "synth-city"}],
        "calibrated_sensor": [{"token": calib_tok, "sensor_token": token("sensor", "LIDAR_TOP"),
                               "translation": [float(v) for v in LIDAR_XYZ_EGO_M],
                               "rotation": yaw_quaternion(LIDAR_YAW_IN_EGO_RAD), "camera_intrinsic": []}],
        "sample": samples, "sample_data": sample_data, "ego_pose": ego_poses,
        "instance": instances, "sample_annotation": annotations,
    }


def _annotations(sim: SceneSim, name: str, samples: list[dict], key_idx: np.ndarray,
                 key_hits: dict[int, np.ndarray], cfg: dict) -> tuple[list[dict], list[dict]]:
    """Boxes of every object that comes within ``annotation_range_m`` of the ego at some
    keyframe (moving agents and parked vehicles), annotated at every keyframe."""
    pop, world = sim.population, sim.world
    parked = world.parked  # (P, 6)
    # (K, N + P, ...) box states at the keyframes; parked vehicles never move
    xy = np.concatenate([sim.xy_m[key_idx], np.broadcast_to(parked[None, :, :2], (len(key_idx), len(parked), 2))], axis=1)
    yaw = np.concatenate([sim.yaw_rad[key_idx], np.broadcast_to(parked[None, :, 2], (len(key_idx), len(parked)))], axis=1)
    speed = np.concatenate([sim.speed_mps[key_idx], np.zeros((len(key_idx), len(parked)))], axis=1)
    length = np.concatenate([pop.agents.length, parked[:, 3]])
    width = np.concatenate([pop.agents.width, parked[:, 4]])
    height = np.concatenate([pop.agents.height, parked[:, 5]])
    kinds = list(pop.kind) + ["parked"] * len(parked)
    cats = list(pop.category) + ["vehicle.car"] * len(parked)
    dist = np.linalg.norm(xy - sim.xy_m[key_idx, :1], axis=2)  # (K, N + P)
    wanted = np.nonzero((dist < cfg["annotation_range_m"]).any(axis=0))[0]
    wanted = wanted[wanted > 0]  # the ego is not annotated, as in nuScenes
    instances, annotations = [], []
    for obj in wanted:
        inst_tok = token(name, "instance", int(obj))
        anns = []
        for kk, k in enumerate(key_idx):
            pts = int(key_hits[int(k)][obj])
            anns.append({
                "token": token(name, "ann", int(obj), int(k)), "sample_token": samples[kk]["token"],
                "instance_token": inst_tok, "visibility_token": _visibility(pts),
                "attribute_tokens": [token("attribute", _attribute(kinds[obj], speed[kk, obj]))],
                "translation": [float(xy[kk, obj, 0]), float(xy[kk, obj, 1]), float(height[obj] / 2)],
                "size": [float(width[obj]), float(length[obj]), float(height[obj])],
                "rotation": yaw_quaternion(float(yaw[kk, obj])), "num_lidar_pts": pts, "num_radar_pts": 0,
            })
        _link(anns)
        annotations.extend(anns)
        instances.append({"token": inst_tok, "category_token": token("category", cats[obj]),
                          "nbr_annotations": len(anns), "first_annotation_token": anns[0]["token"],
                          "last_annotation_token": anns[-1]["token"]})
    return instances, annotations

