"""A small ray-cast world for the filter's tests and benchmark: ground (flat, sloped, or
rolling: a slope plus waves whose local gradient changes along and across the road),
box obstacles (walls, parked cars, moving cars) and a spinning 32-ring lidar.

It exists so that the filter can be exercised, and measured, without a dataroot; the
scored figures come from the synthetic nuScenes scenes (``allogrid synth``), not from here.
The lidar mimics nuScenes' LIDAR_TOP (32 rings from -30 to +10 degrees, about 1,100
azimuth steps, 1.84 m above the ground), and frames have the fields of
``allogrid.data.reader.Frame`` that the filter reads.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Box:
    centre_xy_m: tuple[float, float]
    length_m: float
    width_m: float
    yaw_rad: float = 0.0
    height_m: float = 1.6
    velocity_mps: tuple[float, float] = (0.0, 0.0)

    def at(self, t_s: float) -> Box:
        cx = self.centre_xy_m[0] + self.velocity_mps[0] * t_s
        cy = self.centre_xy_m[1] + self.velocity_mps[1] * t_s
        return Box((cx, cy), self.length_m, self.width_m, self.yaw_rad, self.height_m, self.velocity_mps)


@dataclass
class ToyFrame:
    timestamp_us: int
    points_ego: np.ndarray  # (N, 4) float32
    sensor_xyz_ego_m: np.ndarray  # (3,)
    ego_xy_m: np.ndarray  # (2,)
    ego_yaw_rad: float
    boxes: list[Box] = field(default_factory=list)


@dataclass
class ToyWorld:
    static: list[Box]
    moving: list[Box]
    ground_slope_xy: tuple[float, float] = (0.0, 0.0)  # dz/dx, dz/dy of the ground plane
    # rolling ground on top of the plane: amplitude [m] and wavelength [m] of
    # A sin(2 pi x / L) cos(2 pi y / L); 0 keeps the plane
    ground_waves: tuple[float, float] = (0.0, 20.0)
    rings_deg: np.ndarray = field(default_factory=lambda: np.linspace(-30.0, 10.0, 32))
    azimuth_steps: int = 1080
    sensor_xyz_ego_m: tuple[float, float, float] = (0.94, 0.0, 1.84)
    max_range_m: float = 70.0

    def ground_z(self, x, y):
        x, y = np.asarray(x), np.asarray(y)
        z = self.ground_slope_xy[0] * x + self.ground_slope_xy[1] * y
        amp, wave = self.ground_waves
        if amp:
            z = z + amp * np.sin(2 * np.pi * x / wave) * np.cos(2 * np.pi * y / wave)
        return z

    def _ground_hit(self, origin: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Range along each ray ``d`` (M, 3) to its first crossing of the ground (inf if none)."""
        a, b = self.ground_slope_xy
        if not self.ground_waves[0]:  # a plane: closed form
            denom = d[:, 2] - a * d[:, 0] - b * d[:, 1]
            with np.errstate(divide="ignore", invalid="ignore"):
                t_hit = (a * origin[0] + b * origin[1] - origin[2]) / denom
            return np.where(t_hit > 0, t_hit, np.inf)

        t_hit = np.full(len(d), np.inf)
        steps = np.arange(0.0, self.max_range_m + 0.25, 0.25)
        for start in range(0, len(d), 4096):  # chunks of rays keep the (rays, steps) arrays small
            t_hit[start:start + 4096] = self._march(origin, d[start:start + 4096], steps)
        return t_hit

    def _march(self, origin: np.ndarray, d: np.ndarray, steps: np.ndarray) -> np.ndarray:
        def above(t):  # ray height above the ground at ranges t: (K,) shared or (M, 1) per ray
            tb = t[None, None, :] if t.ndim == 1 else t[:, None, :]
            p = origin[None, :, None] + d[:, :, None] * tb
            return p[:, 2] - self.ground_z(p[:, 0], p[:, 1])

        # the first step that ends below ground, then bisection inside it
        below = above(steps) < 0
        first = below.argmax(1)
        hit = below.any(1) & (first > 0)
        lo = steps[np.maximum(first - 1, 0)][:, None]
        hi = steps[first][:, None]
        for _ in range(12):  # 0.25 m / 2^12: well under a millimetre
            mid = 0.5 * (lo + hi)
            under = above(mid) < 0
            hi = np.where(under, mid, hi)
            lo = np.where(under, lo, mid)
        return np.where(hit, hi[:, 0], np.inf)

    def scan(self, ego_xy_m, ego_yaw_rad: float, t_s: float) -> np.ndarray:
        """Lidar returns at time ``t_s`` in the ego frame, (N, 4) float32."""
        c, s = np.cos(ego_yaw_rad), np.sin(ego_yaw_rad)
        sx, sy, sz = self.sensor_xyz_ego_m
        ez = float(self.ground_z(ego_xy_m[0], ego_xy_m[1]))
        origin = np.array([ego_xy_m[0] + c * sx - s * sy, ego_xy_m[1] + s * sx + c * sy, ez + sz])
        az = np.arange(self.azimuth_steps) * (2 * np.pi / self.azimuth_steps) + ego_yaw_rad
        el = np.deg2rad(self.rings_deg)
        az, el = np.meshgrid(az, el)
        d = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1).reshape(-1, 3)
        t_hit = self._ground_hit(origin, d)
        for box in self.static + [m.at(t_s) for m in self.moving]:
            t_hit = np.minimum(t_hit, self._box_hit(box, origin, d))
        keep = t_hit < self.max_range_m
        xyz = origin + d[keep] * t_hit[keep, None]
        rel = xyz[:, :2] - np.asarray(ego_xy_m)
        x_e = c * rel[:, 0] + s * rel[:, 1]
        y_e = -s * rel[:, 0] + c * rel[:, 1]
        z_e = xyz[:, 2] - ez
        return np.stack([x_e, y_e, z_e, np.full_like(x_e, 10.0)], 1).astype(np.float32)

    def _box_hit(self, box: Box, origin: np.ndarray, d: np.ndarray) -> np.ndarray:
        c, s = np.cos(box.yaw_rad), np.sin(box.yaw_rad)
        rx, ry = origin[0] - box.centre_xy_m[0], origin[1] - box.centre_xy_m[1]
        o = np.array([c * rx + s * ry, -s * rx + c * ry,
                      origin[2] - float(self.ground_z(*box.centre_xy_m))])
        dl = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]], 1)
        lo = np.array([-box.length_m / 2, -box.width_m / 2, -1.0])
        hi = np.array([box.length_m / 2, box.width_m / 2, box.height_m])
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (lo - o) / dl
            t2 = (hi - o) / dl
        t_near = np.nanmax(np.minimum(t1, t2), axis=1)
        t_far = np.nanmin(np.maximum(t1, t2), axis=1)
        hit = (t_far >= t_near) & (t_far > 0)
        return np.where(hit, np.maximum(t_near, 0.0), np.inf)

    def frames(self, ego_start_xy_m, ego_velocity_mps, ego_yaw_rad: float, n_frames: int, dt_s: float = 0.1):
        for k in range(n_frames):
            t = k * dt_s
            ego = np.asarray(ego_start_xy_m, dtype=np.float64) + np.asarray(ego_velocity_mps) * t
            yield ToyFrame(int(round(t * 1e6)), self.scan(ego, ego_yaw_rad, t),
                           np.asarray(self.sensor_xyz_ego_m, dtype=np.float64), ego, float(ego_yaw_rad),
                           [m.at(t) for m in self.moving])


def crossing_scene(slope: tuple[float, float] = (0.0, 0.0), waves: tuple[float, float] = (0.0, 20.0)) -> ToyWorld:
    """A street: walls on both sides, a parked car, and a car crossing ahead, right to left."""
    walls = [Box((20.0, 12.0), 40.0, 0.6, height_m=3.0),
             Box((20.0, -12.0), 40.0, 0.6, height_m=3.0),
             Box((30.0, -5.0), 6.0, 0.6, height_m=2.5),  # a wall a car can hide behind
             Box((12.0, 8.0), 4.5, 1.8)]  # parked car
    movers = [Box((25.0, -9.0), 4.5, 1.9, yaw_rad=np.pi / 2, velocity_mps=(0.0, 6.0))]
    return ToyWorld(walls, movers, ground_slope_xy=slope, ground_waves=waves)


def truth_boxes(boxes: list[Box]):
    """The moving boxes of a toy frame as ``accuracy.TruthBoxes``."""
    from allogrid.grids.accuracy import TruthBoxes

    k = len(boxes)
    return TruthBoxes(
        center_xy_m=np.array([b.centre_xy_m for b in boxes], dtype=np.float64).reshape(k, 2),
        size_lw_m=np.array([(b.length_m, b.width_m) for b in boxes], dtype=np.float64).reshape(k, 2),
        yaw_rad=np.array([b.yaw_rad for b in boxes], dtype=np.float64),
        velocity_xy_mps=np.array([b.velocity_mps for b in boxes], dtype=np.float64).reshape(k, 2),
        instance_token=[f"mover-{i}" for i in range(k)],
    )


def static_lookup(world: ToyWorld):
    """A function telling whether global points (..., 2) lie inside a static box."""
    def lookup(xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=np.float64)
        out = np.zeros(xy.shape[:-1], dtype=bool)
        for b in world.static:
            c, s = np.cos(b.yaw_rad), np.sin(b.yaw_rad)
            rx, ry = xy[..., 0] - b.centre_xy_m[0], xy[..., 1] - b.centre_xy_m[1]
            out |= (np.abs(c * rx + s * ry) <= b.length_m / 2) & (np.abs(-s * rx + c * ry) <= b.width_m / 2)
        return out
    return lookup


def street_scene(seed: int = 0) -> ToyWorld:
    """A longer street with traffic both ways, a crossing car, pedestrians and an occluder."""
    rng = np.random.default_rng(seed)
    static = [Box((40.0, 10.0), 100.0, 0.6, height_m=3.0), Box((40.0, -10.0), 100.0, 0.6, height_m=3.0),
              Box((30.0, 6.5), 4.5, 1.8), Box((55.0, -6.5), 4.5, 1.8), Box((22.0, -3.5), 3.0, 0.5, height_m=2.0)]
    for x in rng.uniform(5, 90, 6):
        static.append(Box((float(x), float(rng.choice([-8.5, 8.5]))), 0.4, 0.4, height_m=3.0))
    movers = [Box((60.0, 2.0), 4.5, 1.9, yaw_rad=np.pi, velocity_mps=(-7.0, 0.0)),
              Box((10.0, -2.0), 4.5, 1.9, velocity_mps=(5.0, 0.0)),
              Box((35.0, -8.0), 4.5, 1.9, yaw_rad=np.pi / 2, velocity_mps=(0.0, 4.0)),
              Box((15.0, 8.0), 0.6, 0.6, velocity_mps=(1.4, 0.0)),
              Box((45.0, -7.5), 0.6, 0.6, yaw_rad=np.pi, velocity_mps=(-1.3, 0.0))]
    return ToyWorld(static, movers)
