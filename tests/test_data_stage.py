"""`allogrid data`: the one data stage of both workflow front ends."""

import json

import yaml

from allogrid import cli
from synth_fixtures import tiny_params


def _write(tmp_path, params):
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(params))
    return path


def test_manifest_names_the_scenes_and_what_made_them(tmp_path):
    params = tiny_params(tmp_path / "synth")
    out = tmp_path / "dataset.json"
    assert cli.main(["data", "--params", str(_write(tmp_path, params)), "--out", str(out)]) == 0
    manifest = json.loads(out.read_text())
    assert manifest["scenes"] == {"train": ["synth-train-0000"], "test": ["synth-test-0000"]}
    # downstream stages depend on this file only: it must change when the data could
    assert manifest["made_with"]["params"]["synth"] == params["synth"]
    assert len(manifest["made_with"]["code_sha256"]) == 64


def test_download_source_without_archives_fails_clearly(tmp_path, capsys):
    params = tiny_params(tmp_path / "none")
    params["dataset"].update(source="nuscenes", version="v1.0-trainval", root=str(tmp_path / "none"))
    out = tmp_path / "dataset.json"
    assert cli.main(["data", "--params", str(_write(tmp_path, params)), "--out", str(out)]) == 2
    assert "download.archives" in capsys.readouterr().err
    assert not out.exists()
