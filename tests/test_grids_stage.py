"""`allogrid grids`, `grid-accuracy` and `grids-figure` on a tiny dataroot made by the
synthetic generator (real-data-shaped: nuScenes tables, 20 Hz sweeps, annotations)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from allogrid import cli
from allogrid.grids import storage
from synth_fixtures import make_tiny_dataroot

SCENE = "synth-test-0000"


@pytest.fixture(scope="module")
def stage(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("grids")
    params = make_tiny_dataroot(tmp)
    # short windows so that a 3 s scene holds several: 3 in + 5 out, every 8 frames
    params["sequence"].update(frames_in=3, frames_out=5, warmup_s=0.5, window_stride=8)
    params["grids"]["accuracy"]["seen_for_s"] = 0.5
    path = tmp / "params.yaml"
    path.write_text(yaml.safe_dump(params))
    out = tmp / "grids" / f"{SCENE}.npz"
    rc = cli.main(["grids", "--params", str(path), "--scene", SCENE, "--out", str(out), "--device", "cpu"])
    assert rc == 0
    return tmp, path, out, params


def test_grid_file_has_the_contract_arrays(stage):
    _, _, out, params = stage
    arrays, meta = storage.read(out)
    s, t = arrays["ego"].shape[:2]
    h = int(round(params["grids"]["size_m"] / params["grids"]["resolution_m"]))
    assert t == 8 and s >= 2
    assert arrays["ego"].shape == arrays["allo"].shape == (s, t, 3, h, h)
    assert arrays["common_ego"].shape == (s, t, h, h) and arrays["common_ego"].dtype == bool
    for view in ("ego", "allo"):
        vel = arrays[f"{view}_velocity"]
        assert vel.shape == (s, t, 2, h, h) and vel.dtype == np.float16 and np.isfinite(vel).all()
        # the filter caps speeds at max_speed_mps; estimates sit on dynamic pixels only
        assert np.hypot(*vel.astype(float).transpose(2, 0, 1, 3, 4)).max() <= params["grids"]["filter"]["max_speed_mps"] + 0.05
        assert (arrays[view][:, :, 1][np.abs(vel).sum(2) > 0] > 0).all()
    assert meta["format_version"] == storage.FORMAT_VERSION == 2 and meta["velocity"]["unit"] == "m/s"
    assert arrays["window_start"].dtype == np.int32
    np.testing.assert_array_equal(np.diff(arrays["window_start"]), 8)
    assert arrays["window_start"][0] == 5  # after 0.5 s of warm-up at 10 Hz
    np.testing.assert_allclose(arrays["anchor_pose"], arrays["ego_pose"][:, 0])
    assert np.all(np.diff(arrays["timestamp_us"], axis=1) > 0)
    assert meta["resolution_m"] == params["grids"]["resolution_m"]
    # channels are probabilities of disjoint states: R + G + B never exceeds one
    total = arrays["ego"].astype(int).sum(2)
    assert total.max() <= 257
    # the first allo frame is the first ego frame shifted by 20 m (the ego sits 10 m up
    # from the allo grid's bottom edge, 30 m in the ego grid): rows agree there
    assert arrays["common_allo"][:, 0].any() and arrays["common_allo"][:, -1].sum() >= arrays["common_allo"][:, 0].sum()
    shift = int(round(20 / params["grids"]["resolution_m"]))
    ego0 = arrays["ego"][:, 0, :, :h - shift].astype(int)
    allo0 = arrays["allo"][:, 0, :, shift:].astype(int)
    assert np.abs(ego0 - allo0).max() <= 1


def test_scores_against_ground_truth(stage):
    _, _, out, _ = stage
    report = json.loads(out.with_name(f"{SCENE}.accuracy.json").read_text())
    assert report["scored"] is True
    acc = report["accuracy"]
    assert acc["static_cells"] > 1000
    assert acc["static_dynamic"] / acc["static_cells"] < 0.1
    assert acc["moving_visible_cells"] > 20
    assert acc["moving_visible_dynamic"] / acc["moving_visible_cells"] > 0.7
    assert report["timing"]["frames"] == 31


def test_grid_accuracy_aggregates(stage, capsys):
    tmp, path, out, _ = stage
    metrics = tmp / "grid_accuracy.json"
    assert cli.main(["grid-accuracy", "--params", str(path), "--grids", str(out), "--out", str(metrics)]) == 0
    m = json.loads(metrics.read_text())
    assert m["scenes"] == 1 and SCENE in m["per_scene"]
    acc = json.loads(out.with_name(f"{SCENE}.accuracy.json").read_text())["accuracy"]
    assert m["static_dynamic_fraction"] == pytest.approx(acc["static_dynamic"] / acc["static_cells"])
    assert m["velocity_error_median_mps"] == pytest.approx(float(np.median(acc["velocity_errors_mps"])))
    # the workflow's form: the run's test scenes found in a folder
    by_dir = tmp / "grid_accuracy_dir.json"
    assert cli.main(["grid-accuracy", "--params", str(path), "--grids-dir", str(out.parent), "--out", str(by_dir)]) == 0
    assert json.loads(by_dir.read_text()) == m
    # --split train scores the training scenes the same way: here none was run, and the
    # missing one is named
    train = tmp / "grid_accuracy_train.json"
    assert cli.main(["grid-accuracy", "--params", str(path), "--grids-dir", str(out.parent), "--split", "train",
                     "--out", str(train)]) == 2
    assert "synth-train-0000.accuracy.json is missing" in capsys.readouterr().err
    assert not train.exists()


def _event(persistence_s, censored, detected, occluded_s=None):
    return {"instance": "x", "persistence_s": persistence_s, "censored": censored,
            "occluded_s": persistence_s if occluded_s is None else occluded_s,
            "mass_at_last_hit": 5.0 if detected else 0.1, "detected": detected}


def test_persistence_counts_only_agents_held_as_dynamic():
    """An agent the filter never held as dynamic has no mass to keep: its events are
    left out of the headline persistence (they fall to 0 s at once) and kept in the
    figure over every event."""
    from allogrid.grids.accuracy import summary

    part = {"moving_visible_cells": 10, "moving_visible_dynamic": 9, "static_cells": 100, "static_dynamic": 2,
            "velocity_errors_mps": [0.5],
            "occlusions": [_event(1.5, False, True), _event(1.2, False, True), _event(0.4, False, True),
                           _event(0.0, False, False, 0.6), _event(0.0, False, False, 0.3)]}
    s = summary([part])
    assert s["occlusion_events"] == 3 and s["occlusion_events_all"] == 5 and s["occlusion_events_undetected"] == 2
    assert s["occlusion_persistence_km_median_s"] == pytest.approx(1.2)
    assert s["occlusion_persistence_km_median_all_s"] == pytest.approx(0.4)  # S: 0.6 after 0 s, 0.4 after 0.4 s
    assert s["occlusion_events_1s"] == 2


def test_an_accuracy_record_of_the_older_scorer_is_named(stage, tmp_path, capsys):
    """A per-scene record whose occlusion events lack the detection flag (written before
    it existed) would be summed as if every event counted: it is refused by name."""
    _, path, out, _ = stage
    report = json.loads(out.with_name(f"{SCENE}.accuracy.json").read_text())
    report["accuracy"]["occlusions"] = [{"instance": "x", "persistence_s": 0.0, "censored": False,
                                         "occluded_s": 0.4}]
    old = tmp_path / f"{SCENE}.npz"
    old.with_name(f"{SCENE}.accuracy.json").write_text(json.dumps(report))
    metrics = tmp_path / "grid_accuracy.json"
    assert cli.main(["grid-accuracy", "--params", str(path), "--grids", str(old), "--out", str(metrics)]) == 2
    err = capsys.readouterr().err
    assert f"{SCENE}.accuracy.json" in err and "detected" in err
    assert not metrics.exists()


def test_figure_and_animation(stage):
    tmp, path, out, _ = stage
    png, gif = tmp / "fig.png", tmp / "fig.gif"
    assert cli.main(["grids-figure", "--params", str(path), "--grids", str(out), "--out", str(png), "--gif", str(gif)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert gif.read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    assert cli.main(["grids-figure", "--params", str(path), "--grids", str(out), "--out", str(png), "--window", "99"]) == 2


def test_bad_input_is_reported(stage, capsys):
    tmp, path, _, params = stage
    assert cli.main(["grids", "--params", str(path), "--scene", "no-such-scene", "--out", str(tmp / "x.npz")]) == 2
    assert "no-such-scene" in capsys.readouterr().err
    bad = dict(params, grids=dict(params["grids"], allo_ahead_m=45.0))
    bad_path = tmp / "bad.yaml"
    bad_path.write_text(yaml.safe_dump(bad))
    assert cli.main(["grids", "--params", str(bad_path), "--scene", SCENE, "--out", str(tmp / "y.npz")]) == 2
    assert "allo_behind_m" in capsys.readouterr().err
    assert not (tmp / "y.npz").exists()


def test_generator_scene_semantics(stage):
    """On the generator's scene, at its last frame: structure hit by the lidar is static,
    moving cars are dynamic and head the right way, cleared road is free, the inside of
    buildings (behind their walls) is unknown."""
    from scipy.ndimage import binary_erosion

    from allogrid.data.reader import SceneReader
    from allogrid.data.synth.truth import load_static_map
    from allogrid.grids.accuracy import AccuracyScorer
    from allogrid.grids.config import grids_config
    from allogrid.grids.dogm import DynamicGridFilter

    _, _, _, params = stage
    cfg = grids_config(params)
    reader = SceneReader(params["dataset"]["root"], params["dataset"]["version"])
    static_map = load_static_map(params["dataset"]["root"], SCENE)
    filt = None
    for frame in reader.frames(SCENE, 10.0):
        filt = filt or DynamicGridFilter(cfg, frame.ego_xy_m)
        info = filt.step(frame.points_ego, frame.sensor_xyz_ego_m, frame.ego_xy_m, frame.ego_yaw_rad, 0.1)
    boxes = reader.boxes(SCENE, frame.timestamp_us)
    S, D, Fr, U = (a.numpy() for a in filt.state())
    hit = info.hits.numpy() > 0
    cx, cy = filt._cell_centres()
    gx, gy = cx.numpy() + filt.reference_xy_m[0], cy.numpy() + filt.reference_xy_m[1]
    offsets = (-0.2, 0.0, 0.2)
    samples = np.stack([static_map.lookup(np.stack([gx + dx, gy + dy], -1)) for dx in offsets for dy in offsets])
    structure = samples.any(0)
    near_ego = np.hypot(gx - frame.ego_xy_m[0], gy - frame.ego_xy_m[1]) < 40.0

    seen_structure = hit & structure
    assert seen_structure.sum() > 100
    assert (S[seen_structure] > D[seen_structure]).mean() > 0.9

    scorer = AccuracyScorer(cfg.accuracy, static_map.lookup, cfg.sensor.max_range_m)
    in_any_box = np.zeros_like(hit)
    checked = 0
    for k in range(len(boxes)):
        rows, cols, inside = scorer._box_cells(boxes, k, filt.geom, filt.reference_xy_m)
        if inside is None:
            continue
        in_any_box[rows, cols] |= inside
        v_true = np.nan_to_num(boxes.velocity_xy_mps[k])
        on = hit[rows, cols] & inside
        if np.linalg.norm(v_true) < 3.0 or on.sum() < 3 or not boxes.category[k].startswith("vehicle"):
            continue
        assert (D[rows, cols][on] > S[rows, cols][on]).mean() >= 0.5
        w = filt.velocity_mass.numpy()[rows, cols] * inside
        v = np.array([(filt.velocity[i].numpy()[rows, cols] * w).sum() for i in range(2)]) / max(w.sum(), 1e-9)
        cos = v @ v_true / (np.linalg.norm(v) * np.linalg.norm(v_true) + 1e-9)
        assert cos > math.cos(math.radians(45)), f"{boxes.category[k]}: velocity {v}, truth {v_true}"
        checked += 1
    assert checked >= 1

    road = (info.m_free.numpy() > 0) & ~structure & ~in_any_box & near_ego
    assert road.sum() > 500
    assert (Fr[road] > 0.5).mean() > 0.9

    interior = binary_erosion(samples.all(0), iterations=3) & near_ego
    assert interior.sum() > 50
    assert (U[interior] > 0.8).mean() > 0.9


def test_grid_accuracy_command_needs_no_torch():
    """`allogrid grid-accuracy` only sums the per-scene JSON files: it imports no torch
    (0.4 s a job instead of 3 s on the 2-core machine)."""
    import subprocess
    import sys

    code = "import sys, allogrid.commands.grid_accuracy as g, allogrid.grids.accuracy, allogrid.commands.grids; sys.exit('torch' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_figure_command_needs_no_torch():
    """`allogrid grids-figure` reads a grid file and draws it: the view geometry it needs is
    in NumPy (allogrid.grids.view_geometry), so the job imports no torch (about 2 s a job
    on the 2-core machine)."""
    import subprocess
    import sys

    code = ("import sys, allogrid.commands.grids_figure, allogrid.grids.figure, allogrid.grids.storage, "
            "allogrid.grids.common_region; sys.exit('torch' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
