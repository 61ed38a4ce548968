"""The sequences stage on grid files shaped like the grids stage's output."""

import json

import numpy as np
import pytest

from allogrid.errors import AllogridError
from allogrid.sequences import build_sequences, resize_frames, resize_masks

T = 7  # frames per window in these tests


def write_grid_file(path, starts, h=40, seed=0):
    rng = np.random.default_rng(seed)
    s = len(starts)
    ego = rng.integers(0, 256, size=(s, T, 3, h, h), dtype=np.uint8)
    allo = rng.integers(0, 256, size=(s, T, 3, h, h), dtype=np.uint8)
    common = np.zeros((s, T, h, h), dtype=bool)
    common[:, :, h // 4 :, : h // 2] = True
    pose = rng.normal(size=(s, T, 3))
    np.savez_compressed(
        path, ego=ego, allo=allo, common_ego=common, common_allo=common,
        window_start=np.asarray(starts, dtype=np.int32), ego_pose=pose,
    )
    return dict(ego=ego, allo=allo, common=common, pose=pose)


def test_split_windows_masks_and_sizes(tmp_path):
    grids = tmp_path / "grids"
    grids.mkdir()
    # windows every 3 frames: the test set keeps only the disjoint ones (starts 20, 27)
    a = write_grid_file(grids / "s-train.npz", [20, 23, 26])
    b = write_grid_file(grids / "s-test.npz", [20, 23, 26, 27, 30], seed=1)
    out = tmp_path / "seq"
    meta = build_sequences([grids / "s-train.npz"], [grids / "s-test.npz"], "allo", [20, 40], T, 5, out)
    assert meta["train"]["count"] == 3
    assert [w["start_frame"] for w in meta["test"]["windows"]] == [20, 27]
    assert json.loads((out / "meta.json").read_text())["sizes"] == [20, 40]

    train40 = np.load(out / "train_40.npy")
    np.testing.assert_array_equal(train40, a["allo"])  # native size, unmasked
    test40 = np.load(out / "test_40.npy")
    mask40 = np.load(out / "test_mask_40.npy")
    rows = [0, 3]
    np.testing.assert_array_equal(test40, b["allo"][rows] * b["common"][rows][:, :, None])
    np.testing.assert_array_equal(mask40, b["common"][rows])
    np.testing.assert_array_equal(np.load(out / "test_ego_pose.npy"), b["pose"][rows])

    test20, mask20 = np.load(out / "test_20.npy"), np.load(out / "test_mask_20.npy")
    assert test20.shape == (2, T, 3, 20, 20) and mask20.shape == (2, T, 20, 20)
    assert not test20.transpose(0, 1, 3, 4, 2)[~mask20].any(), "nothing may survive outside the mask"


def test_per_scene_cap_and_missing_file(tmp_path):
    write_grid_file(tmp_path / "t.npz", [0, 7, 14])
    meta = build_sequences([tmp_path / "t.npz"], [tmp_path / "t.npz"], "ego", [40], T, 2, tmp_path / "o")
    assert meta["test"]["count"] == 2
    with pytest.raises(AllogridError, match="grid file not found.*nope.npz"):
        build_sequences([tmp_path / "nope.npz"], [tmp_path / "t.npz"], "ego", [40], T, 2, tmp_path / "o2")
    assert not (tmp_path / "o2").exists()
    assert not [p for p in tmp_path.iterdir() if "partial" in p.name]


def test_resize_area_keeps_mean_and_mask_threshold():
    x = np.zeros((1, 1, 1, 4, 4), np.uint8)
    x[..., :2, :2] = 255
    y = resize_frames(x, 2)
    assert y[0, 0, 0, 0, 0] == 255 and y[0, 0, 0, 1, 1] == 0
    m = np.zeros((1, 1, 4, 4), bool)
    m[..., :2, :] = True
    m[..., 2, 0] = True
    np.testing.assert_array_equal(resize_masks(m, 2)[0, 0], [[True, True], [False, False]])
