"""The sequences stage on grid files shaped like the grids stage's output."""

import json

import numpy as np
import pytest

from allogrid.errors import AllogridError
from allogrid.grids.storage import FORMAT_VERSION
from allogrid.sequences.build import build_sequences
from allogrid.sequences.resize import resize_frames, resize_masks, resize_velocity

T = 7  # frames per window in these tests


def write_grid_file(path, starts, h=40, seed=0, **meta):
    rng = np.random.default_rng(seed)
    s = len(starts)
    # at most 85 a channel: the three probabilities of a pixel sum to at most 255
    ego = rng.integers(0, 86, size=(s, T, 3, h, h), dtype=np.uint8)
    allo = rng.integers(0, 86, size=(s, T, 3, h, h), dtype=np.uint8)
    common = np.zeros((s, T, h, h), dtype=bool)
    common[:, :, h // 4 :, : h // 2] = True
    pose = rng.normal(size=(s, T, 3))
    velocity = rng.normal(0, 5, size=(s, T, 2, h, h)).astype(np.float16)
    velocity[:, :, :, : h // 2] = 0  # no estimate on the left half
    np.savez_compressed(
        path, ego=ego, allo=allo, common_ego=common, common_allo=common,
        ego_velocity=velocity, allo_velocity=velocity,
        window_start=np.asarray(starts, dtype=np.int32), ego_pose=pose,
        meta=np.array(json.dumps({"format_version": FORMAT_VERSION, "scene": path.name.removesuffix(".npz"),
                                  "size_m": 60.0, "dt_s": 0.1, "frames_in": 3, "frames_out": T - 3, **meta})),
    )
    return dict(ego=ego, allo=allo, common=common, pose=pose, velocity=velocity)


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

    # the last input frame's velocity (frames_in = 3: frame 2), nothing of the other frames:
    # native size unchanged, test set masked like the frames
    np.testing.assert_array_equal(np.load(out / "train_last_input_velocity_40.npy"), a["velocity"][:, 2])
    np.testing.assert_array_equal(np.load(out / "test_last_input_velocity_40.npy"),
                                  b["velocity"][rows, 2] * b["common"][rows, 2][:, None])
    vel20 = np.load(out / "test_last_input_velocity_20.npy")
    assert vel20.dtype == np.float16 and vel20.shape == (2, 2, 20, 20)
    assert not vel20.transpose(0, 2, 3, 1)[~mask20[:, 2]].any()
    # the test windows' future frames (3 to T - 1) at the largest size alone, masked like the frames
    future = np.load(out / "test_future_velocity_40.npy")
    assert future.dtype == np.float16 and future.shape == (2, T - 3, 2, 40, 40)
    np.testing.assert_array_equal(future, b["velocity"][rows, 3:] * b["common"][rows, 3:][:, :, None])
    # what no later stage reads is not written
    assert sorted(f.name for f in out.glob("*velocity*")) == sorted(
        ["test_future_velocity_40.npy"] + [f"{split}_last_input_velocity_{size}.npy"
                                           for split in ("test", "train") for size in (20, 40)])
    assert not (out / "train_ego_pose.npy").exists()
    # the files are the bytes split_bytes counts (what the free-space check asks for)
    from allogrid.sequences.build import split_bytes
    written = {split: sum(f.stat().st_size for f in out.glob(f"{split}_*.npy")) for split in ("train", "test")}
    assert written == {"train": split_bytes(3, T, 3, [20, 40], masked=False),
                       "test": split_bytes(2, T, 3, [20, 40], masked=True, future_velocity=(T - 3, 40))}
    saved = json.loads((out / "meta.json").read_text())
    assert saved["size_m"] == 60.0 and saved["dt_s"] == 0.1 and saved["velocity"]["unit"] == "m/s"
    assert saved["velocity"]["frame"] == 2
    assert saved["future_velocity"] == {**saved["future_velocity"], "split": "test", "size": 40, "first_frame": 3,
                                        "frames": T - 3, "unit": "m/s"}


def test_future_velocity_is_read_checked_and_its_absence_named(tmp_path):
    import shutil

    from allogrid.sequences.files import open_future_velocity

    grids = tmp_path / "grids"
    grids.mkdir()
    write_grid_file(grids / "s-train.npz", [20, 23])
    b = write_grid_file(grids / "s-test.npz", [20, 27], seed=1)
    out = tmp_path / "seq"
    build_sequences([grids / "s-train.npz"], [grids / "s-test.npz"], "allo", [20, 40], T, 5, out)
    shape = np.load(out / "test_40.npy", mmap_mode="r").shape
    future = open_future_velocity(out, 40, 3, shape, frame="allo")
    np.testing.assert_array_equal(future, b["velocity"][:, 3:] * b["common"][:, 3:][:, :, None])
    with pytest.raises(AllogridError, match=r"future_velocity is at 40 px from frame 3, expected 20 px from frame 3"):
        open_future_velocity(out, 20, 3, shape, frame="allo")
    # another window count than the frames beside it
    with pytest.raises(AllogridError, match=r"test_future_velocity_40.npy: expected float16 \(3, 4, 2, 40, 40\).*"
                                            r"got float16 \(2, 4, 2, 40, 40\): rerun `allogrid sequences`"):
        open_future_velocity(out, 40, 3, (3, *shape[1:]), frame="allo")
    np.save(out / "test_future_velocity_40.npy", np.zeros((2, T - 3, 2, 40, 40), np.float32))
    with pytest.raises(AllogridError, match=r"expected float16 \(2, 4, 2, 40, 40\).*got float32"):
        open_future_velocity(out, 40, 3, shape, frame="allo")
    (out / "test_future_velocity_40.npy").unlink()
    with pytest.raises(AllogridError, match=r"missing .*test_future_velocity_40.npy.*rerun `allogrid sequences`"):
        open_future_velocity(out, 40, 3, shape, frame="allo")
    # a folder of an older `allogrid sequences`: its meta.json names no future velocity
    older = tmp_path / "older"
    shutil.copytree(out, older)
    meta = json.loads((older / "meta.json").read_text())
    del meta["future_velocity"]
    (older / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(AllogridError, match=r"no future_velocity .*an older `allogrid sequences`.*"
                                            r"rerun `allogrid sequences`"):
        open_future_velocity(older, 40, 3, shape, frame="allo")


def test_no_room_for_the_split_is_refused_before_writing(tmp_path, monkeypatch):
    from allogrid import atomic

    grids = tmp_path / "grids"
    grids.mkdir()
    write_grid_file(grids / "s-train.npz", [20, 23, 26])
    write_grid_file(grids / "s-test.npz", [20, 27], seed=1)
    monkeypatch.setattr(atomic, "free_bytes", lambda path: 10_000)
    out = tmp_path / "seq"
    with pytest.raises(AllogridError, match=r"not enough space to write the allo sequences .* GB needed "
                                            r"\(train 0\.\d+ GB, test 0\.\d+ GB\), 0\.00 GB free"):
        build_sequences([grids / "s-train.npz"], [grids / "s-test.npz"], "allo", [20, 40], T, 5, out)
    assert not out.exists() and list(tmp_path.iterdir()) == [grids]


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


def test_resize_velocity_keeps_m_per_s_of_the_dynamic_mass():
    """A car moving at (3, -4) m/s whose edge cells have dynamic mass but no estimate, next
    to free cells: shrunk 4x, its velocity stays (3, -4) m/s instead of being averaged
    towards zero with the cells that have no estimate."""
    frames = np.zeros((1, 1, 3, 8, 8), np.uint8)
    frames[..., 1, 2:6, 0:4] = 200
    v = np.zeros((1, 1, 2, 8, 8), np.float16)
    v[..., 0, 2:6, 1:3] = 3.0
    v[..., 1, 2:6, 1:3] = -4.0
    out = resize_velocity(v, frames, 2)
    assert out.dtype == np.float16
    np.testing.assert_allclose(out[0, 0, :, :, 0], [[3.0, 3.0], [-4.0, -4.0]])
    assert not out[0, 0, :, :, 1].any()  # no estimate there: zero, not a guess
    # weighted by the dynamic occupancy: a faint cell counts for less
    frames[..., 1, 2:4, 1] = 20
    v[..., 0, 2:4, 1] = 13.0
    weighted = resize_velocity(v, frames, 2)[0, 0, 0, 0, 0]
    assert weighted == pytest.approx((2 * 20 * 13.0 + 2 * 200 * 3.0) / (2 * 20 + 2 * 200), abs=0.01)


def test_test_windows_after_a_gap_start_their_own_disjoint_run(tmp_path):
    """After a gap in the sweep chain the grids stage starts windows on a stride of their own:
    the test set keeps them too (not only those a multiple of T after the scene's first)."""
    grids = tmp_path / "grids"
    grids.mkdir()
    write_grid_file(grids / "s-train.npz", [20, 23])
    write_grid_file(grids / "s-test.npz", [20, 27, 42, 45, 49], seed=1,
                    frame_gaps=[{"after_frame": 38, "step_s": 1.1}], windows_dropped={"at_gap": 1, "at_scene_end": 0})
    meta = build_sequences([grids / "s-train.npz"], [grids / "s-test.npz"], "allo", [40], T, 5, tmp_path / "seq")
    assert [w["start_frame"] for w in meta["test"]["windows"]] == [20, 27, 42, 49]
    assert meta["test"]["grid_windows_dropped"] == {"at_gap": 1, "at_scene_end": 0}
    write_grid_file(grids / "s-bad.npz", [20], frame_gaps=[{"after": 3}])
    with pytest.raises(AllogridError, match="frame_gaps"):
        build_sequences([grids / "s-train.npz"], [grids / "s-bad.npz"], "allo", [40], T, 5, tmp_path / "seq2")
