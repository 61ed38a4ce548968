"""A gap in a written scene's sweep chain, for tests of what the stages do with one.

nuScenes' LIDAR_TOP chain is a sweep every 50 ms, but not always: a sweep can be missing,
or the recording can pause. ``shift_after`` makes the second kind in a dataroot already
written (a copy of the synthetic one): every sweep of one scene after a given time, its
ego pose and its sample, is moved ``gap_s`` later, so the chain jumps there while every
table still fits together. The lidar files keep their names (records name their files).
"""

from __future__ import annotations

from pathlib import Path

import orjson

from allogrid.atomic import write_text_atomic
from allogrid.errors import AllogridError


def _load(folder: Path, table: str) -> list[dict]:
    return orjson.loads((folder / f"{table}.json").read_bytes())


def shift_after(version_dir: str | Path, scene_name: str, after_s: float, gap_s: float) -> int:
    """Move the records of ``scene_name`` later than ``after_s`` past its first sweep by
    ``gap_s`` seconds; returns the number of sweeps moved."""
    folder = Path(version_dir)
    scenes = [s for s in _load(folder, "scene") if s["name"] == scene_name]
    if not scenes:
        raise AllogridError(f"{folder / 'scene.json'} holds no scene {scene_name!r}")
    samples, sample_data, poses = _load(folder, "sample"), _load(folder, "sample_data"), _load(folder, "ego_pose")
    own_samples = {s["token"] for s in samples if s["scene_token"] == scenes[0]["token"]}
    sweeps = [r for r in sample_data if r["sample_token"] in own_samples]
    start_us = min(r["timestamp"] for r in sweeps)
    cut_us, shift_us = start_us + round(after_s * 1e6), round(gap_s * 1e6)
    moved = [r for r in sweeps if r["timestamp"] > cut_us]
    if not moved or len(moved) == len(sweeps):
        raise AllogridError(f"scene {scene_name!r}: no sweep on both sides of {after_s} s (expected a time inside it)")
    moved_poses = {r["ego_pose_token"] for r in moved}
    for record in [*moved, *(p for p in poses if p["token"] in moved_poses),
                   *(s for s in samples if s["token"] in own_samples and s["timestamp"] > cut_us)]:
        record["timestamp"] += shift_us
    for table, records in (("sample", samples), ("sample_data", sample_data), ("ego_pose", poses)):
        write_text_atomic(folder / f"{table}.json", orjson.dumps(records).decode())
    return len(moved)
