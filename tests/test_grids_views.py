"""Ego and allo views of one filter state, the common-region masks and the grid file."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import shapely
import torch
import torch.nn.functional as F

from allogrid.errors import AllogridError
from allogrid.grids import common_region, storage, velocity, views
from allogrid.grids.config import default_grids_config
from allogrid.grids.dogm import DynamicGridFilter
from allogrid.grids.scene import render_views

DEFAULTS = default_grids_config(Path(__file__).parents[1] / "params.yaml")

RES = 0.5
SIZE = 60.0
AHEAD = 50.0


def _smooth_filter(centre_xy):
    """A filter whose state is smooth blobs of static and dynamic mass around ``centre_xy``."""
    filt = DynamicGridFilter(replace(DEFAULTS, resolution_m=RES), centre_xy)
    filt.follow(filt.to_local(centre_xy))
    cx, cy = filt._cell_centres()
    gen = np.random.default_rng(3)
    static = torch.zeros_like(cx)
    dynamic = torch.zeros_like(cx)
    for _ in range(25):
        x, y = filt.to_local(np.asarray(centre_xy) + gen.uniform(-45, 45, 2))
        blob = torch.exp(-((cx - x) ** 2 + (cy - y) ** 2) / (2 * 3.0 ** 2))
        if gen.random() < 0.5:
            static += blob
        else:
            dynamic += blob
    filt.static = 0.45 * static.clamp(max=1)
    filt.dynamic = 0.45 * dynamic.clamp(max=1)
    filt.free = 0.5 * (1 - filt.static - filt.dynamic)
    return filt


def _sample_view(image, spec, pose, xy):
    """Bilinear value of a rendered view at global points ``xy`` (..., 2)."""
    fwd, left = views.world_to_view(spec, pose, xy)
    col = (spec.size_m / 2 - left) / spec.resolution_m  # in pixels, 0 = left edge
    row = (spec.ahead_m - fwd) / spec.resolution_m
    n = spec.cells
    grid = torch.as_tensor(np.stack([col / n * 2 - 1, row / n * 2 - 1], -1), dtype=torch.float32)
    return F.grid_sample(image[None], grid[None], mode="bilinear", align_corners=False)[0]


@pytest.fixture(scope="module")
def scene():
    anchor = np.array([100.0, -40.0, 0.6])
    # the ego 12 m further along and turned by 25 degrees, as inside a window
    ego = np.array([anchor[0] + 12 * math.cos(0.6), anchor[1] + 12 * math.sin(0.6), 0.6 + math.radians(25)])
    filt = _smooth_filter(ego[:2])
    return filt, anchor, ego


def test_views_sum_to_one(scene):
    filt, anchor, ego = scene
    for spec, pose in ((views.ego_spec(SIZE, RES), ego), (views.allo_spec(SIZE, RES, AHEAD), anchor)):
        img = views.render(filt, spec, pose)
        assert img.shape == (3, 120, 120)
        total = img.sum(0)
        assert torch.all(total <= 1 + 1e-5)
        q = views.quantise(img).astype(int).sum(0)
        assert q.max() <= 257


def test_ego_and_allo_agree_after_transformation(scene):
    filt, anchor, ego = scene
    ego_v, allo_v = views.ego_spec(SIZE, RES), views.allo_spec(SIZE, RES, AHEAD)
    ego_img = views.render(filt, ego_v, ego)
    allo_img = views.render(filt, allo_v, anchor)
    xy = views.pixel_world_xy(ego_v, ego)
    both = common_region.common_ego(allo_v, ego_v, anchor, ego[None])[0]
    # stay a pixel inside the allo image so its bilinear border does not count
    fwd, left = views.world_to_view(allo_v, anchor, xy)
    both &= (fwd < AHEAD - RES) & (fwd > AHEAD - SIZE + RES) & (np.abs(left) < SIZE / 2 - RES)
    assert both.mean() > 0.3
    resampled = _sample_view(allo_img, allo_v, anchor, xy)
    diff = (resampled - ego_img).abs()[:, torch.as_tensor(both)]
    assert float(diff.max()) < 0.03, f"max difference {float(diff.max()):.3f}"
    # and the comparison would see a wrong anchor
    wrong = _sample_view(allo_img, allo_v, anchor + np.array([0.0, 0.0, 0.3]), xy)
    assert float((wrong - ego_img).abs()[:, torch.as_tensor(both)].max()) > 0.1


def test_views_sampled_together_equal_views_sampled_alone(scene):
    """``scene.render_views`` samples a frame's views in one call from layers built once;
    every stored byte equals what rendering each view's image and velocity alone gives."""
    filt, anchor, ego = scene
    filt.velocity = torch.stack([filt.dynamic * 4.0, -filt.static * 2.0])
    filt.velocity_mass = filt.dynamic.clone()
    requests = [(views.ego_spec(SIZE, RES), ego), (views.allo_spec(SIZE, RES, AHEAD), anchor),
                (views.allo_spec(SIZE, RES, AHEAD), ego)]
    # the torch path's views (the numba path's are checked against them in test_grids_ordered.py)
    backend, filt.backend = filt.backend, "torch"
    try:
        rendered = render_views(filt, requests)
    finally:
        filt.backend = backend
    for (spec, pose), (img, vel) in zip(requests, rendered, strict=True):
        alone = views.quantise(views.render(filt, spec, pose))
        np.testing.assert_array_equal(img, alone)
        np.testing.assert_array_equal(vel, velocity.encode(velocity.render_velocity(filt, spec, pose), alone))
        assert np.abs(vel).max() > 1.0  # the velocity compared is not all zero


def test_heading_is_up_and_left_is_left():
    filt = DynamicGridFilter(replace(DEFAULTS, resolution_m=RES), (0.0, 0.0))
    filt.follow(np.zeros(2))
    yaw = math.radians(30)
    ahead = (20 * math.cos(yaw), 20 * math.sin(yaw))  # 20 m in front of the ego
    left = (-10 * math.sin(yaw), 10 * math.cos(yaw))  # 10 m to its left
    for xy, channel in ((ahead, 2), (left, 1)):
        flat, _ = filt.geom.cell_of(torch.tensor(filt.to_local(xy)[None], dtype=torch.float32))
        r, c = divmod(int(flat), filt.geom.n)
        (filt.static if channel == 2 else filt.dynamic)[r - 1:r + 2, c - 1:c + 2] = 1.0
    img = views.render(filt, views.ego_spec(SIZE, RES), (0.0, 0.0, yaw)).numpy()
    r, c = np.unravel_index(np.argmax(img[2]), img[2].shape)
    assert abs(r - (60 - 40)) <= 1 and abs(c - 60) <= 1  # 20 m up from the centre row
    r, c = np.unravel_index(np.argmax(img[1]), img[1].shape)
    assert abs(r - 60) <= 1 and abs(c - (60 - 20)) <= 1  # 10 m left of the centre column


def _rect(pose, behind, ahead, half):
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    pts = [(-behind, -half), (ahead, -half), (ahead, half), (-behind, half)]
    return shapely.Polygon([(x + c * f - s * lt, y + s * f + c * lt) for f, lt in pts])


def test_common_region_matches_polygons():
    rng = np.random.default_rng(5)
    anchor = np.array([10.0, 20.0, 1.0])
    steps = rng.uniform(0.5, 1.5, 12)
    yaw = anchor[2] + np.cumsum(rng.normal(0, 0.08, 12))
    xy = anchor[:2] + np.cumsum(np.stack([steps * np.cos(yaw), steps * np.sin(yaw)], -1), 0)
    poses = np.concatenate([[anchor], np.column_stack([xy, yaw])])
    ego_v, allo_v = views.ego_spec(SIZE, 1.0), views.allo_spec(SIZE, 1.0, AHEAD)
    got_allo = common_region.common_allo(allo_v, ego_v, anchor, poses)
    got_ego = common_region.common_ego(allo_v, ego_v, anchor, poses)
    allo_poly = _rect(anchor, SIZE - AHEAD, AHEAD, SIZE / 2)
    allo_xy = views.pixel_world_xy(allo_v, anchor)
    union = None
    for t, pose in enumerate(poses):
        ego_poly = _rect(pose, SIZE / 2, SIZE / 2, SIZE / 2)
        union = ego_poly if union is None else union.union(ego_poly)
        want = shapely.contains_xy(allo_poly.intersection(union), allo_xy[..., 0], allo_xy[..., 1])
        assert (got_allo[t] != want).sum() == 0, f"frame {t}: allo mask differs"
        ego_xy = views.pixel_world_xy(ego_v, pose)
        want_e = shapely.contains_xy(allo_poly.intersection(union), ego_xy[..., 0], ego_xy[..., 1])
        assert (got_ego[t] != want_e).sum() == 0, f"frame {t}: ego mask differs"
    assert got_allo[-1].sum() > got_allo[0].sum()  # the region grows as the ego drives


def _arrays(s=2, t=4, h=6):
    rng = np.random.default_rng(0)
    poses = rng.normal(size=(s, t, 3))
    return {
        "ego": rng.integers(0, 255, (s, t, 3, h, h), dtype=np.uint8),
        "allo": rng.integers(0, 255, (s, t, 3, h, h), dtype=np.uint8),
        "ego_velocity": rng.normal(0, 5, (s, t, 2, h, h)).astype(np.float16),
        "allo_velocity": rng.normal(0, 5, (s, t, 2, h, h)).astype(np.float16),
        "common_ego": rng.random((s, t, h, h)) > 0.5,
        "common_allo": rng.random((s, t, h, h)) > 0.5,
        "window_start": np.array([20, 55][:s]),
        "ego_pose": poses,
        "anchor_pose": poses[:, 0],
        "timestamp_us": np.arange(s * t).reshape(s, t) * 100_000,
    }


def test_grid_file_round_trip(tmp_path):
    arrays = _arrays()
    path = tmp_path / "scene.npz"
    storage.write(path, dict(arrays), {"scene": "x", "resolution_m": 0.5})
    back, meta = storage.read(path)
    assert meta["format_version"] == storage.FORMAT_VERSION and meta["scene"] == "x"
    for name, value in arrays.items():
        assert back[name].dtype == storage.REQUIRED[name]
        np.testing.assert_array_equal(back[name], value)
    # readable by numpy alone
    with np.load(path) as z:
        assert z["ego"].shape == (2, 4, 3, 6, 6)


def test_grid_file_errors(tmp_path):
    with pytest.raises(AllogridError, match="not found"):
        storage.read(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(AllogridError, match="not a readable"):
        storage.read(bad)
    partial = tmp_path / "partial.npz"
    np.savez(partial, ego=np.zeros((1, 1, 3, 2, 2), np.uint8))
    with pytest.raises(AllogridError, match="lacks arrays"):
        storage.read(partial)
    # a file of the format before the velocity arrays names what it lacks
    old = {k: v for k, v in _arrays().items() if not k.endswith("_velocity")}
    np.savez(tmp_path / "v1.npz", meta=np.array('{"format_version": 1}'), **old)
    with pytest.raises(AllogridError, match="lacks arrays.*'ego_velocity', 'allo_velocity'"):
        storage.read(tmp_path / "v1.npz")


def test_accuracy_scorer_counts_what_it_should():
    from allogrid.grids.accuracy import AccuracyScorer, TruthBoxes, summary

    filt = DynamicGridFilter(replace(DEFAULTS, resolution_m=1.0, filter_size_m=40.0), (0.0, 0.0))
    filt.follow(np.zeros(2))
    n = filt.geom.n
    hits = torch.zeros((n, n))

    def cell(x, y):
        flat, _ = filt.geom.cell_of(torch.tensor(filt.to_local((x, y))[None], dtype=torch.float32))
        return divmod(int(flat), n)

    # a wall at x = 10.5 (truth), hit at 4 cells: 3 static, 1 dynamic
    for k, y in enumerate((-1.5, -0.5, 0.5, 1.5)):
        r, c = cell(10.5, y)
        hits[r, c] = 1
        (filt.dynamic if k == 0 else filt.static)[r, c] = 0.9
    # a car moving at (3, 0) centred at (0.5, 8.5), 3 x 1 m: 3 hit cells, 2 dynamic
    for k, x in enumerate((-0.5, 0.5, 1.5)):
        r, c = cell(x, 8.5)
        hits[r, c] = 1
        (filt.static if k == 0 else filt.dynamic)[r, c] = 0.9
        filt.velocity[:, r, c] = torch.tensor([2.0, 0.0])
        filt.velocity_mass[r, c] = 1.0
    boxes = TruthBoxes(np.array([[0.5, 8.5]]), np.array([[3.0, 1.0]]), np.array([0.0]),
                       np.array([[3.0, 0.0]]), ["car"])
    scorer = AccuracyScorer(replace(DEFAULTS.accuracy, seen_for_s=0.0), lambda xy: np.abs(xy[..., 0] - 10.5) < 0.3, 50.0)
    scorer.update(0.0, filt, hits, boxes, (0.0, 0.0))
    res = scorer.result()
    assert (res["static_cells"], res["static_dynamic"]) == (4, 1)
    assert (res["moving_visible_cells"], res["moving_visible_dynamic"]) == (3, 2)
    assert res["velocity_errors_mps"] == [pytest.approx(1.0)]
    s = summary([res, res])
    assert s["static_dynamic_fraction"] == pytest.approx(0.25)
    assert s["moving_visible_dynamic_fraction"] == pytest.approx(2 / 3)


def test_kaplan_meier_counts_censored_events_as_held():
    from allogrid.grids.accuracy import kaplan_meier, kaplan_meier_at, kaplan_meier_median

    # six occlusions: three censored (seen again) at 0.0, 0.2 and 1.2 s, three whose mass
    # fell under half at 0.3, 0.5 and 1.5 s
    d = [0.0, 0.2, 0.3, 0.5, 1.2, 1.5]
    c = [True, True, False, False, True, False]
    times, surv, at_risk = kaplan_meier(d, c)
    assert times.tolist() == [0.3, 0.5, 1.5]
    assert at_risk.tolist() == [4, 3, 1]
    assert surv.tolist() == pytest.approx([0.75, 0.5, 0.0])
    assert kaplan_meier_median(d, c) == (0.5, True)
    assert kaplan_meier_at(d, c, 1.0) == pytest.approx(0.5)
    assert kaplan_meier_at(d, c, 0.1) == pytest.approx(1.0)
    # (the plain median, 0.4 s, counts the two short censored events as failures)
    assert kaplan_meier_at([0.2, 0.4], [True, False], 1.0) is None  # nothing lasted 1 s
    assert kaplan_meier_median([0.2, 0.7], [True, True]) == (0.7, False)  # a lower bound
