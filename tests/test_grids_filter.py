"""The four-state filter on small ray-cast scenes: a wall ends up static, a crossing car
dynamic with the right heading, free space free, the space behind a wall unknown; ground
removal on slopes; whole-cell shifts keep the map; resampling is proportional."""

from __future__ import annotations

import math
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from allogrid.grids import ground, particles, toy
from allogrid.grids.config import default_grids_config
from allogrid.grids.dogm import DynamicGridFilter, StepInfo

DT = 0.1
# the crossing-scene checks run where this says (benchmarks/gpu_check.sh sets cuda)
DEVICE = torch.device(os.environ.get("ALLOGRID_TEST_DEVICE", "cpu"))
DEFAULTS = default_grids_config(Path(__file__).parents[1] / "params.yaml")


def _cell(filt, xy_global):
    xl, yl = filt.to_local(xy_global)
    flat, inside = filt.geom.cell_of(torch.tensor(np.array([[xl, yl]]), dtype=torch.float32))
    assert bool(inside), f"{xy_global} is outside the filter grid"
    return divmod(int(flat), filt.geom.n)


def _crossing_frames(n=25):
    world = toy.crossing_scene()
    world.moving[0] = toy.Box((25.0, -10.0), 4.5, 1.9, yaw_rad=math.pi / 2, velocity_mps=(0.0, 6.0))
    return list(world.frames((0.0, 0.0), (2.0, 0.0), 0.0, n, DT))


# the numba path runs on the CPU only
BACKENDS = ["torch"] + (["numba"] if DEVICE.type == "cpu" else [])


@pytest.fixture(scope="module", params=BACKENDS)
def crossing(request):
    """Ego driving at 2 m/s along a walled street; a car crosses 25 m ahead at 6 m/s; the
    filter of each ``grids.backend``."""
    torch.manual_seed(0)
    frames = _crossing_frames()
    filt = DynamicGridFilter(replace(DEFAULTS, backend=request.param), frames[0].ego_xy_m, device=DEVICE)
    for fr in frames:
        info = filt.step(fr.points_ego, fr.sensor_xyz_ego_m, fr.ego_xy_m, fr.ego_yaw_rad, DT)
    # the checks read the state on the host, wherever the filter ran
    for name in ("static", "dynamic", "free", "velocity", "velocity_mass"):
        setattr(filt, name, getattr(filt, name).cpu())
    filt.device, filt._offsets = torch.device("cpu"), None
    info = StepInfo(hits=info.hits.cpu(), m_occ=info.m_occ.cpu(), m_free=info.m_free.cpu())
    return filt, info, frames[-1]


def test_probabilities_sum_to_one(crossing):
    filt, _, _ = crossing
    state = filt.state()
    assert torch.all(state >= -1e-6) and torch.all(state <= 1 + 1e-6)
    assert torch.allclose(state.sum(0), torch.ones_like(state[0]), atol=1e-5)


def test_wall_is_static(crossing):
    filt, _, _ = crossing
    cells = [_cell(filt, (x, 11.75)) for x in (8.0, 14.0, 20.0)]
    for r, c in cells:
        s, d = float(filt.static[r, c]), float(filt.dynamic[r, c])
        assert s > 0.6 and s > 2 * d, f"wall cell: P(static) {s:.2f}, P(dynamic) {d:.2f}"


def test_free_space_is_free(crossing):
    filt, _, _ = crossing
    for xy in ((8.0, 0.0), (15.0, 3.0), (12.0, -5.0)):
        r, c = _cell(filt, xy)
        assert float(filt.free[r, c]) > 0.6, f"road at {xy}: P(free) {float(filt.free[r, c]):.2f}"


def test_behind_wall_is_unknown(crossing):
    filt, _, _ = crossing
    for xy in ((10.0, 14.0), (20.0, -15.0)):
        r, c = _cell(filt, xy)
        assert float(filt.unknown[r, c]) > 0.9, f"behind the wall at {xy}: P(unknown) {float(filt.unknown[r, c]):.2f}"


def test_crossing_car_is_dynamic_and_heads_the_right_way(crossing):
    filt, info, last = crossing
    car = last.boxes[0]
    cx, cy = filt._cell_centres()
    gx = cx.numpy() + filt.reference_xy_m[0] - car.centre_xy_m[0]
    gy = cy.numpy() + filt.reference_xy_m[1] - car.centre_xy_m[1]
    on_car = (np.abs(gx) < car.width_m / 2 + 0.5) & (np.abs(gy) < car.length_m / 2 + 0.5)
    hit = on_car & (info.hits.numpy() > 0)
    assert hit.sum() >= 4
    dyn = filt.dynamic.numpy()[hit] > filt.static.numpy()[hit]
    assert dyn.mean() >= 0.8, f"only {dyn.mean():.0%} of the car's cells are dynamic"
    w = filt.velocity_mass.numpy() * on_car
    v = np.array([(filt.velocity[k].numpy() * w).sum() for k in range(2)]) / w.sum()
    heading_err = abs(math.degrees(math.atan2(v[0], v[1])))  # angle from +y, the car's heading
    assert heading_err < 30.0, f"velocity {v} points {heading_err:.0f} deg off the car's heading"
    assert 3.0 < np.linalg.norm(v) < 9.0, f"speed {np.linalg.norm(v):.1f} m/s, truth 6"


@pytest.mark.parametrize("slope, waves", [((0.12, 0.06), (0.0, 20.0)),  # a 12 %/6 % plane
                                          ((0.08, 0.03), (0.4, 30.0))],  # rolling: up to ~16 % locally
                         ids=["sloped", "uneven"])
def test_ground_removal_holds_on_slopes(slope, waves):
    world = toy.crossing_scene(slope=slope, waves=waves)
    pts = world.scan(np.array([30.0, 0.0]), 0.0, 0.0)
    xyz = torch.as_tensor(pts)
    sensor = torch.tensor(world.sensor_xyz_ego_m, dtype=torch.float32)
    obstacle, gnd, _ = ground.classify_points(xyz, sensor, DEFAULTS.ground, 50.0)
    # truth: height above the sloped plane, in the ego frame (ego at x=30 on the slope)
    gx = pts[:, 0] + 30.0
    plane_z = world.ground_z(gx, pts[:, 1]) - world.ground_z(30.0, 0.0)
    truly_ground = np.abs(pts[:, 2] - plane_z) < 0.05
    in_range = np.hypot(pts[:, 0] - 0.94, pts[:, 1]) < 50.0
    ground_as_obstacle = (obstacle.numpy() & truly_ground & in_range).sum() / (truly_ground & in_range).sum()
    assert ground_as_obstacle < 0.01, f"{ground_as_obstacle:.1%} of the sloped road called obstacle"
    high = (pts[:, 2] - plane_z > 0.5) & (pts[:, 2] - plane_z < 2.5) & in_range
    assert obstacle.numpy()[high].mean() > 0.95
    # a fixed height threshold does not hold there (why the envelope exists)
    assert ((np.abs(pts[:, 2]) > 0.3) & truly_ground & in_range).sum() / (truly_ground & in_range).sum() > 0.2


def test_uneven_road_is_mapped_free():
    """The whole filter on rolling ground: the road between the walls ends up free, not
    occupied (a fixed threshold would wall in the ego at every crest)."""
    world = toy.crossing_scene(slope=(0.08, 0.03), waves=(0.4, 30.0))
    world.moving = []
    frames = list(world.frames((0.0, 0.0), (2.0, 0.0), 0.0, 8, DT))
    filt = DynamicGridFilter(DEFAULTS, frames[0].ego_xy_m)
    for fr in frames:
        filt.step(fr.points_ego, fr.sensor_xyz_ego_m, fr.ego_xy_m, fr.ego_yaw_rad, DT)
    cx, cy = filt._cell_centres()
    gx = cx.numpy() + filt.reference_xy_m[0]
    gy = cy.numpy() + filt.reference_xy_m[1]
    road = (gx > 4.0) & (gx < 38.0) & (np.abs(gy) < 10.5)
    for box in world.static:  # the parked car and the short wall stand on the road
        road &= ~((np.abs(gx - box.centre_xy_m[0]) < box.length_m / 2 + 1.0)
                  & (np.abs(gy - box.centre_xy_m[1]) < box.width_m / 2 + 1.0))
    seen = road & (filt.unknown.numpy() < 0.5)
    assert seen.sum() > 0.5 * road.sum(), "most of the road should have been observed"
    occupied = (filt.static + filt.dynamic).numpy()[seen] > 0.3
    assert occupied.mean() < 0.01, f"{occupied.mean():.1%} of the observed road is mapped occupied"


def test_whole_cell_shift_keeps_the_world_fixed():
    filt = DynamicGridFilter(DEFAULTS, (0.0, 0.0))
    filt.follow(np.zeros(2))
    filt.steps = 1
    r, c = _cell(filt, (7.3, -4.1))
    filt.static[r, c] = 0.8
    filt.follow(filt.to_local((13.26, 5.4)))  # ego moves by a non-integer number of cells
    r2, c2 = _cell(filt, (7.3, -4.1))
    assert (r2, c2) != (r, c)
    assert float(filt.static[r2, c2]) == pytest.approx(0.8)
    assert float(filt.static.sum()) == pytest.approx(0.8)


def test_systematic_resampling_is_proportional():
    gen = torch.Generator().manual_seed(1)
    w = torch.tensor([0.1, 0.0, 0.5, 0.4])
    idx = particles.systematic_indices(w, 1000, particles.uniform_offset(gen, w.device))
    counts = torch.bincount(idx, minlength=4).numpy()
    assert counts[1] == 0
    assert np.all(np.abs(counts - 1000 * w.numpy()) <= 1)


# what, on a GPU, makes the host wait for the device (or stalls it behind a copy)
_READBACKS = ("item", "tolist", "numpy", "cpu", "__float__", "__int__", "__bool__", "__index__")


def test_step_reads_nothing_back_from_the_device(monkeypatch):
    """A step of the torch path (the one that runs on CUDA) only queues work: no value,
    count or mask selection comes back to the host, and no tensor is built from host data
    except the sweep itself. Checked on the CPU by trapping the calls that would
    synchronise a GPU."""
    world = toy.crossing_scene()
    frames = list(world.frames((0.0, 0.0), (2.0, 0.0), 0.0, 4, DT))
    filt = DynamicGridFilter(replace(DEFAULTS, backend="torch"), frames[0].ego_xy_m)
    filt.step(frames[0].points_ego, frames[0].sensor_xyz_ego_m, frames[0].ego_xy_m, 0.0, DT)
    calls: list[str] = []

    def trap(name, original):
        def wrapper(*args, **kwargs):
            calls.append(name)
            return original(*args, **kwargs)
        return wrapper

    for name in _READBACKS:
        monkeypatch.setattr(torch.Tensor, name, trap(name, getattr(torch.Tensor, name)))
    for name in ("nonzero", "tensor", "masked_select", "unique"):
        monkeypatch.setattr(torch, name, trap(name, getattr(torch, name)))
    getitem = torch.Tensor.__getitem__

    def selecting(self, index):
        parts = index if isinstance(index, tuple) else (index,)
        if any(isinstance(i, torch.Tensor) and i.dtype == torch.bool for i in parts):
            calls.append("boolean mask selection")
        return getitem(self, index)

    monkeypatch.setattr(torch.Tensor, "__getitem__", selecting)
    for fr in frames[1:]:
        filt.step(fr.points_ego, fr.sensor_xyz_ego_m, fr.ego_xy_m, fr.ego_yaw_rad, DT)
    monkeypatch.undo()
    assert calls == [], f"a step read back from the device: {sorted(set(calls))}"
    assert filt.particles.weight.sum() > 0  # the trapped steps did real work
