"""Per-scene records (allogrid.data.tables, scene_record, records) against the devkit, on
dataroots of real nuScenes' shapes: a test version without annotations, the camera and
radar records a reader must skip, a trainval version next to a test version."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from allogrid import cli
from allogrid.data import records, scene_record
from allogrid.data.reader import SceneReader
from allogrid.data.synth.full_size import write_version
from allogrid.data.tables import VersionTables
from allogrid.errors import AllogridError
from allogrid.grids import storage
from allogrid.models.toy import tiny_params as tiny_models
from synth_fixtures import make_tiny_dataroot

ALLOGRID = Path(sys.executable).with_name("allogrid")
TRAINVAL, TEST = "v1.0-trainval", "v1.0-test"


@pytest.fixture(scope="module")
def nuscenes_shaped(tmp_path_factory):
    """Two versions as the paper uses them: trainval (3 scenes: 2 with sweeps copied from the
    synthetic train scenes, 1 metadata only) and test (3 scenes, 2 with sweeps, no annotations)."""
    tmp = tmp_path_factory.mktemp("nuscenes-shaped")
    params = make_tiny_dataroot(tmp, scenes_train=2, scenes_test=2)
    synth_root = Path(params["dataset"]["root"])
    root = tmp / "nuscenes"
    write_version(synth_root, params["dataset"]["version"], root, TRAINVAL, real_scenes=2, scenes=3)
    write_version(synth_root, params["dataset"]["version"], root, TEST, real_scenes=2, scenes=3, copy_from=2)
    return params, root


def assert_same_record(a: dict, b: dict) -> None:
    for table in ("sweeps", "keyframes", "boxes"):
        assert set(a[table]) == set(b[table])
        for name, column in a[table].items():
            if isinstance(column, list):
                assert column == b[table][name], f"{table}.{name}"
            else:
                np.testing.assert_array_equal(column, b[table][name], err_msg=f"{table}.{name}")


def test_tables_give_the_devkits_records(nuscenes_shaped):
    _, root = nuscenes_shaped
    reference = SceneReader(root, TRAINVAL, TEST)
    seen_boxes = {}
    for version in (TRAINVAL, TEST):
        tables = VersionTables(root, version)
        assert len(tables.scene_names()) == 3
        for name in tables.scene_names():
            record = tables.record(name)
            assert_same_record(record, reference.record(name))
            seen_boxes[version] = seen_boxes.get(version, 0) + len(record["boxes"]["instance"])
            # only LIDAR_TOP sweeps, although every sample has camera and radar records
            assert all("/LIDAR_TOP/" in f for f in record["sweeps"]["filename"])
    assert seen_boxes[TRAINVAL] > 0 and seen_boxes[TEST] == 0  # v1.0-test: no annotations


def test_the_camera_and_radar_records_are_there_to_skip(nuscenes_shaped):
    _, root = nuscenes_shaped
    sample_data = json.loads((root / TRAINVAL / "sample_data.json").read_text())
    channels = {r["filename"].split("/")[1] for r in sample_data}
    assert len(channels) == 12 and "CAM_FRONT" in channels and "RADAR_FRONT" in channels
    assert json.loads((root / TEST / "sample_annotation.json").read_text()) == []
    assert json.loads((root / TEST / "instance.json").read_text()) == []


def test_a_record_reads_back_and_gives_the_devkits_frames_and_boxes(nuscenes_shaped, tmp_path):
    _, root = nuscenes_shaped
    reference = SceneReader(root, TRAINVAL, TEST)
    name = VersionTables(root, TRAINVAL).scene_names()[0]
    path = tmp_path / f"{name}.json"
    digest = scene_record.write(path, VersionTables(root, TRAINVAL).record(name))
    scene = scene_record.IndexedScene(scene_record.read(path, expect_sha256=digest), root)
    ours, theirs = list(scene.frames(10.0)), list(reference.frames(name, 10.0))
    assert len(ours) == len(theirs) == 31
    for a, b in zip(ours, theirs, strict=True):
        np.testing.assert_array_equal(a.points_ego, b.points_ego)
        assert (a.timestamp_us, a.ego_yaw_rad) == (b.timestamp_us, b.ego_yaw_rad)
    t = ours[7].timestamp_us
    ba, bb = scene.boxes(t), reference.boxes(name, t)
    assert len(ba) > 0 and ba.instance_token == bb.instance_token
    np.testing.assert_array_equal(ba.center_xy_m, bb.center_xy_m)
    np.testing.assert_array_equal(ba.velocity_xy_mps, bb.velocity_xy_mps)
    # a test scene has no boxes at any time
    test_name = VersionTables(root, TEST).scene_names()[0]
    assert len(reference.boxes(test_name, t)) == 0


def test_a_record_changed_after_the_data_stage_is_refused(nuscenes_shaped, tmp_path):
    _, root = nuscenes_shaped
    tables = VersionTables(root, TRAINVAL)
    name = tables.scene_names()[0]
    path = tmp_path / f"{name}.json"
    digest = scene_record.write(path, tables.record(name))
    content = json.loads(path.read_text())
    content["sweeps"]["timestamp_us"][3] = content["sweeps"]["timestamp_us"][2]
    path.write_text(json.dumps(content))
    with pytest.raises(AllogridError, match="sha256 differs"):
        scene_record.read(path, expect_sha256=digest)
    with pytest.raises(AllogridError, match="timestamp_us must increase"):
        scene_record.read(path)
    path.write_text("{not json")
    with pytest.raises(AllogridError, match="not valid JSON"):
        scene_record.read(path)


def _edit(path: Path, edit) -> None:
    records_ = json.loads(path.read_text())
    edit(records_)
    path.unlink()  # the tables may be hard links of the fixture's
    path.write_text(json.dumps(records_))


def _copy(root: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "nuscenes"
    shutil.copytree(root, dst, symlinks=True, copy_function=os.link)
    return dst


def test_a_scene_whose_last_sample_disagrees_with_its_chain_is_refused(nuscenes_shaped, tmp_path):
    _, root = nuscenes_shaped
    root = _copy(root, tmp_path)
    scenes = json.loads((root / TRAINVAL / "scene.json").read_text())
    name = scenes[0]["name"]

    def cut(rows):
        rows[0]["last_sample_token"] = scenes[0]["first_sample_token"]

    _edit(root / TRAINVAL / "scene.json", cut)
    for reader in (lambda: VersionTables(root, TRAINVAL).record(name), lambda: SceneReader(root, TRAINVAL).record(name)):
        with pytest.raises(AllogridError, match="last_sample_token .* but its chain of samples ends at"):
            reader()


# ---- the paper's shape through the command line ------------------------------------------


def run_params(root: Path, tmp_path: Path, max_scenes: int = 2) -> Path:
    """A tiny run of the paper's dataset section (trainval trains, test tests) on ``root``."""
    params = make_params_base(tmp_path)
    params["dataset"].update(source="nuscenes", root=str(root), version=TRAINVAL, test_version=TEST,
                             max_scenes=max_scenes)
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(params))
    return path


def make_params_base(tmp_path: Path) -> dict:
    from synth_fixtures import tiny_params

    params = tiny_models(tiny_params(tmp_path / "unused"), size=32)
    params["sequence"].update(warmup_s=0.5, window_stride=8)
    params["grids"]["resolution_m"] = 1.0
    params["grids"]["filter"]["particles"] = 5000
    params["train"].update(nets=["predrnn"], frames=["allo"], epochs=1)
    params["evaluate"].update(device="cpu", bootstrap_samples=20, baselines=["persistence"])
    return params


def test_the_paper_shape_runs_from_data_to_report(nuscenes_shaped, tmp_path):
    """A test version without annotations beside an annotated trainval: data, grids (not
    scored), grid-accuracy, sequences, training, evaluation and the report all run."""
    _, root = nuscenes_shaped
    root = _copy(root, tmp_path)
    p = str(run_params(root, tmp_path))
    manifest = tmp_path / "resources" / "dataset.json"
    assert cli.main(["data", "--params", p, "--out", str(manifest)]) == 0
    content = json.loads(manifest.read_text())
    names = content["scenes"]["train"] + content["scenes"]["test"]
    assert sorted(content["scene_records"]["sha256"]) == sorted(names) and len(names) == 4
    grids = tmp_path / "grids"
    for name in names:
        assert cli.main(["grids", "--params", p, "--dataset", str(manifest), "--scene", name,
                         "--out", str(grids / f"{name}.npz"), "--device", "cpu"]) == 0
        assert json.loads((grids / f"{name}.accuracy.json").read_text())["scored"] is False
        storage.read(grids / f"{name}.npz")  # passes the grid-file contract
    assert cli.main(["grid-accuracy", "--params", p, "--grids-dir", str(grids), "--out", str(tmp_path / "acc.json")]) == 0
    assert json.loads((tmp_path / "acc.json").read_text())["scored"] is False
    seq = tmp_path / "seq"
    assert cli.main(["sequences", "--params", p, "--frame", "allo", "--grids-dir", str(grids),
                     "--out", str(seq / "allo")]) == 0
    models = tmp_path / "models"
    assert cli.main(["train", "--params", p, "--net", "predrnn", "--frame", "allo", "--data", str(seq),
                     "--out", str(models / "predrnn_allo"), "--device", "cpu"]) == 0
    import torch

    from allogrid.metrics.lpips import LPIPS
    from test_corrupt_inputs import save_lpips  # untrained LPIPS weights of the right shape

    torch.manual_seed(0)
    params = yaml.safe_load(Path(p).read_text())
    save_lpips(LPIPS().state_dict(), tmp_path / "lpips.pt", params["evaluate"]["lpips_sha256"])
    metrics, predictions = tmp_path / "metrics", tmp_path / "predictions"
    for model in ("predrnn", "persistence"):
        assert cli.main(["evaluate", "--params", p, "--net", model, "--frame", "allo", "--data", str(seq),
                         "--models", str(models), "--lpips", str(tmp_path / "lpips.pt"),
                         "--out", str(metrics / f"{model}_allo.json"), "--per-frame", str(metrics / f"{model}_allo.csv"),
                         "--predictions", str(predictions / f"{model}_allo.npz")]) == 0
    assert cli.main(["report", "--params", p, "--metrics", str(metrics), "--predictions", str(predictions),
                     "--data", str(seq), "--out", str(tmp_path / "results")]) == 0
    assert "predrnn" in (tmp_path / "results" / "table.md").read_text().lower()


def test_a_grid_job_reads_its_scene_alone(nuscenes_shaped, tmp_path):
    """Once the data stage wrote the records, a grid job needs no table: with the tables
    gone it still runs, and it refuses a record that is not the one the manifest lists."""
    _, root = nuscenes_shaped
    root = _copy(root, tmp_path)
    p = str(run_params(root, tmp_path, max_scenes=1))
    manifest = tmp_path / "dataset.json"
    assert cli.main(["data", "--params", p, "--out", str(manifest)]) == 0
    name = json.loads(manifest.read_text())["scenes"]["train"][0]
    for table in ("sample_data", "ego_pose", "sample_annotation"):
        (root / TRAINVAL / f"{table}.json").unlink()
    assert cli.main(["grids", "--params", p, "--dataset", str(manifest), "--scene", name,
                     "--out", str(tmp_path / "g.npz"), "--device", "cpu"]) == 0
    record = records.folder_of(manifest) / f"{name}.json"
    record.write_text(record.read_text().replace('"is_key_frame":[true', '"is_key_frame":[false'))
    proc = subprocess.run([str(ALLOGRID), "grids", "--params", p, "--dataset", str(manifest), "--scene", name,
                           "--out", str(tmp_path / "h.npz")], capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "sha256 differs from the dataset manifest's" in proc.stderr
    assert not (tmp_path / "h.npz").exists()
