"""DVC and Snakemake hand the study to each other, and DVC's experiments (micro profile).

In a copy of the uninterrupted Snakemake run of tests/test_workflow_e2e.py
(micro_project.copy_of_reference), as tests/test_workflow_dvc.py, beside it: a plain `dvc
repro` records what it ran for Snakemake (each stage as it ends); `dvc exp run` runs a
variant and `dvc exp show`, `dvc metrics diff` and `dvc plots diff` compare it with the
committed run. The tests share the copy and run top to bottom.
"""

from __future__ import annotations

import json

import pytest

from micro_project import (
    copy_of_reference,
    dvc_changed,
    dvc_ran,
    get_param,
    run,
    set_param,
    snakemake_planned,
)

pytestmark = pytest.mark.slow

@pytest.fixture(scope="module")
def project(tmp_path_factory):
    return copy_of_reference(tmp_path_factory, "dvc-handover")


def test_what_dvc_makes_is_recorded_for_snakemake(project):
    """The other direction: after a plain `dvc repro` (a report setting changed, so DVC runs
    the report alone), the stage has recorded its job for Snakemake as it ended
    (allogrid.workflow.record_in_snakemake), so neither tool has anything left to do."""
    # the new setting stays: the project is consistent in both tools afterwards, as the
    # tests below need it (going back would only repeat the round trip)
    set_param(project, "report.dpi", get_param(project, "report.dpi") + 10)
    assert dvc_ran(run(["dvc", "repro"], project).stdout) == ["report"]
    assert snakemake_planned(project) == [] and dvc_changed(project) == []


def _exp_metrics(rev: dict, path: str) -> dict:
    entry = rev["data"]["metrics"][path]
    assert "data" in entry, f"dvc exp show could not read {path} at {rev.get('name') or rev['rev']}: {entry}"
    return entry["data"]["metrics"]


def test_dvc_experiments_compare_variants(project):
    """docs/running.md's `dvc exp run -S ...` then `dvc exp show`, `dvc metrics diff`, `dvc plots diff`:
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
