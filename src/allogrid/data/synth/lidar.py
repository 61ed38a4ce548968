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
from functools import cached_property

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

    @cached_property
    def unit_rays(self) -> np.ndarray:
        """(B, A, 3) float32 unit vectors of every firing in the sensor frame."""
        el = self.elevation_rad[:, None]
        al = np.arange(self.n_azimuth)[None, :] * (2 * np.pi / self.n_azimuth)
        return np.stack(np.broadcast_arrays(np.cos(el) * np.cos(al), np.cos(el) * np.sin(al), np.sin(el)), axis=-1).astype(np.float32)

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


def _nearest_crossings(n_az: int, origin: np.ndarray, azimuth0: float, a: np.ndarray, b: np.ndarray,
                       height: np.ndarray, kind: np.ndarray, obj: np.ndarray) -> tuple[np.ndarray, ...]:
    """Per azimuth, the K_NEAREST edge crossings in increasing distance: distance (A, K)
    (inf: none), and the edge's height, kind and object label.

    Each edge is only tested against the rays inside the angle it spans as seen from the
    sensor, so the work grows with the rays that can hit it, not with rays x edges.
    """
    step = 2 * np.pi / n_az
    wa, wb = a - origin, b - origin
    phi_a = np.arctan2(wa[:, 1], wa[:, 0])
    span = np.angle(np.exp(1j * (np.arctan2(wb[:, 1], wb[:, 0]) - phi_a)))  # signed, |span| < pi
    start = (np.where(span < 0, phi_a + span, phi_a) - azimuth0) / step  # in ray units
    first = np.ceil(start).astype(np.int64)
    count = np.maximum(np.floor(start + np.abs(span) / step).astype(np.int64) - first + 1, 0)
    seg = np.repeat(np.arange(len(a)), count)  # (P,) one entry per (edge, ray) pair
    ray = (np.repeat(first, count) + np.arange(len(seg)) - np.repeat(np.cumsum(count) - count, count)) % n_az

    theta = azimuth0 + ray * step
    dx, dy = np.cos(theta), np.sin(theta)
    e = b[seg] - a[seg]
    w = wa[seg]
    denom = dx * e[:, 1] - dy * e[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / denom
        u = (w[:, 0] * dy - w[:, 1] * dx) / denom
    # u is tested with a little slack: the span's ends are the edge's own ends
    ok = (denom != 0) & (t > 0) & (u >= -1e-9) & (u <= 1 + 1e-9)
    seg, ray, t = seg[ok], ray[ok], t[ok]

    order = np.lexsort((t, ray))
    seg, ray, t = seg[order], ray[order], t[order]
    group_start = np.searchsorted(ray, ray, side="left")
    rank = np.arange(len(ray)) - group_start
    keep = rank < K_NEAREST
    near_d = np.full((n_az, K_NEAREST), np.inf)
    near_h = np.zeros((n_az, K_NEAREST))
    near_kind = np.zeros((n_az, K_NEAREST), dtype=np.int64)
    near_obj = np.full((n_az, K_NEAREST), -1, dtype=np.int64)
    r, k, sg = ray[keep], rank[keep], seg[keep]
    near_d[r, k], near_h[r, k], near_kind[r, k], near_obj[r, k] = t[keep], height[sg], kind[sg], obj[sg]
    return near_d, near_h, near_kind, near_obj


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
    near_d, near_h, near_kind, near_obj = _nearest_crossings(
        model.n_azimuth, origin_xy, azimuth0_rad, a, b, height, kind, obj)

    # nearest first, so going from the K-th crossing back to the first leaves the first
    # crossing each beam passes below (a loop over the K ranks, not over rays)
    tan_e = np.tan(model.elevation_rad)[:, None]  # (B, 1)
    shape = (len(tan_e), model.n_azimuth)
    hit_d = np.full(shape, np.inf)
    hit_kind = np.zeros(shape, dtype=np.int64)
    hit_obj = np.full(shape, -1, dtype=np.int64)
    for k in reversed(range(near_d.shape[1])):
        z_at = sensor_z_m + near_d[None, :, k] * tan_e  # (B, A) beam height at the crossing
        blocked = (z_at <= near_h[None, :, k]) & (z_at >= 0.0)  # False where near_d is inf
        hit_d = np.where(blocked, near_d[None, :, k], hit_d)
        hit_kind = np.where(blocked, near_kind[None, :, k], hit_kind)
        hit_obj = np.where(blocked, near_obj[None, :, k], hit_obj)
    elev = model.elevation_rad[:, None]
    with np.errstate(divide="ignore"):
        ground_d = np.where(elev < 0, sensor_z_m / np.tan(-elev), np.inf)  # (B, 1)
    on_ground = ground_d < hit_d
    horiz = np.minimum(hit_d, ground_d)  # (B, A)
    rng_m = horiz / np.cos(elev)
    valid = (rng_m <= model.max_range_m) & (rng_m >= MIN_RANGE_M)
    valid &= rng.random(valid.shape, dtype=np.float32) >= model.dropout
    flat = np.flatnonzero(valid)  # index into (B, A): beam * A + azimuth
    r = rng_m.ravel()[flat] + model.range_noise_m * rng.standard_normal(len(flat), dtype=np.float32)
    ground = on_ground.ravel()[flat]
    base = np.where(ground, GROUND_INTENSITY, KIND_INTENSITY[hit_kind.ravel()[flat]])
    out = np.empty((len(flat), 5), dtype=np.float32)
    out[:, :3] = r[:, None] * model.unit_rays.reshape(-1, 3)[flat]
    out[:, 3] = np.clip(base * (0.6 + 0.8 * rng.random(len(flat), dtype=np.float32)), 0.0, 255.0)
    out[:, 4] = flat // model.n_azimuth
    return out, np.where(ground, -1, hit_obj.ravel()[flat])
