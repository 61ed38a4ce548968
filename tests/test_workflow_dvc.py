"""What DVC users do with the workflow, end to end on the micro profile.

The project is a copy of the uninterrupted Snakemake run of tests/test_workflow_e2e.py
(micro_project.copy_of_reference), so these tests run beside that file's: DVC sees what
Snakemake made as up to date, reruns what a change affects, records for Snakemake what it
made, and runs experiments. The tests share the copy and run top to bottom.
"""

from __future__ import annotations

import json
import time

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
    snakemake_planned,
)

pytestmark = pytest.mark.slow

# what `make dvc-repro` sets for its `snakemake --touch`: dvc.lock is DVC's own and current
TOUCH_AFTER_DVC = {"ALLOGRID_DVC_LOCK_CURRENT": "1"}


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
    expected = ["data", "lpips_weights", "sequences@allo", "train@predrnn-allo", "evaluate@predrnn-allo"]
    assert ran == sorted(expected + [f"grids@{s}" for s in scenes])


def test_dvc_repro_after_snakemake_runs_nothing(project):
    """What the Snakemake run made is not made again."""
    assert dvc_ran(run(["dvc", "repro"], project).stdout) == []
    out = run(["snakemake", "-n", "--cores", "2"], project)
    assert "Nothing to be done" in out.stdout + out.stderr
    run(["git", "add", "-A"], project)
    run(["git", "commit", "-qm", "dvc repro"], project)


def test_dvc_second_repro_does_nothing(project):
    t0 = time.monotonic()
    out = run(["dvc", "repro"], project).stdout
    assert dvc_ran(out) == []
    assert time.monotonic() - t0 < 30


def test_dvc_learning_rate_change_reruns_that_network_only(project):
    """Only the two PredRNN trainings are out of date; DVC reruns what depends on their
    models after them (their evaluations and the report), as tests/test_workflow_e2e.py's
    Snakemake test lists."""
    with edited(project, "models.predrnn.lr", lambda lr: lr * 2):
        changed = dvc_changed(project)
    assert changed == sorted(f"train@predrnn-{f}" for f in get_param(project, "train.frames"))


def test_what_dvc_makes_is_recorded_for_snakemake(project):
    """The other direction: after `dvc repro` (a report setting changed, so DVC runs the
    report alone), `snakemake --touch` (as `make dvc-repro` runs it) records DVC's outputs for
    Snakemake without recomputing them, and neither tool has anything left to do."""
    old = get_param(project, "report.dpi")
    set_param(project, "report.dpi", old + 10)
    try:
        assert dvc_ran(run(["dvc", "repro"], project).stdout) == ["report"]
        assert snakemake_planned(project) == ["report"]  # without the touch, its params records are stale
        run(["snakemake", "--touch", "--cores", "1"], project, env_extra=TOUCH_AFTER_DVC)
        assert snakemake_planned(project) == [] and dvc_changed(project) == []
    finally:
        set_param(project, "report.dpi", old)
    run(["dvc", "repro"], project)  # back to the committed state (from the run cache)
    run(["snakemake", "--touch", "--cores", "1"], project, env_extra=TOUCH_AFTER_DVC)
    assert snakemake_planned(project) == [] and dvc_changed(project) == []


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


def _exp_metrics(rev: dict, path: str) -> dict:
    entry = rev["data"]["metrics"][path]
    assert "data" in entry, f"dvc exp show could not read {path} at {rev.get('name') or rev['rev']}: {entry}"
    return entry["data"]["metrics"]


def test_dvc_experiments_compare_variants(project):
    """README's `dvc exp run -S ...` then `dvc exp show`, `dvc metrics diff`, `dvc plots diff`:
    the metrics and curves of the committed run and of the experiment are both read (they
    are in DVC's cache, not in git, which ignores results/), and show what changed. One
    model's evaluation is the target, so the experiment reruns that stage alone."""
    threshold = get_param(project, "evaluate.static_threshold")
    run(["git", "add", "-A"], project)
    run(["git", "commit", "-qm", "state before experiments", "--allow-empty"], project)
    out = run(["dvc", "exp", "run", "-n", "strict-static", "-S", f"evaluate.static_threshold={threshold - 0.2}",
               "evaluate@predrnn-allo"], project).stdout
    assert dvc_ran(out) == ["evaluate@predrnn-allo"]
    shown = json.loads(run(["dvc", "exp", "show", "--json"], project).stdout)
    base = next(entry for entry in shown if entry["rev"] != "workspace")
    (exp,) = [rev for group in base["experiments"] for rev in group["revs"] if rev["name"] == "strict-static"]
    path = "results/metrics/predrnn_allo.json"
    before, after = _exp_metrics(base, path), _exp_metrics(exp, path)
    assert exp["data"]["params"]["params.yaml"]["data"]["evaluate"]["static_threshold"] == threshold - 0.2
    assert after["static_iou"]["mean"] != before["static_iou"]["mean"]
    assert after["mse"] == before["mse"]  # the threshold scores the static channel only
    diff = json.loads(run(["dvc", "metrics", "diff", "--json"], project).stdout)
    assert "metrics.static_iou.mean" in diff[path]
    plots = json.loads(run(["dvc", "plots", "diff", "--json"], project).stdout)
    assert not plots.get("errors"), plots["errors"]
    curves = plots["data"]["results/plots/horizon/predrnn_allo.csv"][0]["revisions"]
    assert sorted(curves) == ["HEAD", "workspace"]
