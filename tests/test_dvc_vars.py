"""workflow/scenes.yaml where DVC runs an experiment in a copy of the project.

`dvc exp run --temp` and `dvc exp run --queue` run in a copy under .dvc/tmp/exps/, while an
editable install (`make env`) imports allogrid from the project itself. The vars file must
render the same there (each network's file relative to the copy), or the `scenes` stage
would refuse every such experiment that reruns it; and when the file is out of step, the
refusal must say what works, since the copy and its rewritten file are dropped.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from allogrid import cli
from allogrid.params import load
from allogrid.workflow import network_source

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def params():
    return load([str(ROOT / "params.yaml")])


def test_a_copy_of_the_project_names_its_own_network_file(params, tmp_path, monkeypatch):
    copy = tmp_path / ".dvc" / "tmp" / "exps" / "tmp1234"
    (copy / "src/allogrid/models").mkdir(parents=True)
    monkeypatch.chdir(copy)
    imported = network_source(params, "prednet")
    assert Path(imported).is_absolute(), "the import finds this checkout's file, outside the copy"
    shutil.copy(imported, copy / "src/allogrid/models/prednet.py")
    assert network_source(params, "prednet") == "src/allogrid/models/prednet.py"


@pytest.mark.parametrize("folder, advice", [
    ("project", "run the same command again"),
    (".dvc/tmp/exps/tmp1234", "allogrid scenes --write workflow/scenes.yaml"),
])
def test_an_out_of_step_vars_file_is_refused_with_what_works_there(tmp_path, monkeypatch, capsys, folder, advice):
    where = tmp_path / folder
    (where / "workflow").mkdir(parents=True)
    shutil.copy(ROOT / "params.yaml", where / "params.yaml")
    (where / "workflow/scenes.yaml").write_text("scenes: []\n")
    monkeypatch.chdir(where)
    argv = ["scenes", "--params", "params.yaml", "--sync", "workflow/scenes.yaml", "--out", "in-step.txt"]
    assert cli.main(argv) == 2
    refusal = capsys.readouterr().err
    assert "scenes (" in refusal and advice in refusal
    assert not (where / "in-step.txt").exists()
    assert cli.main(argv) == 0, "the file was rewritten: the same command passes"
    assert (where / "in-step.txt").is_file()
