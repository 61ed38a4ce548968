"""A car that drives behind a parked truck stays in the filter's dynamic channel.

The scene is made with the synthetic generator's own pieces (``allogrid.data.synth``: its
box outlines, its 32-beam lidar model and ray caster, its kinds of object), scripted
rather than drawn from a seed, so that the occlusion is certain: the ego stands still,
a truck 8 m long and 3.2 m high (above the lidar) is parked 8 m to its left, and a car
drives past behind it at 8 m/s. From the ego the truck hides the car entirely while its
centre is between about x = 15 and 29 m, i.e. for 1.8 s. One second into that, the
filter must still hold the car as dynamic mass where it truly is.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from allogrid.data.synth.lidar import LidarModel, cast
from allogrid.data.synth.scene import LIDAR_XYZ_EGO_M
from allogrid.data.synth.world import AGENT, PARKED, box_corners
from allogrid.grids.config import default_grids_config
from allogrid.grids.dogm import DynamicGridFilter
from allogrid.params import load

PARAMS = Path(__file__).resolve().parents[1] / "params.yaml"
DT_S = 0.1
TRUCK = (14.0, 8.0, 8.0, 2.5, 3.2)  # centre x, y, length, width, height
CAR_Y_M, CAR_X0_M, CAR_SPEED_MPS, CAR_SIZE = 12.0, -10.0, 8.0, (4.5, 1.9, 1.5)
# the car's cells as the scorer counts them (``allogrid.grids.accuracy``): its box grown
# by one cell (0.5 m) on every side
HALF_BOX = (CAR_SIZE[0] / 2 + 0.5, CAR_SIZE[1] / 2 + 0.5)


def _edges(boxes, kinds):
    """Outline edges of boxes (x, y, length, width, height) along x, as ``cast`` takes them."""
    b = np.asarray(boxes, dtype=np.float64)
    corners = box_corners(b[:, :2], np.zeros(len(b)), b[:, 2], b[:, 3])  # (M, 4, 2)
    a = corners.reshape(-1, 2)
    e = np.roll(corners, -1, axis=1).reshape(-1, 2)
    return a, e, np.repeat(b[:, 4], 4), np.repeat(np.asarray(kinds), 4), np.repeat(np.arange(len(b)), 4)


def _car_x(t_s: float) -> float:
    return CAR_X0_M + CAR_SPEED_MPS * t_s


def _run(frames: int, seed: int = 0):
    """The filter after ``frames`` steps, the car's hits per step and the dynamic mass in
    its true box per step."""
    synth = load(PARAMS)["synth"]
    model = LidarModel.from_params(synth)
    rng = np.random.default_rng(0)
    filt = DynamicGridFilter(default_grids_config(PARAMS), (0.0, 0.0), seed=seed)
    car_hits, box_mass = [], []
    for k in range(frames):
        car = (_car_x(k * DT_S), CAR_Y_M, *CAR_SIZE)
        a, e, h, kind, obj = _edges([TRUCK, car], [PARKED, AGENT])
        # the ego stands at the origin heading east: the sensor frame is the ego frame
        # shifted to the lidar's mounting point
        pts, hit_obj = cast(model, LIDAR_XYZ_EGO_M[:2], LIDAR_XYZ_EGO_M[2], 0.0, a, e, h, kind, rng, obj)
        pts_ego = pts[:, :4].copy()
        pts_ego[:, :3] += LIDAR_XYZ_EGO_M.astype(np.float32)
        filt.step(pts_ego, LIDAR_XYZ_EGO_M, np.zeros(2), 0.0, DT_S)
        car_hits.append(int((hit_obj == 1).sum()))
        box_mass.append(_mass_near(filt, car[0], CAR_Y_M, *HALF_BOX)[0])
    return filt, np.array(car_hits), np.array(box_mass)


def _mass_near(filt, cx: float, cy: float, half_l: float, half_w: float) -> tuple[float, np.ndarray]:
    """Dynamic mass in the axis-aligned box around (cx, cy), and the mass-weighted centroid."""
    x, y = (t.cpu().numpy() for t in filt._cell_centres())
    d = filt.dynamic.cpu().numpy()
    inside = (np.abs(x - cx) <= half_l) & (np.abs(y - cy) <= half_w)
    m = d * inside
    total = float(m.sum())
    centroid = np.array([(x * m).sum(), (y * m).sum()]) / max(total, 1e-9)
    return total, centroid


def test_car_behind_parked_truck_stays_dynamic_for_one_second():
    # the car's centre passes x = 15.2 m at t = 3.15 s: the last step with a return on it
    # is about then, and one second (10 steps) later it is still hidden
    last = int(round((15.2 - CAR_X0_M) / CAR_SPEED_MPS / DT_S)) + 1 + 10
    filt, hits, box_mass = _run(last + 1)
    seen = np.nonzero(hits)[0]
    assert hits[:25].min() > 0, "the car must be seen for over 2 s before it reaches the truck"
    assert last - seen[-1] >= 10, f"the truck must hide the car for the last second: hits {hits[-15:]}"

    # as the scorer's persistence: the dynamic mass in the car's true box, against what it
    # was at the last step the car was hit (the numba filter, seeds 0-2: without the occlusion
    # options 0.36-0.37, with them 0.52-0.55)
    ratio = box_mass[-1] / box_mass[seen[-1]]
    assert ratio >= 0.4, f"dynamic mass in the hidden car's box 1 s on: {ratio:.2f} of its last seen"
    # still dynamic where the car truly is: cells of its true box that the filter would
    # draw as dynamic (without the options: none; with them 7-10 of its 66 cells)
    true_x = _car_x(last * DT_S)
    x, y = (t.cpu().numpy() for t in filt._cell_centres())
    d, s = filt.dynamic.cpu().numpy(), filt.static.cpu().numpy()
    inside = (np.abs(x - true_x) <= HALF_BOX[0]) & (np.abs(y - CAR_Y_M) <= HALF_BOX[1])
    shown = int((inside & (d > 0.3) & (d > s)).sum())
    assert shown >= 5, f"{shown} cells of the hidden car's true box are dynamic (P_D > 0.3, > P_S) 1 s on"
