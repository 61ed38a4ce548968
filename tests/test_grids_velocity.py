"""The filter's per-cell velocity in each view's image axes: a crossing car's velocity
points the right way in the ego and in the allo view, while the ego turns."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest
import torch

from allogrid.grids import toy, velocity, views
from allogrid.grids.config import WindowConfig, default_grids_config
from allogrid.grids.scene import run_scene

DT = 0.1
# where the filter runs (benchmarks/gpu_check.sh sets cuda): the views are rendered there
DEVICE = os.environ.get("ALLOGRID_TEST_DEVICE", "cpu")
DEFAULTS = default_grids_config(Path(__file__).parents[1] / "params.yaml")
CAR_V = np.array([0.0, 6.0])  # the crossing car drives north at 6 m/s


def _turning_frames(world: toy.ToyWorld, n: int):
    """The ego drives east at 2 m/s while its heading turns left at 0.5 rad/s, so that the
    ego views of a window are rotated against the window's allo view."""
    for k in range(n):
        t = k * DT
        ego = np.array([2.0 * t, 0.0])
        yaw = 0.5 * t
        yield toy.ToyFrame(int(round(t * 1e6)), world.scan(ego, yaw, t), np.asarray(world.sensor_xyz_ego_m),
                           ego, yaw, [m.at(t) for m in world.moving])


@pytest.fixture(scope="module")
def window():
    torch.manual_seed(0)
    world = toy.crossing_scene()
    world.moving[0] = toy.Box((25.0, -10.0), 4.5, 1.9, yaw_rad=math.pi / 2, velocity_mps=tuple(CAR_V))
    # one window of frames 12..24: the allo view hangs from the heading at 1.2 s (0.6 rad),
    # the last ego view heads 1.2 rad
    wcfg = WindowConfig(frames_in=3, frames_out=10, dt_s=DT, warmup_s=1.2, window_stride=100)
    result = run_scene(_turning_frames(world, 25), DEFAULTS, wcfg, device=DEVICE)
    return result.arrays, world


def test_world_to_image_axes():
    # heading east: east is up the image (v_row < 0), north is to the left (v_col < 0)
    v = velocity.world_to_image(torch.tensor(1.0), torch.tensor(2.0), 0.0)
    np.testing.assert_allclose(v.numpy(), [-2.0, -1.0], atol=1e-6)
    # heading north: north is up, east is to the right
    v = velocity.world_to_image(torch.tensor(1.0), torch.tensor(2.0), math.pi / 2)
    np.testing.assert_allclose(v.numpy(), [1.0, -2.0], atol=1e-6)


def _car_velocity(image_u8, vel, spec, pose, centre_xy):
    """Mean image-axes velocity over the car's pixels (within 3 m of its centre), weighted
    by their dynamic occupancy."""
    fwd = spec.forward_m()[:, None]
    left = spec.left_m()[None, :]
    f0, l0 = views.world_to_view(spec, pose, np.asarray(centre_xy, dtype=np.float64))
    near = np.hypot(fwd - f0, left - l0) < 3.0
    w = image_u8[views.DYNAMIC].astype(float) * near * (np.abs(vel).sum(0) > 0)
    assert w.sum() > 0, "no velocity on the car's pixels"
    return np.array([(vel[k].astype(float) * w).sum() / w.sum() for k in range(2)])


@pytest.mark.parametrize("view", ["allo", "ego"])
def test_crossing_car_velocity_points_the_right_way_in_both_views(window, view):
    arrays, world = window
    assert arrays[f"{view}_velocity"].dtype == np.float16
    assert arrays[f"{view}_velocity"].shape == (1, 13, 2, 120, 120)
    k = 12  # the window's last frame, t = 2.4 s
    pose = arrays["ego_pose"][0, k]
    anchor = arrays["anchor_pose"][0]
    spec, hang = ((views.allo_spec(DEFAULTS.size_m, DEFAULTS.resolution_m, DEFAULTS.allo_ahead_m), anchor)
                  if view == "allo" else (views.ego_spec(DEFAULTS.size_m, DEFAULTS.resolution_m), pose))
    car = world.moving[0].at(2.4).centre_xy_m
    v = _car_velocity(arrays[view][0, k], arrays[f"{view}_velocity"][0, k], spec, hang, car)
    # truth in the view's image axes: columns run to the view's right, rows backwards
    yaw = float(hang[2])
    fwd = math.cos(yaw) * CAR_V[0] + math.sin(yaw) * CAR_V[1]
    left = -math.sin(yaw) * CAR_V[0] + math.cos(yaw) * CAR_V[1]
    truth = np.array([-left, -fwd])
    angle = math.degrees(math.acos(np.clip(v @ truth / (np.linalg.norm(v) * 6.0), -1, 1)))
    assert angle < 30.0, f"{view}: velocity {v} is {angle:.0f} deg off the truth {truth}"
    assert 3.0 < np.linalg.norm(v) < 9.0, f"{view}: speed {np.linalg.norm(v):.1f} m/s, truth 6"


def test_no_velocity_off_the_moving_agents(window):
    arrays, _ = window
    vel = arrays["ego_velocity"][0, -1].astype(float)
    moving = np.abs(vel).sum(0) > 0
    # the estimate lives on dynamic cells only (the voters carry dynamic mass), not on the
    # walls or the road that the ego's own motion moves across the image
    assert moving.any() and moving.mean() < 0.02
    assert (arrays["ego"][0, -1, views.DYNAMIC][moving] > 0).all()
