"""The CPU filter in cell order (``grids.backend: numba``) against its torch reference, on
toy ray-cast scenes: one step from one state computes the same cells and resamples the
same particles; the measurement and the views match; runs repeat bit for bit, whatever
the thread count; particles stay in cell order; numba leaves torch's thread count alone."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from allogrid.errors import AllogridError
from allogrid.grids import ground, particles, sensor_kernels, sensor_model, toy, views
from allogrid.grids.config import default_grids_config
from allogrid.grids.dogm import DynamicGridFilter, resolve_backend
from allogrid.grids.scene import render_views

DT = 0.1
DEFAULTS = default_grids_config(Path(__file__).parents[1] / "params.yaml")
STATE = ("static", "dynamic", "free", "velocity", "velocity_mass", "silent")


def _frames(n: int, yaw_rad: float = 0.0):
    world = toy.crossing_scene()
    world.moving[0] = toy.Box((25.0, -10.0), 4.5, 1.9, yaw_rad=math.pi / 2, velocity_mps=(0.0, 6.0))
    return list(world.frames((0.0, 0.0), (2.0, 0.0), yaw_rad, n, DT))


def _run(backend: str, frames, seed: int = 0) -> DynamicGridFilter:
    filt = DynamicGridFilter(replace(DEFAULTS, backend=backend, seed=seed), frames[0].ego_xy_m)
    for fr in frames:
        filt.step(fr.points_ego, fr.sensor_xyz_ego_m, fr.ego_xy_m, fr.ego_yaw_rad, DT)
    return filt


def _copy_state(src: DynamicGridFilter, dst: DynamicGridFilter) -> None:
    for name in STATE:
        setattr(dst, name, getattr(src, name).clone())
    dst.particles = particles.Particles(*(x.clone() for x in vars(src.particles).values()))
    dst.geom.origin_cells, dst.steps = src.geom.origin_cells, src.steps
    dst.gen.set_state(src.gen.get_state())


@pytest.fixture(scope="module")
def one_step():
    """Both paths stepped once from the torch path's state after 11 frames, with the
    same random numbers."""
    frames = _frames(12)
    ref = _run("torch", frames[:-1])
    new = DynamicGridFilter(replace(DEFAULTS, backend="numba"), frames[0].ego_xy_m)
    _copy_state(ref, new)
    last = frames[-1]
    for filt in (ref, new):
        filt.step(last.points_ego, last.sensor_xyz_ego_m, last.ego_xy_m, last.ego_yaw_rad, DT)
    return ref, new


def test_auto_backend_is_numba_on_the_cpu_and_torch_on_cuda():
    assert resolve_backend("auto", torch.device("cpu")) == "numba"
    assert resolve_backend("auto", torch.device("cuda")) == "torch"
    with pytest.raises(AllogridError, match="runs on the CPU only"):
        resolve_backend("numba", torch.device("cuda"))
    with pytest.raises(AllogridError, match="must be auto, torch or numba"):
        resolve_backend("fused", torch.device("cpu"))


def test_one_step_gives_the_reference_cells(one_step):
    """Same order, same random numbers, the same float32 arithmetic: the cell masses agree
    to rounding (bitwise here), with dynamic mass in play."""
    ref, new = one_step
    assert float(ref.dynamic.sum()) > 10.0
    for name in ("static", "dynamic", "free", "velocity_mass"):
        a, b = getattr(ref, name), getattr(new, name)
        assert torch.allclose(a, b, atol=1e-5), f"{name}: max difference {float((a - b).abs().max()):.2e}"
    dv = (ref.velocity - new.velocity).abs().amax(0)
    assert float((dv > 1e-3).float().mean()) < 1e-3


def test_one_step_resamples_the_reference_particles(one_step):
    """Resampling draws the same particles (a boundary moved by rounding would change a
    few); newborns' velocities differ only by the rounding of cos and sin."""
    ref, new = one_step
    a, b = ref.particles, new.particles
    moved = ((a.xy_m - b.xy_m).abs().amax(1) > 1e-4).float().mean()
    assert float(moved) < 1e-3, f"{float(moved):.3%} of the particles were resampled differently"
    assert float((a.v_mps - b.v_mps).abs().max()) < 1e-3
    assert torch.equal(a.evidence, b.evidence) and torch.equal(a.age, b.age)
    assert torch.allclose(a.weight, b.weight, rtol=1e-6)


def test_particles_are_kept_in_cell_order(one_step):
    for filt in one_step:
        flat, inside = filt.geom.cell_of(filt.particles.xy_m)
        key = torch.where(inside, flat, torch.full_like(flat, filt.geom.n ** 2))
        # a newborn can sit on its cell's far edge by float rounding: one cell of slack
        assert float((key[1:] - key[:-1] < -1).float().mean()) == 0.0


def test_measurement_matches_the_torch_model():
    """The compiled inverse sensor model gives the torch one's masses (a bearing computed
    at a bin edge may fall into the next bin: a handful of cells at most)."""
    fr = _frames(3, yaw_rad=0.3)[-1]
    geom = DynamicGridFilter(DEFAULTS, fr.ego_xy_m).geom
    geom.origin_cells = geom.origin_for((3.3, -1.2))
    pts = torch.from_numpy(np.ascontiguousarray(fr.points_ego, dtype=np.float32))
    obstacle, is_ground, _ = ground.classify_points(pts, list(fr.sensor_xyz_ego_m), DEFAULTS.ground,
                                                    DEFAULTS.sensor.max_range_m)
    xy = pts[:, :2] + torch.tensor([3.3, -1.2])
    sensor = (3.3 + fr.sensor_xyz_ego_m[0], -1.2 + fr.sensor_xyz_ego_m[1])
    ref = sensor_model.measurement_masses(xy, obstacle, is_ground, sensor, geom, DEFAULTS.sensor)
    new = sensor_kernels.measurement_masses(xy, obstacle, is_ground, sensor, geom, DEFAULTS.sensor)
    assert float(ref[0].sum()) > 10 and float(ref[1].sum()) > 100
    assert torch.equal(ref[0], new[0]) and torch.equal(ref[2], new[2])
    assert int((ref[1] != new[1]).sum()) <= 20


def test_views_match_the_torch_views():
    """Sampled from the cells directly, the stored images match the torch layers'
    within one quantisation level, and the velocities match where shown."""
    frames = _frames(12, yaw_rad=0.3)
    filt = _run("numba", frames)
    ego = views.ego_spec(DEFAULTS.size_m, DEFAULTS.resolution_m)
    allo = views.allo_spec(DEFAULTS.size_m, DEFAULTS.resolution_m, DEFAULTS.allo_ahead_m)
    requests = [(ego, np.array([*frames[-1].ego_xy_m, frames[-1].ego_yaw_rad])), (allo, np.array([3.0, 1.0, 0.7]))]
    new = render_views(filt, requests)
    filt.backend = "torch"
    ref = render_views(filt, requests)
    for (img_new, vel_new), (img_ref, vel_ref) in zip(new, ref, strict=True):
        diff = np.abs(img_new.astype(int) - img_ref.astype(int))
        assert diff.max() <= 1 and (diff > 0).mean() < 1e-3
        assert img_ref[views.DYNAMIC].max() > 100  # the car is in view
        assert np.abs(vel_ref).max() > 1.0  # with its velocity
        shown = (img_new[views.DYNAMIC] > 0) & (img_ref[views.DYNAMIC] > 0)
        dv = np.abs(vel_new.astype(np.float32) - vel_ref.astype(np.float32))[:, shown]
        assert float(np.mean(dv > 1e-2)) < 1e-3


def test_runs_repeat_bit_for_bit_on_any_thread_count():
    """The same seed gives the same state, on one thread or two (the parallel passes split
    work by rows and by contiguous parts, whose results do not depend on the split)."""
    frames = _frames(8)
    saved = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        a = _run("numba", frames)
        torch.set_num_threads(2)
        b = _run("numba", frames)
    finally:
        torch.set_num_threads(saved)
    for name in STATE:
        assert torch.equal(getattr(a, name), getattr(b, name)), name
    assert all(torch.equal(x, y) for x, y in zip(vars(a.particles).values(), vars(b.particles).values(), strict=True))
    c = _run("numba", frames, seed=1)
    assert not torch.equal(a.dynamic, c.dynamic)  # the seed does reach the particles


def test_numba_leaves_torch_threads_alone():
    saved = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        _run("numba", _frames(2))
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(saved)


def test_many_steps_stay_near_the_reference():
    """Over a whole run the paths part only by rounding (cos and sin of newborns' headings),
    which moves a resampling boundary now and then: the maps stay close."""
    frames = _frames(12)
    ref, new = _run("torch", frames), _run("numba", frames)
    for name in ("static", "dynamic", "free"):
        a, b = getattr(ref, name), getattr(new, name)
        assert float((a - b).abs().mean()) < 1e-3, name
    assert abs(float(ref.dynamic.sum()) / float(new.dynamic.sum()) - 1.0) < 0.05
