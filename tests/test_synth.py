"""The synthetic generator: nuScenes format, lidar geometry, traffic, determinism, atomicity."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from allogrid.data.reader import SceneReader
from allogrid.data.synth import dataroot as dataroot_mod
from allogrid.data.synth import scene as scene_mod
from allogrid.data.synth.agents import _circles
from allogrid.data.synth.lidar import LidarModel, cast
from allogrid.data.synth.truth import load_static_map
from allogrid.data.synth.world import BUILDING, WALL, box_corners
from allogrid.errors import AllogridError
from allogrid.scenes import scene_names
from synth_fixtures import make_tiny_dataroot, tiny_params


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return make_tiny_dataroot(tmp_path_factory.mktemp("synth"))


def test_devkit_loads_dataroot(tiny):
    from nuscenes.nuscenes import NuScenes
    from nuscenes.utils.data_classes import LidarPointCloud

    root, version = tiny["dataset"]["root"], tiny["dataset"]["version"]
    assert (Path(root) / version / ".complete").is_file()
    nusc = NuScenes(version=version, dataroot=root, verbose=False)
    assert [s["name"] for s in nusc.scene] == ["synth-train-0000", "synth-test-0000"]
    for table in nusc.table_names:
        assert len(getattr(nusc, table)) > 0, table
    assert {t["token"] for t in nusc.log} == set(nusc.map[0]["log_tokens"])
    assert (Path(root) / nusc.map[0]["filename"]).is_file()
    # 3 s: 61 sweeps at 20 Hz, keyframes at 2 Hz (7), one ego pose per sample_data
    scene = nusc.scene[0]
    assert scene["nbr_samples"] == 7
    lidar = [sd for sd in nusc.sample_data if sd["filename"].split("__")[0].endswith(scene["name"])]
    assert len(lidar) == 61 and len(nusc.ego_pose) == len(nusc.sample_data)
    keys = [sd for sd in lidar if sd["is_key_frame"]]
    assert len(keys) == 7 and all(sd["filename"].startswith("samples/LIDAR_TOP/") for sd in keys)
    assert all(sd["filename"].startswith("sweeps/LIDAR_TOP/") for sd in lidar if not sd["is_key_frame"])
    sample = nusc.get("sample", scene["first_sample_token"])
    pc = LidarPointCloud.from_file(nusc.get_sample_data_path(sample["data"]["LIDAR_TOP"]))
    assert pc.points.shape[0] == 4 and pc.points.shape[1] > 5000
    assert len(sample["anns"]) > 0
    ann = nusc.get("sample_annotation", sample["anns"][0])
    assert ann["category_name"].startswith(("vehicle.", "human."))
    assert np.all(np.isfinite(nusc.box_velocity(ann["token"])[:2]))


def test_scene_names_follow_params(tiny):
    reader = SceneReader(tiny["dataset"]["root"], tiny["dataset"]["version"])
    for split in ("train", "test"):
        assert reader.scene_names(split) == scene_names(tiny, split)


@pytest.fixture(scope="module")
def wall_scene(tmp_path_factory):
    """One scene with a single known wall beside the ego's start and no other agents."""
    mp = pytest.MonkeyPatch()
    original = scene_mod.simulate_scene
    wall = {}

    def with_wall(cfg, split, index):
        sim = original(cfg, split, index)
        xy, yaw = sim.xy_m[0, 0], sim.yaw_rad[0, 0]
        heading, left = np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])
        centre = xy + 15.0 * heading + 8.15 * left  # 0.3 m thick: the near face is 8 m to the left
        sim.world.polygons = [box_corners(centre, yaw, 90.0, 0.3)]
        sim.world.heights_m, sim.world.kinds = [3.0], [WALL]
        sim.world.parked = np.zeros((0, 6))
        wall[f"{split}-{index}"] = dict(point=xy + 8.0 * left, normal=left)
        return sim

    mp.setattr(scene_mod, "simulate_scene", with_wall)
    try:
        params = make_tiny_dataroot(tmp_path_factory.mktemp("wall"), scenes_test=1, agent_density=0.0,
                                    lidar_range_noise_m=0.01, lidar_dropout=0.0, ego_stop_s=0.0)
    finally:
        mp.undo()
    return params, wall


def test_static_wall_lands_in_one_place_from_every_pose(wall_scene):
    params, walls = wall_scene
    wall = walls["train-0"]
    reader = SceneReader(params["dataset"]["root"], params["dataset"]["version"])
    poses, counts = [], []
    for frame in reader.frames("synth-train-0000", rate_hz=10.0):
        c, s = np.cos(frame.ego_yaw_rad), np.sin(frame.ego_yaw_rad)
        p = frame.points_ego[:, :3].astype(np.float64)
        xy = frame.ego_xy_m + np.stack([c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1]], axis=1)
        above_ground = p[:, 2] > 0.3
        offset = (xy[above_ground] - wall["point"]) @ wall["normal"]
        if len(offset):
            assert np.abs(offset).max() < 0.1
        counts.append(int(above_ground.sum()))
        poses.append(frame.ego_xy_m)
    assert sum(n > 100 for n in counts) >= 10  # the wall is seen from many poses ...
    assert np.linalg.norm(poses[-1] - poses[0]) > 5.0  # ... that differ
    static = load_static_map(params["dataset"]["root"], "synth-train-0000")
    assert static.lookup(wall["point"] + 0.15 * wall["normal"])
    assert not static.lookup(wall["point"] - 1.0 * wall["normal"])


def _model(n_az=360, noise=0.0, dropout=0.0):
    return LidarModel(np.deg2rad(np.linspace(10.0, -30.0, 32)), n_az, 70.0, noise, dropout)


def _segments(boxes):
    """(center, yaw, length, width, height) -> cast() edge arrays."""
    a, b, h = [], [], []
    for center, yaw, length, width, height in boxes:
        corners = box_corners(np.asarray(center, float), yaw, length, width)
        a.append(corners)
        b.append(np.roll(corners, -1, axis=0))
        h.append(np.full(4, height))
    a, b, h = np.concatenate(a), np.concatenate(b), np.concatenate(h)
    return a, b, h, np.full(len(a), BUILDING), np.repeat(np.arange(len(boxes)), 4)


def test_ray_cast_hits_box_at_known_range():
    rng = np.random.default_rng(0)
    # a 2 m high box whose near face is 10 m ahead (+x) of a sensor 1.84 m up
    points, obj = cast(_model(), np.zeros(2), 1.84, 0.0, *_segments([((11.0, 0.0), 0.0, 2.0, 4.0, 2.0)])[:4], rng,
                       seg_obj=_segments([((11.0, 0.0), 0.0, 2.0, 4.0, 2.0)])[4])
    on_box = obj == 0
    assert on_box.sum() > 10
    np.testing.assert_allclose(points[on_box, 0], 10.0, atol=1e-6)
    assert np.all(np.abs(points[on_box, 1]) <= 2.0 + 1e-6)
    # heights in the sensor frame: from the ground (-1.84) to the box top (+0.16)
    assert points[on_box, 2].min() >= -1.84 - 1e-6 and points[on_box, 2].max() <= 0.16 + 1e-6
    ground = obj == -1
    np.testing.assert_allclose(points[ground, 2], -1.84, atol=1e-6)
    # the ground ring of the lowest beam (-30 deg) lies at 1.84 / tan(30 deg)
    ring0 = points[ground & (points[:, 4] == 31)]
    np.testing.assert_allclose(np.hypot(ring0[:, 0], ring0[:, 1]), 1.84 / np.tan(np.deg2rad(30.0)), atol=1e-6)


def test_near_object_occludes_what_is_behind_it():
    rng = np.random.default_rng(0)
    near = ((10.5, 0.0), 0.0, 1.0, 4.0, 1.5)  # a low car-sized obstacle, face at 10 m
    far = ((30.5, 0.0), 0.0, 1.0, 20.0, 10.0)  # a tall building, face at 30 m
    a, b, h, kind, obj_of = _segments([near, far])
    points, obj = cast(_model(720), np.zeros(2), 1.84, 0.0, a, b, h, kind, rng, seg_obj=obj_of)
    az = np.arctan2(points[:, 1], points[:, 0])
    behind = np.abs(az) < np.arctan2(1.9, 11.0)  # rays through the near object's front face
    # nothing between the two objects, and the far one only above the near one's shadow
    assert not np.any(behind & (points[:, 0] > 10.01) & (points[:, 0] < 29.99))
    far_hits = behind & (obj == 1)
    assert far_hits.sum() > 10
    # a ray over the near top (z = 1.5 at 10 m) is still rising or falling linearly: at 30 m
    # it is at least 1.84 + (1.5 - 1.84) * 3 = 0.82 m up
    assert points[far_hits, 2].min() + 1.84 >= 0.82 - 1e-6
    # beside the near object the far wall is seen down to the ground
    beside = (np.abs(az) > np.arctan2(2.2, 10.0)) & (np.abs(az) < np.arctan2(9.0, 30.0)) & (obj == 1)
    assert points[beside, 2].min() + 1.84 < 0.3


def test_lidar_noise_and_dropout():
    rng = np.random.default_rng(1)
    segs = _segments([((21.0, 0.0), 0.0, 2.0, 60.0, 20.0)])
    clean, _ = cast(_model(), np.zeros(2), 1.84, 0.0, *segs[:4], rng)
    noisy, _ = cast(_model(noise=0.05, dropout=0.3), np.zeros(2), 1.84, 0.0, *segs[:4], rng)
    assert 0.6 < len(noisy) / len(clean) < 0.8
    wall = noisy[np.abs(noisy[:, 2]) < 0.5]
    r = np.linalg.norm(wall[:, :3], axis=1)
    expected = 20.0 / (np.cos(np.arctan2(wall[:, 2], np.hypot(wall[:, 0], wall[:, 1]))) * np.cos(np.arctan2(wall[:, 1], wall[:, 0])))
    assert 0.03 < np.std(r - expected) < 0.07


def _clearance(sim, group=None):
    """Smallest gap between two bodies over the scene (None: all agents, across groups)."""
    ag = sim.population.agents
    m = np.arange(len(ag)) if group is None else np.nonzero(ag.group == group)[0]
    worst = np.inf
    for k in range(0, sim.n_sweeps, 4):
        body = _circles(ag, sim.xy_m[k], sim.yaw_rad[k])[m]
        d = np.linalg.norm(body[:, None, :, None] - body[None, :, None, :], axis=-1).min((2, 3))
        gap = d - (ag.width[m][:, None] + ag.width[m][None, :]) / 2
        np.fill_diagonal(gap, np.inf)
        worst = min(worst, gap.min())
    return worst


def test_traffic_does_not_collide_and_keeps_moving():
    cfg = tiny_params("unused", duration_s=20.0, world_size_m=400.0)["synth"]
    restarts = 0
    for index in (0, 1):
        sim = scene_mod.simulate_scene(cfg, "train", index)
        ag = sim.population.agents
        on_foot = np.array([k == "pedestrian" for k in sim.population.kind])
        assert (~on_foot).sum() > 15 and on_foot.sum() > 15
        assert _clearance(sim) > 0.0  # vehicles, pedestrians, and the two with each other
        walking = ag.v0 > 0.05
        stuck = (sim.speed_mps[:, walking] < 0.1).mean(axis=0) > 0.8
        assert stuck.mean() < 0.1
        # the ego drives at urban speeds and comes to a stop ...
        v = sim.speed_mps[:, 0]
        assert v.min() < 0.1 and 6.0 < v.max() <= 15.0
        restarts += int(v[np.argmin(v):].max() > 2.0)
    assert restarts >= 1  # ... and starts again


def _agents(paths, v0, v):
    from allogrid.data.synth.agents import Agents, pack_paths

    packed, n_points, curve = pack_paths(paths)
    n = len(paths)
    one = np.ones(n)
    return Agents(packed, n_points, curve, 4.5 * one, 1.9 * one, 1.6 * one, np.asarray(v0, float),
                  1.5 * one, 2.5 * one, 1.2 * one, 2.0 * one, 40.0 * one, np.zeros(n, int), 0.4 * one,
                  np.zeros(n), np.asarray(v, float), np.full(n, np.inf), np.zeros(n))


def test_car_following_stops_behind_a_standing_car():
    from allogrid.data.synth.agents import simulate

    line = np.stack([np.arange(0.0, 200.0, 0.5), np.zeros(400)], axis=1)
    agents = _agents([line, line], v0=[0.01, 12.0], v=[0.0, 10.0])
    agents.s = np.array([80.0, 0.0])
    agents.a_max[0] = 1e-3
    _, s, v = simulate(agents, 20.0, 0.1)
    bumper_gap = s[:, 0] - s[:, 1] - 4.5
    assert bumper_gap.min() > 1.0  # never touches
    assert v[-1, 1] < 0.05 and bumper_gap[-1] < 4.0  # queues close behind


def test_crossing_traffic_yields_one_at_a_time():
    from allogrid.data.synth.agents import simulate

    t = np.arange(0.0, 120.0, 0.5)
    east = np.stack([t, np.full_like(t, 60.0)], axis=1)
    north = np.stack([np.full_like(t, 60.0), t], axis=1)
    # both would reach the crossing at (60, 60) at the same moment
    agents = _agents([east, north], v0=[10.0, 10.0], v=[10.0, 10.0])
    agents.s = np.array([20.0, 20.0])
    _, s, v = simulate(agents, 12.0, 0.1)
    xy = np.stack([np.stack([s[:, 0], np.full(len(s), 60.0)], 1), np.stack([np.full(len(s), 60.0), s[:, 1]], 1)], 1)
    yaw = np.tile([0.0, np.pi / 2], (len(s), 1))
    d = np.array([np.linalg.norm(_circles(agents, xy[k], yaw[k])[0][:, None] - _circles(agents, xy[k], yaw[k])[1][None], axis=-1).min()
                  for k in range(len(s))])
    assert d.min() > 1.9  # the two bodies (1.9 m wide) never overlap
    assert v.min(axis=0).min() < 5.0  # one of them gave way ...
    assert (s[-1] > 80.0).all()  # ... and both got through


def test_scene_is_deterministic_and_independent_of_scene_count():
    cfg = tiny_params("unused", duration_s=2.0)["synth"]
    a = scene_mod.simulate_scene(cfg, "train", 0)
    b = scene_mod.simulate_scene({**cfg, "scenes_train": 5}, "train", 0)
    np.testing.assert_array_equal(a.xy_m, b.xy_m)
    c = scene_mod.simulate_scene({**cfg, "seed": 1}, "train", 0)
    d = scene_mod.simulate_scene(cfg, "test", 0)
    assert not np.array_equal(a.world.road_x_m, c.world.road_x_m) or a.xy_m.shape != c.xy_m.shape or not np.allclose(a.xy_m, c.xy_m)
    assert a.xy_m.shape != d.xy_m.shape or not np.allclose(a.xy_m, d.xy_m)


def test_dataroot_files_are_reproducible(tiny, tmp_path):
    again = make_tiny_dataroot(tmp_path, scenes_train=2, scenes_test=1, jobs=2)
    root_a, root_b = Path(tiny["dataset"]["root"]), Path(again["dataset"]["root"])
    sd_a = json.loads((root_a / "v1.0-synth" / "sample_data.json").read_text())
    sd_b = json.loads((root_b / "v1.0-synth" / "sample_data.json").read_text())
    first = [r for r in sd_b if "synth-train-0000" in r["filename"]]
    assert first == [r for r in sd_a if "synth-train-0000" in r["filename"]]
    f = first[7]["filename"]
    assert (root_a / f).read_bytes() == (root_b / f).read_bytes()
    assert SceneReader(root_b, "v1.0-synth").scene_names("train") == ["synth-train-0000", "synth-train-0001"]


def test_interrupted_generation_leaves_nothing(tmp_path, monkeypatch):
    calls = []

    def failing(cfg, split, index, root):
        calls.append(index)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return original(cfg, split, index, root)

    original = dataroot_mod.build_scene
    monkeypatch.setattr(dataroot_mod, "build_scene", failing)
    params = tiny_params(tmp_path / "synth", duration_s=1.0)
    with pytest.raises(KeyboardInterrupt):
        dataroot_mod.generate_dataroot(params)
    assert not (tmp_path / "synth").exists()
    assert list(tmp_path.iterdir()) == []


def test_bad_parameters_are_named(tmp_path):
    params = tiny_params(tmp_path / "synth", block_min_m=130.0, block_max_m=100.0)
    with pytest.raises(AllogridError, match="synth.block_min_m"):
        dataroot_mod.generate_dataroot(params)


def test_cli_synth_and_preview(tmp_path, monkeypatch):
    import yaml

    from allogrid.cli import main

    params = tiny_params(tmp_path / "synth", duration_s=1.0, scenes_test=1)
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(params))
    assert main(["synth", "--params", str(path), "--preview", str(tmp_path / "p.png"), "--scene", "synth-test-0000"]) == 0
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not (tmp_path / "synth").exists()
    assert main(["synth", "--params", str(path), "--preview", str(tmp_path / "q.png"), "--scene", "synth-test-0009"]) == 2
    assert main(["synth", "--params", str(path)]) == 0
    assert (tmp_path / "synth" / "v1.0-synth" / ".complete").is_file()


def test_never_replaces_a_folder_that_is_not_synthetic(tmp_path):
    real = tmp_path / "synth" / "v1.0-mini"
    real.mkdir(parents=True)
    (real / "scene.json").write_text("[]")
    with pytest.raises(AllogridError, match="not a synthetic dataroot"):
        dataroot_mod.generate_dataroot(tiny_params(tmp_path / "synth", duration_s=1.0))
    assert (real / "scene.json").is_file()


def test_car_gives_way_to_a_walker_on_the_crosswalk():
    from allogrid.data.synth.agents import simulate

    t = np.arange(0.0, 120.0, 0.5)
    road = np.stack([t, np.full_like(t, 60.0)], axis=1)  # a car driving east along y = 60
    crosswalk = np.stack([np.full_like(t, 60.0), t], axis=1)  # a walker crossing north at x = 60
    agents = _agents([road, crosswalk], v0=[10.0, 1.3], v=[10.0, 1.3])
    agents.s = np.array([20.0, 56.0])  # the walker is already on the road, 4 m before the lane
    agents.length[1] = agents.width[1] = 0.6
    agents.lookahead_m[1], agents.margin_m[1], agents.a_max[1], agents.b_comf[1] = 6.0, 0.1, 0.8, 1.5
    agents.headway_s[1], agents.s0_m[1] = 0.8, 0.5
    _, s, v = simulate(agents, 20.0, 0.1)
    car_x, walker_y = s[:, 0], s[:, 1]
    # the car's front never reaches the walker's lane while the walker is in it
    in_lane = np.abs(walker_y - 60.0) < (1.9 + 0.6) / 2
    assert np.all(car_x[in_lane] + 4.5 / 2 < 60.0 - 0.3)
    assert v[:, 0].min() < 3.0  # it slowed down for the walker ...
    assert car_x[-1] > 80.0 and walker_y[-1] > 64.0  # ... and both went on
