"""What DVC users do with the workflow, end to end on the micro profile.

The project is a copy of the uninterrupted Snakemake run of tests/test_workflow_e2e.py
(micro_project.copy_of_reference), so these tests run beside that file's: DVC sees what
Snakemake made as up to date and reruns what a change affects. The other direction (what
DVC makes, recorded for Snakemake) and DVC's experiments are in
tests/test_workflow_dvc_handover.py, in a copy of their own. The tests share the copy and
run top to bottom.
"""

from __future__ import annotations

import json

import pytest
import yaml

from micro_project import (
    copy_of_reference,
    dvc_changed,
    dvc_ran,
    edited,
    get_param,
    run,
    set_param,
)

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    return copy_of_reference(tmp_path_factory, "dvc")


def test_dvc_sees_the_snakemake_run_as_up_to_date(project):
    """Snakemake's onsuccess handler recorded the run in dvc.lock (allogrid.workflow.record_in_dvc)."""
    assert (project / "dvc.lock").is_file()
    assert dvc_changed(project) == []
    # and recording it changed no time stamp that Snakemake compares
    out = run(["snakemake", "-n", "--cores", "2"], project)
    assert "Nothing to be done" in out.stdout + out.stderr


def test_dvc_one_model_alone(project):
    """One model's evaluation builds just what it needs (a forced dry run: all is up to date)."""
    ran = dvc_ran(run(["dvc", "repro", "--dry", "--force", "evaluate@predrnn-allo"], project).stdout)
    scenes = yaml.safe_load((project / "workflow/scenes.yaml").read_text())["scenes"]
    expected = ["scenes", "data", "lpips_weights", "sequences@allo", "train@predrnn-allo", "evaluate@predrnn-allo"]
    assert ran == sorted(expected + [f"grids@{s}" for s in scenes])


def test_dvc_repro_after_snakemake_runs_nothing(project):
    """What the Snakemake run made is not made again."""
    assert dvc_ran(run(["dvc", "repro"], project).stdout) == []
    out = run(["snakemake", "-n", "--cores", "2"], project)
    assert "Nothing to be done" in out.stdout + out.stderr
    run(["git", "add", "-A"], project)
    run(["git", "commit", "-qm", "dvc repro"], project)


def test_dvc_second_repro_does_nothing(project):
    assert dvc_ran(run(["dvc", "repro"], project).stdout) == []


def test_dvc_learning_rate_change_reruns_that_network_only(project):
    """Only the two PredRNN trainings are out of date; DVC reruns what depends on their
    models after them (their evaluations and the report), as tests/test_workflow_e2e.py's
    Snakemake test lists."""
    with edited(project, "models.predrnn.lr", lambda lr: lr * 2):
        changed = dvc_changed(project)
    # and the check of the lists DVC plans from, which declares the models block
    assert changed == sorted(["scenes"] + [f"train@predrnn-{f}" for f in get_param(project, "train.frames")])


def test_dvc_resolution_change_reruns_from_grids(project):
    old = get_param(project, "grids.resolution_m")
    set_param(project, "grids.resolution_m", old * 1.25)
    try:
        status = json.loads(run(["dvc", "status", "--json"], project).stdout)
    finally:
        set_param(project, "grids.resolution_m", old)
    changed = set(status)
    assert any(s.startswith("grids@") for s in changed)
    assert "data" not in changed and "lpips_weights" not in changed
