"""What users do with the workflow, end to end on the micro profile (params/micro.yaml).

One project copy is built once per session (micro_project.reference_run): Snakemake runs
the whole study in it, then the tests change parameters and check what each front end
reruns. The order of the tests matters (they share the copy), so they run top to bottom.
The kill test (tests/test_workflow_kill.py) compares its end result with that first run,
and the DVC tests (tests/test_workflow_dvc.py) and the interruption test
(tests/test_workflow_interrupt.py) work in copies of it, beside these.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from micro_project import (
    dvc_changed,
    edited,
    get_param,
    metrics_of,
    reference_run,
    run,
    set_param,
    snakemake_planned,
)

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow

@pytest.fixture(scope="module")
def project(tmp_path_factory):
    return reference_run(tmp_path_factory)[0]


def test_snakemake_reproduces_everything(tmp_path_factory):
    project, reference, elapsed = reference_run(tmp_path_factory)
    if elapsed is not None:
        print(f"micro profile, snakemake --cores 2: {elapsed:.0f} s")
    assert reference == metrics_of(project)
    table = (project / "results/table.md").read_text()
    for net in get_param(project, "train.nets"):
        assert (project / f"results/metrics/{net}_allo.json").is_file()
    assert "persistence" in table.lower()
    assert json.loads((project / "results/metrics.json").read_text())


def test_snakemake_second_run_does_nothing(project):
    out = run(["snakemake", "--cores", "2"], project)
    assert "Nothing to be done" in out.stdout + out.stderr


def test_the_html_report_holds_table_i_the_figures_and_the_animations(project, tmp_path):
    """`snakemake --report` bundles what the report rule declares: Table I, the plots, Fig. 4's
    panels and each animation as the page that holds it (the report shows a page in place)."""
    report = tmp_path / "report.html"
    run(["snakemake", "--cores", "1", "--report", str(report)], project)
    text = report.read_text()
    for name in ("table.md", "fig3.png", "fig4_ego_0.png", "anim_ego_0.html", "anim_allo_0.html"):
        assert name in text, name
    assert "Fig. 4 and animations" in text


# Edits of params.yaml that decide only how or where a job runs, and
# for which neither tool may rerun anything. They are made together, which costs one dry
# run of each tool instead of one per edit; the reruns of several edits are the union of
# each one's, so an empty answer for all of them is an empty answer for each.
RUN_ONLY_EDITS = {
    "train.threads": lambda v: 1,
    "train.device": lambda v: "cpu",
    "train.checkpoint_steps": lambda v: 2,
    # the table follows Table I's order, whatever the order of train.nets
    "train.nets": lambda v: v[::-1],
    "evaluate.device": lambda v: "cpu",
}


def test_run_only_edits_rerun_nothing(project):
    old = {key: get_param(project, key) for key in RUN_ONLY_EDITS}
    for key, change in RUN_ONLY_EDITS.items():
        set_param(project, key, change(old[key]))
    try:
        planned, changed = snakemake_planned(project), dvc_changed(project)
    finally:
        for key, value in old.items():
            set_param(project, key, value)
    assert planned == [], f"snakemake -n after editing {sorted(RUN_ONLY_EDITS)}"
    # DVC compares train.nets in order: its check of the lists it plans from reruns (and
    # writes the same stamp, so nothing after it does)
    assert changed == ["scenes"], f"dvc status after editing {sorted(RUN_ONLY_EDITS)}"


def test_no_baselines_reruns_the_report_alone(project):
    with edited(project, "evaluate.baselines", lambda v: []):
        planned, changed = snakemake_planned(project), dvc_changed(project)
    assert planned == ["report"]
    assert changed == ["report"]


def test_a_network_left_out_reruns_the_report_alone(project):
    """Membership of train.nets does change the table: both tools rebuild the report (and
    rerun the check of DVC's lists, which Snakemake's parse has already rewritten)."""
    nets = get_param(project, "train.nets")
    set_param(project, "train.nets", nets[:-1])
    try:
        planned, changed = snakemake_planned(project), dvc_changed(project)
    finally:
        set_param(project, "train.nets", nets)
    assert planned == ["report", "scenes"]
    assert changed == ["report", "scenes"]
    snakemake_planned(project)  # back in step
    assert dvc_changed(project) == []


def test_snakemake_learning_rate_change_reruns_that_network_only(project):
    with edited(project, "models.predrnn.lr", lambda lr: lr * 2):
        planned = snakemake_planned(project)
    frames = get_param(project, "train.frames")
    expected = sorted(
        [f"train:net=predrnn, frame={f}" for f in frames]
        + [f"evaluate:net=predrnn, frame={f}" for f in frames]
        + ["report", "scenes"]  # the check of DVC's lists declares the models block
    )
    assert planned == expected


def test_snakemake_resolution_change_reruns_from_grids(project):
    old = get_param(project, "grids.resolution_m")
    set_param(project, "grids.resolution_m", old * 1.25)
    try:
        planned = snakemake_planned(project)
    finally:
        set_param(project, "grids.resolution_m", old)
    rules = {job.split(":")[0] for job in planned}
    assert {"grids", "sequences", "train", "evaluate", "evaluate_baseline", "report"} <= rules
    assert "data" not in rules and "lpips_weights" not in rules


def test_snakemake_one_model_alone(project):
    planned = snakemake_planned(project, "results/metrics/predrnn_allo.json", force=True)
    rules = [job.split(":")[0] for job in planned]
    assert "evaluate:net=predrnn, frame=allo" in planned
    assert "train:net=predrnn, frame=allo" in planned
    assert not [j for j in planned if "ego" in j.split(":", 1)[-1]]
    assert rules.count("train") == 1 and "report" not in rules
