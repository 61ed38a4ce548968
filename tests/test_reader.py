"""The scene reader on a synthetic dataroot: frames, poses, boxes, splits and clear errors."""

from __future__ import annotations

import numpy as np
import pytest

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
