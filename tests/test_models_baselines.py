"""Baselines and the prediction API (no checkpoint needed)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from allogrid.errors import AllogridError
from allogrid.models import registry
from allogrid.models.baselines import phase_correlation_shift, splat, translate
from allogrid.models.predict import load_predictor
from allogrid.models.toy import moving_boxes


def test_persistence_repeats_last_frame():
    x = moving_boxes(2, 12, 24, seed=1)
    p = load_predictor("persistence", "allo", frames_in=10, frames_out=5)
    y = p.predict(x[:, :10])
    assert y.shape == (2, 5, 3, 24, 24) and y.dtype == torch.float32
    last = torch.from_numpy(x[:, 9]).float() / 255
    for k in range(5):
        assert torch.equal(y[:, k], last)


def test_translate_and_phase_correlation_recover_a_shift():
    rng = np.random.default_rng(0)
    img = torch.from_numpy((rng.random((3, 32, 32)) > 0.9).astype(np.float32))
    shift = torch.tensor([[2, -3], [0, 1], [-1, 0]])
    moved = translate(img, shift)
    assert torch.equal(phase_correlation_shift(img, moved, max_shift=5), shift)
    # zeros come in at the border instead of wrapping round
    assert moved[0, :2].sum() == 0


def test_constant_velocity_follows_a_single_moving_box():
    x = np.zeros((1, 12, 3, 32, 32), np.uint8)
    for t in range(12):
        x[0, t, 1, 10:14, 2 + t:6 + t] = 255  # one box, one pixel per frame to the right
    x[0, :, 2, 25:30, 25:30] = 255             # a static block
    y = load_predictor("cv", "allo", frames_in=10, frames_out=2).predict(x[:, :10])
    target = torch.from_numpy(x[:, 10:12]).float() / 255
    assert torch.equal(y[:, :, 1:], target[:, :, 1:])
    persistence = load_predictor("persistence", "allo", frames_in=10, frames_out=2).predict(x[:, :10])
    assert ((y - target) ** 2).mean() < ((persistence - target) ** 2).mean()


def _blob_scene(v_col: float, v_row: float):
    """A 4 x 3 px agent in G at rows 10-12, columns 8-11, moving at (v_col, v_row) px per
    frame (its velocity on its own cells only), beside a static block and an unknown band."""
    x = np.zeros((1, 10, 3, 32, 32), np.uint8)
    x[:, :, 0, :, -4:] = 200           # unknown band on the right
    x[:, :, 2, 25:30, 2:7] = 255       # static block
    x[:, -1, 1, 10:13, 8:12] = 255
    v = np.zeros((1, 2, 32, 32), np.float32)
    v[:, 0, 10:13, 8:12] = v_col
    v[:, 1, 10:13, 8:12] = v_row
    return x, v


def _centroid(g: torch.Tensor) -> np.ndarray:
    rows, cols = np.mgrid[: g.shape[-2], : g.shape[-1]]
    g = g.numpy()
    return np.array([(g * cols).sum(), (g * rows).sum()]) / g.sum()


def test_filter_extrapolation_moves_an_agent_along_its_velocity():
    x, v = _blob_scene(1.5, -0.5)
    p = load_predictor("extrapolation", "allo", frames_in=10, frames_out=6)
    assert p.needs_velocity
    y = p.predict(x, velocity=v)
    assert y.shape == (1, 6, 3, 32, 32)
    start = _centroid(torch.from_numpy(x[0, -1, 1]).float())
    for k in range(6):
        # k + 1 frames ahead: 1.5 px right and 0.5 px up per frame
        np.testing.assert_allclose(_centroid(y[0, k, 1]) - start, [1.5 * (k + 1), -0.5 * (k + 1)], atol=1e-4)
        # static and unknown are held as persistence holds them
        assert torch.equal(y[0, k, 0::2], torch.from_numpy(x[0, -1, 0::2]).float() / 255)
    # whole pixels land exactly: after 2 frames the agent sits 3 px right and 1 px up
    np.testing.assert_allclose(y[0, 1, 1, 9:12, 11:15].numpy(), 1.0, atol=1e-6)
    # the cells it left are now free, not dynamic (persistence would keep them)
    assert y[0, 5, 1, 10:13, 8:10].max() == 0


def test_spread_extrapolation_blurs_the_moved_agent_around_the_same_path():
    """The spread baseline keeps the sharp projection's centre of mass and mass, widens the
    agent with the horizon, holds static and unknown, and at spread 0 is the sharp one."""
    x, v = _blob_scene(1.5, -0.5)
    sharp = load_predictor("extrapolation", "allo", frames_in=10, frames_out=6).predict(x, velocity=v)
    blurred = load_predictor("extrapolation_spread", "allo", frames_in=10, frames_out=6,
                             config={"spread_px": 0.3}).predict(x, velocity=v)
    assert torch.equal(blurred[:, :, 0::2], sharp[:, :, 0::2])
    peaks = []
    for k in range(6):
        np.testing.assert_allclose(_centroid(blurred[0, k, 1]), _centroid(sharp[0, k, 1]), atol=1e-3)
        np.testing.assert_allclose(blurred[0, k, 1].sum(), sharp[0, k, 1].sum(), rtol=1e-4)
        peaks.append(float(blurred[0, k, 1].max()))
    assert peaks[-1] < peaks[1] < 1.0  # wider and flatter further ahead
    zero = load_predictor("extrapolation_spread", "allo", frames_in=10, frames_out=6,
                          config={"spread_px": 0.0}).predict(x, velocity=v)
    assert torch.equal(zero, sharp)
    with pytest.raises(AllogridError, match="spread_px must be a finite number >= 0"):
        load_predictor("extrapolation_spread", "allo", config={"spread_px": float("nan")})


def test_splat_conserves_mass_inside_the_frame():
    rng = np.random.default_rng(0)
    g = torch.from_numpy(rng.random((3, 20, 20)).astype(np.float32))
    g[:, :4] = g[:, -4:] = g[:, :, :4] = g[:, :, -4:] = 0  # nothing within 4 px of the border
    flow = torch.from_numpy(rng.uniform(-3, 3, (3, 2, 20, 20)).astype(np.float32))
    out = splat(g, flow)
    torch.testing.assert_close(out.sum((1, 2)), g.sum((1, 2)), rtol=1e-5, atol=1e-5)
    # what moves out of the frame leaves it: a uniform shift of 2.5 px right keeps the
    # columns that land inside (the last 2.5 columns' worth of mass is gone)
    full = torch.ones((1, 20, 20))
    right = torch.zeros((1, 2, 20, 20))
    right[:, 0] = 2.5
    assert float(splat(full, right).sum()) == pytest.approx(20 * 17.5, rel=1e-6)


def test_filter_extrapolation_needs_the_velocity():
    x, v = _blob_scene(1.0, 0.0)
    p = load_predictor("extrapolation", "allo", frames_in=10, frames_out=2)
    with pytest.raises(AllogridError, match="velocity of the last input frame"):
        p.predict(x)
    with pytest.raises(AllogridError, match="velocity must be"):
        p.predict(x, velocity=v[:, :, :16])


def test_baselines_registered_as_untrainable():
    assert {"persistence", "cv", "extrapolation", "extrapolation_spread"} <= set(registry.names(trainable=False))
    with pytest.raises(AllogridError, match="unknown network"):
        registry.create("nope")


def test_predictor_rejects_wrong_shape():
    p = load_predictor("persistence", "allo", input_size=16)
    with pytest.raises(AllogridError, match="trained at"):
        p.predict(np.zeros((1, 10, 3, 8, 8), np.uint8))


def _static_world_seen_from(poses: np.ndarray, size: int, size_m: float) -> np.ndarray:
    """(T, 3, size, size) ego views of a still world (walls and blocks fixed in the global
    frame) from each ego pose (T, 3), as the grid filter would draw them: static where a
    block is, free elsewhere; rendered by the view geometry of the grid stage."""
    from allogrid.grids.view_geometry import ego_spec, pixel_world_xy

    spec = ego_spec(size_m, size_m / size)
    out = np.zeros((len(poses), 3, size, size), np.float32)
    for t, pose in enumerate(poses):
        xy = pixel_world_xy(spec, pose)
        block = (np.floor(xy[..., 0] / 3) + np.floor(xy[..., 1] / 2)) % 3 == 0  # a checkerboard of 3 x 2 m blocks
        wall = np.abs(xy[..., 1] - 4.5) < 1.0
        out[t, 2] = block | wall
    return out


def test_ego_motion_oracle_predicts_a_still_world_from_a_moving_ego_where_persistence_does_not():
    from allogrid.models.baselines import ego_motion_px

    size, size_m, frames_out = 32, 32.0, 6  # 1 m cells
    # the ego drives 1 m a frame along a heading of 30 degrees and turns 90 degrees over the
    # horizon, starting kilometres from the origin (as nuScenes' global frame does)
    yaw = np.radians(30) + np.linspace(0, np.pi / 2, frames_out + 1)
    heading = np.stack([np.cos(yaw), np.sin(yaw)], 1)
    steps = np.concatenate([[[0.0, 0.0]], np.cumsum(heading[:-1], 0)])  # each step along the last heading
    poses = np.concatenate([steps + [1500.0, -800.0], yaw[:, None]], axis=1)
    frames = _static_world_seen_from(poses, size, size_m)
    last, future = torch.from_numpy(frames[None, :1]), torch.from_numpy(frames[1:])
    motion = ego_motion_px(poses[None], size_m, size)
    assert motion.shape == (1, frames_out, 3) and motion.dtype == np.float32
    # one 1 m step straight ahead at first: a pixel up, no sideways offset, and 90 / 6 degrees of turn
    assert motion[0, 0, 1] == pytest.approx(-1.0) and motion[0, 0, 0] == pytest.approx(0.0, abs=1e-5)
    assert motion[0, 0, 2] == pytest.approx(np.pi / 12)
    oracle = load_predictor("ego_persistence", "ego", frames_in=1, frames_out=frames_out)
    assert oracle.needs_poses and not oracle.needs_velocity
    pred = oracle.predict(last, ego_motion=motion)[0]
    persistence = load_predictor("persistence", "ego", frames_in=1, frames_out=frames_out).predict(last)[0]
    seen = pred[:, 0] == 0  # cells the last frame showed (the rest came into view: unknown)
    assert torch.equal(pred[:, 0][~seen], torch.ones_like(pred[:, 0][~seen]))
    assert (pred[:, 1:][~seen[:, None].expand(-1, 2, -1, -1)] == 0).all()
    assert seen.float().mean() > 0.6
    # where the last frame saw, the oracle draws the world as the later ego sees it, up to the
    # nearest-cell resampling: a cell may be wrong only where the truth changes within one cell
    # (a block's edge, or the image's, beyond which the truth is not drawn); persistence draws
    # the world where it was
    truth = future[:, 2]
    near_edge = (torch.nn.functional.max_pool2d(truth[:, None], 3, 1, 1)
                 != -torch.nn.functional.max_pool2d(-truth[:, None], 3, 1, 1))[:, 0]
    near_edge[:, [0, -1]] = near_edge[:, :, [0, -1]] = True
    oracle_wrong = (pred[:, 2] != truth) & seen
    assert not (oracle_wrong & ~near_edge).any()
    persistence_wrong = (persistence[:, 2] != truth) & seen
    assert int((persistence_wrong & ~near_edge).sum()) > 100


def test_ego_motion_oracle_is_exact_for_whole_cell_moves_and_persistence_when_still():
    from allogrid.models.baselines import ego_motion_px

    size, size_m = 24, 24.0
    # 2 m ahead, then 3 m to the left, then a quarter turn on the spot: every cell lands on a cell
    poses = np.array([[[10.0, 20.0, np.pi / 2], [10.0, 22.0, np.pi / 2], [7.0, 22.0, np.pi / 2],
                       [7.0, 22.0, np.pi]]])
    frames = _static_world_seen_from(poses[0], size, size_m)
    motion = ego_motion_px(poses, size_m, size)
    pred = load_predictor("ego_persistence", "ego", frames_in=1, frames_out=3).predict(
        torch.from_numpy(frames[None, :1]), ego_motion=motion)[0]
    seen = pred[:, 0] == 0
    assert torch.equal(pred[:, 2][seen], torch.from_numpy(frames[1:, 2])[seen])
    # the first step shows 2 new rows at the top, the second 3 new columns at the left
    assert int((~seen[0]).sum()) == 2 * size and bool((~seen[0])[:2].all())
    assert bool((~seen[1])[:, :3].all())
    # the allo view does not move: zero motion is persistence, value for value
    x = moving_boxes(2, 12, 24, seed=1)
    still = load_predictor("ego_persistence", "allo", frames_in=10, frames_out=5).predict(
        x[:, :10], ego_motion=np.zeros((2, 5, 3), np.float32))
    assert torch.equal(still, load_predictor("persistence", "allo", frames_in=10, frames_out=5).predict(x[:, :10]))


def test_ego_motion_oracle_needs_the_poses():
    oracle = load_predictor("ego_persistence", "ego", frames_in=2, frames_out=3)
    x = moving_boxes(1, 2, 16, seed=0)
    with pytest.raises(AllogridError, match="future ego poses"):
        oracle.predict(x)
    with pytest.raises(AllogridError, match=r"ego_motion must be \(B, frames_out, 3\)"):
        oracle.predict(x, ego_motion=np.zeros((1, 2, 3), np.float32))
