"""A spinning lidar like nuScenes' LIDAR_TOP (Velodyne HDL-32E: 32 beams from +10 to -30
degrees, 360 degrees, 20 Hz), cast in two steps, both vectorised:

1. in 2-D, every azimuth against every obstacle edge facing the sensor, keeping the K
   nearest crossings per azimuth (walls, vehicles and buildings are vertical prisms);
2. per beam, the first of those crossings whose height the beam passes below, else the
   flat ground where the beam meets z = 0.

So a near object hides what is behind it, and low objects (parked cars, yard walls) hide
the ground and lower parts behind them but not the upper part of a building beyond.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from allogrid.data.synth.world import AGENT, BUILDING, ISLAND, PARKED, POLE, WALL

K_NEAREST = 4  # crossings kept per azimuth: enough for pole, car, wall, building in a row
MIN_RANGE_M = 1.0  # the sensor's blind radius (the ego's own roof)
GROUND_INTENSITY = 6.0
KIND_INTENSITY = np.zeros(6)
KIND_INTENSITY[[BUILDING, WALL, POLE, PARKED, ISLAND, AGENT]] = [35.0, 25.0, 60.0, 80.0, 15.0, 70.0]


@dataclass(frozen=True)
class LidarModel:
    elevation_rad: np.ndarray  # (B,) beam elevations, ring index = row
    n_azimuth: int
    max_range_m: float
    range_noise_m: float
    dropout: float

    @classmethod
    def from_params(cls, cfg: dict) -> LidarModel:
        elev = np.deg2rad(np.linspace(cfg["lidar_elevation_max_deg"], cfg["lidar_elevation_min_deg"], cfg["lidar_beams"]))
        return cls(elev, int(cfg["lidar_azimuths"]), float(cfg["lidar_max_range_m"]),
                   float(cfg["lidar_range_noise_m"]), float(cfg["lidar_dropout"]))


def _cull(origin: np.ndarray, a: np.ndarray, b: np.ndarray, reach: float) -> np.ndarray:
    """Edges within ``reach`` of the sensor whose outer side faces it (polygons are CCW, so
    the outward normal is the edge direction turned right)."""
    e = b - a
    w = origin - a
    facing = (e[:, 1] * w[:, 0] - e[:, 0] * w[:, 1]) > 0
    t = np.clip((w * e).sum(1) / np.maximum((e * e).sum(1), 1e-12), 0.0, 1.0)
    near = np.linalg.norm(w - t[:, None] * e, axis=1) < reach
    return np.nonzero(facing & near)[0]


def cast(model: LidarModel, origin_xy: np.ndarray, sensor_z_m: float, azimuth0_rad: float,
         seg_a: np.ndarray, seg_b: np.ndarray, seg_height: np.ndarray, seg_kind: np.ndarray,
         rng: np.random.Generator, seg_obj: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One sweep: (N, 5) float32 x, y, z, intensity, ring in the sensor frame, whose x axis
    points at global heading ``azimuth0_rad`` (z up, origin at the sensor); and per point
    the ``seg_obj`` label of the edge it hit (-1 for the ground)."""
    if seg_obj is None:
        seg_obj = np.full(len(seg_a), -1)
    keep = _cull(origin_xy, seg_a, seg_b, model.max_range_m)
    a, b, height, kind, obj = seg_a[keep], seg_b[keep], seg_height[keep], seg_kind[keep], seg_obj[keep]
    alpha = np.arange(model.n_azimuth) * (2 * np.pi / model.n_azimuth)  # sensor-frame azimuth
    theta = azimuth0_rad + alpha
    d = np.stack([np.cos(theta), np.sin(theta)], axis=1)  # (A, 2)
    e = b - a  # (S, 2)
    w = a - origin_xy
    denom = d[:, :1] * e[None, :, 1] - d[:, 1:] * e[None, :, 0]  # (A, S) cross(d, e)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0])[None, :] / denom
        u = (w[None, :, 0] * d[:, 1:] - w[None, :, 1] * d[:, :1]) / denom
    dist = np.where((denom != 0) & (t > 0) & (u >= 0) & (u <= 1), t, np.inf)  # (A, S)

    k = min(K_NEAREST, dist.shape[1])
    if k == 0:
        near_d = np.full((model.n_azimuth, 1), np.inf)
        near_h = np.zeros((model.n_azimuth, 1))
        near_kind = np.zeros((model.n_azimuth, 1), dtype=np.int64)
        near_obj = np.full((model.n_azimuth, 1), -1)
    else:
        idx = np.argpartition(dist, k - 1, axis=1)[:, :k] if dist.shape[1] > k else np.broadcast_to(np.arange(k), dist.shape).copy()
        near_d = np.take_along_axis(dist, idx, axis=1)
        order = np.argsort(near_d, axis=1)
        idx = np.take_along_axis(idx, order, axis=1)
        near_d = np.take_along_axis(near_d, order, axis=1)  # (A, K) ascending
        near_h, near_kind, near_obj = height[idx], kind[idx], obj[idx]

    tan_e = np.tan(model.elevation_rad)[:, None, None]  # (B, 1, 1)
    z_at = sensor_z_m + near_d[None] * tan_e  # (B, A, K) beam height at each crossing
    blocked = np.isfinite(near_d)[None] & (z_at <= near_h[None]) & (z_at >= 0.0)
    first = blocked.argmax(axis=2)  # (B, A)
    any_hit = blocked.any(axis=2)
    hit_d = np.where(any_hit, np.take_along_axis(np.broadcast_to(near_d, blocked.shape), first[..., None], 2)[..., 0], np.inf)
    hit_kind = np.take_along_axis(np.broadcast_to(near_kind, blocked.shape), first[..., None], 2)[..., 0]
    hit_obj = np.take_along_axis(np.broadcast_to(near_obj, blocked.shape), first[..., None], 2)[..., 0]
    elev = model.elevation_rad[:, None]
    with np.errstate(divide="ignore"):
        ground_d = np.where(elev < 0, sensor_z_m / np.tan(-elev), np.inf)  # (B, 1)
    on_ground = ground_d < hit_d
    horiz = np.minimum(hit_d, ground_d)  # (B, A)
    rng_m = horiz / np.cos(elev)
    valid = (rng_m <= model.max_range_m) & (rng_m >= MIN_RANGE_M)
    valid &= rng.random(valid.shape) >= model.dropout
    beam, az = np.nonzero(valid)
    r = rng_m[beam, az] + rng.normal(0.0, model.range_noise_m, size=len(beam))
    el = model.elevation_rad[beam]
    al = alpha[az]
    base = np.where(on_ground[beam, az], GROUND_INTENSITY, KIND_INTENSITY[hit_kind[beam, az]])
    intensity = np.clip(base * rng.uniform(0.6, 1.4, size=len(beam)), 0.0, 255.0)
    out = np.empty((len(beam), 5), dtype=np.float32)
    out[:, 0] = r * np.cos(el) * np.cos(al)
    out[:, 1] = r * np.cos(el) * np.sin(al)
    out[:, 2] = r * np.sin(el)
    out[:, 3] = intensity
    out[:, 4] = beam
    return out, np.where(on_ground[beam, az], -1, hit_obj[beam, az])
