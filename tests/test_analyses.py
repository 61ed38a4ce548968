"""The analyses behind the docs' figures, as commands, on a copy of the micro reference run."""

from __future__ import annotations

import json
import re

import pytest

from allogrid import cli
from allogrid.errors import AllogridError
from micro_project import copy_of_reference

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    return copy_of_reference(tmp_path_factory, "analyses")


def _run(project, capsys, *argv):
    assert cli.main([argv[0], "--params", str(project / "params.yaml"), "--sequences",
                     str(project / "resources/sequences"), *argv[1:]]) == 0
    return capsys.readouterr().out


def test_error_budget_and_spread_sweep_agree_on_the_spread_base(project, capsys):
    budget = _run(project, capsys, "error-budget", "--models", str(project / "results/models"), "--frame", "allo")
    rows = dict(re.findall(r"^\| (\w+) \| [\d.]+ \| [\d.]+ \| ([\d.]+) \[", budget, re.M))
    assert rows["persistence"] == "1.000"
    assert {"cv", "extrapolation", "extrapolation_spread", "prednet", "predrnn", "lmc"} <= set(rows)
    spread = _run(project, capsys, "extrapolation-spread", "--frame", "allo", "--spreads", "0.06", "--decays", "1")
    # the micro profile's evaluate.extrapolation_spread_px is 0.06: the same predictor, scored twice
    test_part = spread.split("test:")[1]
    swept = float(re.search(r"MSE / persistence's ([\d.]+)", test_part).group(1))
    assert f"{swept:.3f}" == rows["extrapolation_spread"]


def test_train_fit_scores_every_network_against_its_base(project, capsys):
    out = _run(project, capsys, "train-fit", "--models", str(project / "results/models"), "--frame", "ego")
    assert [m.group(1) for m in re.finditer(r"^\| (\w+) \((\w+), \d+ training windows\)", out, re.M)] == [
        "prednet", "predrnn", "lmc"]


def test_ablation_trains_a_variant_and_scores_it(project, capsys, tmp_path):
    work = tmp_path / "work"
    out = _run(project, capsys, "ablate", "--work", str(work), "--variant", 'fast={"models.predrnn.lr": 0.003}',
               "--nets", "predrnn", "--frames", "allo", "--jobs", "1")
    figures = json.loads((work / "ablation.json").read_text())
    assert [(r["variant"], r["net"], r["frame"]) for r in figures["rows"]] == [("fast", "predrnn", "allo")]
    assert figures["rows"][0]["steps"] > 0 and 0 < figures["rows"][0]["mse_rel_persistence"] < 10
    assert "| fast | predrnn | allo |" in out
    # the variant's own parameters trained it
    record = json.loads((work / "fast/predrnn_allo/train.json").read_text())
    assert record["config"]["lr"] == 0.003


def test_a_folder_without_its_horizon_is_refused(tmp_path):
    from allogrid.analysis.run_files import SequencesFolder
    from allogrid.models.toy import write_toy_sequences

    write_toy_sequences(tmp_path / "allo", n=2, frames=6, size=16)
    with pytest.raises(AllogridError, match="needs `sizes` and the grids' frames_in and frames_out"):
        SequencesFolder.open(tmp_path, "allo")


def test_a_variant_key_the_params_lack_is_named(project):
    from allogrid.analysis.ablation import override
    from allogrid.params import load

    with pytest.raises(AllogridError, match="models.nope.lr"):
        override(load(project / "params.yaml"), {"models.nope.lr": 1.0})
