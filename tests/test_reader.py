"""The scene reader on a synthetic dataroot: frames, poses, boxes, splits and clear errors."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from allogrid.data.points import read_points
from allogrid.data.reader import SceneReader
from allogrid.errors import AllogridError
from synth_fixtures import make_tiny_dataroot


@pytest.fixture(scope="module")
def dataroot(tmp_path_factory):
    params = make_tiny_dataroot(tmp_path_factory.mktemp("reader"))
    return params["dataset"]["root"], params["dataset"]["version"]


def test_frames_at_10_hz_in_ego_frame(dataroot):
    reader = SceneReader(*dataroot)
    frames = list(reader.frames("synth-train-0000", rate_hz=10.0))
    # 3 s at 20 Hz: 61 sweeps, every other one at 10 Hz
    assert len(frames) == 31
    dt = np.diff([f.timestamp_us for f in frames])
    assert np.all(dt == 100_000)
    f = frames[0]
    assert f.points_ego.dtype == np.float32 and f.points_ego.shape[1] == 4
    np.testing.assert_allclose(f.sensor_xyz_ego_m, [0.943713, 0.0, 1.84023])
    # ground returns lie at z = 0 in the ego frame (the lidar is 1.84 m up)
    ground = f.points_ego[np.abs(f.points_ego[:, 2]) < 0.1]
    assert len(ground) > 1000


def test_scene_names(dataroot):
    reader = SceneReader(*dataroot)
    assert reader.scene_names("train") == ["synth-train-0000"]
    assert reader.scene_names("test") == ["synth-test-0000"]
    with pytest.raises(AllogridError, match="unknown split"):
        reader.scene_names("val")


def test_frame_rate_picks_sweeps_by_timestamp(dataroot):
    reader = SceneReader(*dataroot)
    all_sweeps = [f.timestamp_us for f in reader.frames("synth-test-0000", rate_hz=20.0)]
    assert len(all_sweeps) == 61 and len(set(all_sweeps)) == 61
    at_5hz = [f.timestamp_us for f in reader.frames("synth-test-0000", rate_hz=5.0)]
    assert at_5hz == all_sweeps[::4]
    keys = [f.is_key_frame for f in reader.frames("synth-test-0000", rate_hz=10.0)]
    assert keys == [i % 5 == 0 for i in range(31)]


def test_boxes_match_the_simulation_between_keyframes(dataroot):
    from allogrid.data.synth.scene import simulate_scene
    from allogrid.data.synth.writer import token
    from synth_fixtures import tiny_params

    root, version = dataroot
    cfg = tiny_params(root)["synth"]
    sim = simulate_scene(cfg, "train", 0)
    reader = SceneReader(root, version)
    frames = list(reader.frames("synth-train-0000", rate_hz=20.0))
    index = {token("synth-train-0000", "instance", k): k for k in range(len(sim.population.kind))}
    errors, speed_errors = [], []
    for k in (0, 3, 7, 10, 25, 60):  # keyframes (0, 10, 60) and sweeps between them
        boxes = reader.boxes("synth-train-0000", frames[k].timestamp_us)
        assert len(boxes) > 0 and boxes.center_xy_m.shape == (len(boxes), 2)
        vehicle = np.array([c.startswith("vehicle.") for c in boxes.category])
        assert boxes.size_lw_m.shape == (len(boxes), 2) and vehicle.any()
        assert np.all(boxes.size_lw_m[vehicle, 0] > boxes.size_lw_m[vehicle, 1])  # [length, width]
        rows = [(b, index[tok]) for b, tok in enumerate(boxes.instance_token) if tok in index]
        b, a = np.array(rows).T
        errors.append(np.linalg.norm(boxes.center_xy_m[b] - sim.xy_m[k, a], axis=1))
        v_sim = sim.speed_mps[k, a][:, None] * np.stack([np.cos(sim.yaw_rad[k, a]), np.sin(sim.yaw_rad[k, a])], 1)
        ok = np.isfinite(boxes.velocity_xy_mps[b]).all(axis=1)
        speed_errors.append(np.linalg.norm(boxes.velocity_xy_mps[b][ok] - v_sim[ok], axis=1))
        if k % 10 == 0:
            assert errors[-1].max() < 1e-3  # keyframes are the annotations themselves
    errors, speed_errors = np.concatenate(errors), np.concatenate(speed_errors)
    assert np.median(errors) < 0.05 and errors.max() < 0.5  # linear between 2 Hz keyframes
    assert np.median(speed_errors) < 0.3


def test_boxes_are_keyframe_boxes_outside_the_scene(dataroot):
    reader = SceneReader(*dataroot)
    frames = list(reader.frames("synth-train-0000"))
    before = reader.boxes("synth-train-0000", frames[0].timestamp_us - 10**6)
    first = reader.boxes("synth-train-0000", frames[0].timestamp_us)
    np.testing.assert_array_equal(before.center_xy_m, first.center_xy_m)
    assert before.instance_token == first.instance_token


@pytest.fixture
def broken_copy(dataroot, tmp_path):
    """A copy of the dataroot (hard links: cheap) that a test may break."""
    src, version = dataroot
    dst = tmp_path / "copy"
    shutil.copytree(src, dst, copy_function=os.link)
    return dst, version


def _replace(path, data: bytes):
    path.unlink()  # break the hard link before writing, so the shared original stays intact
    path.write_bytes(data)


def _sweep_files(root, version):
    records = json.loads((root / version / "sample_data.json").read_text())
    return [root / r["filename"] for r in records if "synth-train-0000" in r["filename"]]


def test_truncated_sweep_names_the_file(broken_copy):
    root, version = broken_copy
    victim = _sweep_files(root, version)[4]
    _replace(victim, victim.read_bytes()[:-7])
    with pytest.raises(AllogridError, match=f"{victim.name}.*truncated"):
        list(SceneReader(root, version).frames("synth-train-0000", rate_hz=20.0))


def test_corrupt_sweep_names_the_file(broken_copy):
    root, version = broken_copy
    victim = _sweep_files(root, version)[2]
    pts = np.fromfile(victim, dtype=np.float32)
    pts[10] = np.nan
    _replace(victim, pts.tobytes())
    with pytest.raises(AllogridError, match=f"{victim.name}.*corrupt"):
        list(SceneReader(root, version).frames("synth-train-0000", rate_hz=10.0))


def test_missing_sweep_names_the_file(broken_copy):
    root, version = broken_copy
    victim = _sweep_files(root, version)[6]
    victim.unlink()
    with pytest.raises(AllogridError, match=f"missing.*{victim.name}"):
        list(SceneReader(root, version).frames("synth-train-0000", rate_hz=10.0))


@pytest.mark.parametrize("table", ["sample", "ego_pose", "category"])
def test_unparsable_table_names_the_file(broken_copy, table):
    root, version = broken_copy
    path = root / version / f"{table}.json"
    _replace(path, path.read_bytes()[: len(path.read_bytes()) // 2])
    with pytest.raises(AllogridError, match=f"{table}.json does not parse"):
        SceneReader(root, version).scene_names("train")


def test_dangling_reference_and_missing_table(broken_copy):
    root, version = broken_copy
    path = root / version / "instance.json"
    _replace(path, json.dumps(json.loads(path.read_text())[1:]).encode())
    with pytest.raises(AllogridError, match="broken nuScenes table.*token"):
        SceneReader(root, version).scene_names("train")
    (root / version / "scene.json").unlink()
    with pytest.raises(AllogridError, match="table missing.*scene"):
        SceneReader(root, version).scene_names("train")


def test_missing_root_version_and_scene(dataroot, tmp_path):
    root, version = dataroot
    with pytest.raises(AllogridError, match="dataroot not found"):
        SceneReader(tmp_path / "nowhere", version)
    with pytest.raises(AllogridError, match="version folder not found"):
        SceneReader(root, "v1.0-nope").scene_names("train")
    with pytest.raises(AllogridError, match="scene 'scene-0061' not found"):
        list(SceneReader(root, version).frames("scene-0061"))


def test_read_points_layout(dataroot):
    root, version = dataroot
    f = _sweep_files(Path(root), version)[0]
    pts = read_points(f)
    assert pts.dtype == np.float32 and pts.shape[1] == 5
    assert set(np.unique(pts[:, 4]).astype(int)) <= set(range(32))
    assert (pts[:, 3] >= 0).all() and (pts[:, 3] <= 255).all()


def test_every_obstacle_return_is_ground_truth(tmp_path):
    """Each return above the ground lies on the static map or inside an annotated box: the
    truth the grid filter is scored against explains the whole sweep."""
    from allogrid.data.synth.truth import load_static_map

    params = make_tiny_dataroot(tmp_path, agent_density=4.0, duration_s=2.0)
    root, version = params["dataset"]["root"], params["dataset"]["version"]
    reader = SceneReader(root, version)
    static = load_static_map(root, "synth-train-0000")
    assert static.occupied.any() and not static.occupied.all()
    n_obstacle = n_agent = 0
    for frame in list(reader.frames("synth-train-0000"))[::4]:
        c, s = np.cos(frame.ego_yaw_rad), np.sin(frame.ego_yaw_rad)
        p = frame.points_ego[:, :3].astype(np.float64)
        xy = frame.ego_xy_m + np.stack([c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1]], axis=1)
        xy = xy[p[:, 2] > 0.2]
        # within a cell diagonal of an occupied cell (thin walls and poles fill part of a cell)
        near_static = np.zeros(len(xy), dtype=bool)
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                near_static |= static.lookup(xy + static.resolution_m * np.array([dx, dy]))
        boxes = reader.boxes("synth-train-0000", frame.timestamp_us)
        rel = xy[:, None, :] - boxes.center_xy_m[None]
        cy, sy = np.cos(boxes.yaw_rad), np.sin(boxes.yaw_rad)
        along, across = rel[..., 0] * cy + rel[..., 1] * sy, -rel[..., 0] * sy + rel[..., 1] * cy
        in_box = ((np.abs(along) <= boxes.size_lw_m[:, 0] / 2 + 0.1) & (np.abs(across) <= boxes.size_lw_m[:, 1] / 2 + 0.1)).any(1)
        assert np.all(near_static | in_box)
        n_obstacle += len(xy)
        n_agent += int((in_box & ~near_static).sum())
    assert n_obstacle > 1000 and n_agent > 0


def test_second_version_folder_holds_the_test_split(dataroot, tmp_path):
    """The paper's layout: v1.0-trainval and v1.0-test side by side in one dataroot."""
    src, version = dataroot
    root = tmp_path / "two"
    shutil.copytree(src, root, copy_function=os.link)
    shutil.copytree(root / version, root / "v1.0-other")
    reader = SceneReader(root, version, test_version="v1.0-other")
    assert reader.scene_names("test") == ["synth-test-0000"]
    frames = list(reader.frames("synth-test-0000"))
    assert len(frames) == 31


def test_devkit_loads_without_scikit_learn_until_it_is_used():
    """allogrid.data.devkit defers the devkit's scikit-learn import (2 s of every job that
    reads a dataroot); the one devkit helper that uses it still works, and a later
    `import sklearn` is the real package. In a fresh interpreter: pytest has imported
    nuscenes here already."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from allogrid.data.devkit import nuscenes_class\n"
        "assert nuscenes_class().__name__ == 'NuScenes'\n"
        "assert 'sklearn' not in sys.modules and 'scipy.stats' not in sys.modules\n"
        "import nuscenes.nuscenes as devkit\n"
        "d = devkit.sklearn.metrics.pairwise.euclidean_distances([[0, 0], [3, 4]])\n"
        "assert d[0, 1] == 5.0\n"
        "import sklearn, sklearn.metrics\n"
        "assert type(sklearn) is type(sys) and sklearn.metrics.mean_squared_error([1], [3]) == 4.0\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
