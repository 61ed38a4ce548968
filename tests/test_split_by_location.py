"""`dataset.split: location` through `allogrid scenes` and `allogrid data`, on a nuScenes-shaped
dataroot whose logs lie in two locations: the train and test scenes are disjoint by
location, and a location the dataroot lacks is refused naming the ones it has."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from allogrid.data.synth.full_size import write_version
from allogrid.data.tables import scene_locations
from synth_fixtures import make_tiny_dataroot, tiny_params

ALLOGRID = Path(sys.executable).with_name("allogrid")
TRAINVAL, TEST = "v1.0-trainval", "v1.0-test"
BOSTON, ONENORTH = "boston-seaport", "singapore-onenorth"


@pytest.fixture(scope="module")
def dataroot(tmp_path_factory):
    """trainval: 4 scenes, test: 2, alternating between the two locations (the first of
    each with the synthetic scenes' sweeps, the rest metadata alone)."""
    tmp = tmp_path_factory.mktemp("locations")
    params = make_tiny_dataroot(tmp)
    synth_root, version = Path(params["dataset"]["root"]), params["dataset"]["version"]
    root = tmp / "nuscenes"
    write_version(synth_root, version, root, TRAINVAL, real_scenes=1, scenes=4, locations=[BOSTON, ONENORTH])
    write_version(synth_root, version, root, TEST, real_scenes=1, scenes=2, copy_from=1, locations=[BOSTON, ONENORTH])
    return root


def params_file(tmp_path: Path, root: Path, **dataset) -> Path:
    params = tiny_params(tmp_path / "unused")
    params["dataset"].update(source="nuscenes", root=str(root), version=TRAINVAL, test_version=TEST, **dataset)
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(params))
    return path


def allogrid(*args) -> subprocess.CompletedProcess:
    env = {**os.environ, "ALLOGRID_NO_PROGRESS": "1"}
    return subprocess.run([str(ALLOGRID), *map(str, args)], capture_output=True, text=True, env=env)


def refused(proc: subprocess.CompletedProcess, *fragments: str) -> None:
    assert proc.returncode == 2, f"exit {proc.returncode}:\n{proc.stderr[-3000:]}"
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    message = next(line for line in proc.stderr.splitlines() if ": error: " in line)
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"


def test_the_generator_writes_each_scenes_location(dataroot):
    trainval, test = scene_locations(dataroot, TRAINVAL), scene_locations(dataroot, TEST)
    assert list(trainval.values()) == [BOSTON, ONENORTH, BOSTON, ONENORTH]
    assert list(test.values()) == [BOSTON, ONENORTH]


def test_train_and_test_scenes_are_disjoint_by_location(dataroot, tmp_path):
    p = params_file(tmp_path, dataroot, split="location", test_locations=[ONENORTH])
    located = {**scene_locations(dataroot, TRAINVAL), **scene_locations(dataroot, TEST)}
    listed = {}
    for split in ("train", "test"):
        proc = allogrid("scenes", "--params", p, "--split", split)
        assert proc.returncode == 0, proc.stderr
        listed[split] = proc.stdout.split()
    assert {located[n] for n in listed["test"]} == {ONENORTH}
    assert {located[n] for n in listed["train"]} == {BOSTON}
    # every scene of both versions, each in one split: the test version's Boston scene trains
    assert sorted(listed["train"] + listed["test"]) == sorted(located)
    manifest = tmp_path / "resources" / "dataset.json"
    proc = allogrid("data", "--params", p, "--out", manifest)
    assert proc.returncode == 0, proc.stderr
    content = json.loads(manifest.read_text())
    assert content["scenes"] == listed
    assert sorted(content["scene_records"]["sha256"]) == sorted(located)
    assert content["made_with"]["params"]["dataset"]["test_locations"] == [ONENORTH]


def test_the_official_split_is_the_default(dataroot, tmp_path):
    proc = allogrid("scenes", "--params", params_file(tmp_path, dataroot), "--split", "test")
    assert proc.returncode == 0, proc.stderr
    # the devkit's 150 test scenes, from the parameters alone (the dataroot holds the first 2)
    names = proc.stdout.split()
    assert len(names) == 150 and names[:2] == list(scene_locations(dataroot, TEST))


def test_a_location_the_dataroot_lacks_is_named_with_the_ones_it_has(dataroot, tmp_path):
    p = params_file(tmp_path, dataroot, split="location", test_locations=["singapore-queenstown"])
    for command in (("scenes",), ("data", "--out", tmp_path / "dataset.json")):
        refused(allogrid(*command, "--params", p), "dataset.test_locations names ['singapore-queenstown']",
                f"its logs' locations are ['{BOSTON}', '{ONENORTH}']")
    assert not (tmp_path / "dataset.json").exists() and not (tmp_path / "scenes").exists()


def test_every_location_for_testing_or_none_is_refused(dataroot, tmp_path):
    refused(allogrid("scenes", "--params", params_file(tmp_path, dataroot, split="location",
                                                        test_locations=[BOSTON, ONENORTH])),
            "leave at least one for the training scenes")
    refused(allogrid("scenes", "--params", params_file(tmp_path, dataroot, split="location")),
            "dataset.test_locations is empty")
    refused(allogrid("scenes", "--params", params_file(tmp_path, dataroot, test_locations=[BOSTON])),
            "dataset.split is 'official'")


def test_a_synthetic_run_has_no_location_split(tmp_path):
    params = tiny_params(tmp_path / "synth")
    params["dataset"].update(split="location", test_locations=[BOSTON])
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(params))
    refused(allogrid("scenes", "--params", path), "dataset.split 'location' needs dataset.source nuscenes")


def test_a_location_split_before_the_data_names_what_to_run(tmp_path):
    p = params_file(tmp_path, tmp_path / "absent", split="location", test_locations=[BOSTON])
    refused(allogrid("scenes", "--params", p), "log.json, which does not exist yet", "allogrid data")
