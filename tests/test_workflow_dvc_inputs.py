"""`dvc repro` after a change of its inputs runs what `snakemake` runs (micro profile): one more
test scene (a new item in DVC's per-scene `foreach`) and an edit of a stage's code.

Each case starts from a copy of the uninterrupted Snakemake run (micro_project.copy_of_reference);
the edits of params.yaml's lists are in test_workflow_dvc_plan.py (the two files run on two
workers).
"""

from __future__ import annotations

import re

import pytest

from micro_project import (
    as_snakemake_job,
    copy_of_reference,
    dvc_changed,
    dvc_ran,
    get_param,
    planned_by_snakemake,
    repro_twice,
    run,
    set_param,
    snakemake_planned,
)

pytestmark = pytest.mark.slow


@pytest.fixture
def project(tmp_path_factory):
    return copy_of_reference(tmp_path_factory, "dvc-inputs")


def test_one_more_test_scene(project, tmp_path):
    """Run up to the sequences, the same grids and sequences in both tools; after them every
    stage Snakemake plans is due in DVC (running the trainings, evaluations and report would
    take minutes more)."""
    set_param(project, "synth.scenes_test", get_param(project, "synth.scenes_test") + 1)
    everything = planned_by_snakemake(project, tmp_path, "snakemake-all")
    expected = planned_by_snakemake(project, tmp_path, "snakemake", "resources/sequences/allo")
    refusal, ran = repro_twice(project, "dvc", "repro", "sequences@allo")
    assert "synth.scenes_test" in refusal and "1 added" in refusal and "run the same command again" in refusal
    # the data (its manifest lists the new scene), the grids of every scene (they read the
    # manifest), the allo sequences; and DVC's check of its lists, which in Snakemake no
    # job waits for
    scenes = get_param(project, "synth.scenes_train") + get_param(project, "synth.scenes_test")
    assert sorted(as_snakemake_job(s) for s in ran) == sorted(expected + ["scenes"])
    assert len([j for j in expected if j.startswith("grids:")]) == scenes
    assert "grids:scene=synth-test-0001" in expected and "sequences:frame=allo" in expected
    assert snakemake_planned(project, "resources/sequences/allo") == []
    # the ego sequences too; then every later stage whose inputs changed is due in DVC: the
    # jobs Snakemake plans after them, but Fig. 2, whose grid file (of the first test scene)
    # was rewritten with the same bytes (DVC compares bytes, Snakemake times)
    ran += dvc_ran(run(["dvc", "repro", "sequences@ego"], project).stdout)
    made_or_due = {as_snakemake_job(s) for s in ran + dvc_changed(project)}
    figure = {j for j in everything if j.startswith("grids_figure:")}
    assert set(everything) - figure | {"scenes"} == made_or_due - figure
    assert {"train:net=predrnn, frame=ego", "evaluate_baseline:baseline=persistence, frame=allo",
            "report"} <= made_or_due


def jobs_with_outputs(project) -> dict[str, list[str]]:
    """rule -> the first output of each of its jobs, from a forced dry run."""
    out = run(["snakemake", "-n", "--forceall", "--cores", "2"], project).stdout
    jobs: dict[str, list[str]] = {}
    for block in re.split(r"\n(?=\[[^\n]*\]\n(?:local)?rule )", out):
        rule = re.search(r"^(?:local)?rule (\w+):", block, re.M)
        output = re.search(r"^    output: ([^,\n]+)", block, re.M)
        if rule and output and rule.group(1) != "all":
            jobs.setdefault(rule.group(1), []).append(output.group(1).strip())
    return jobs


def test_an_edit_of_the_grid_filter_reruns_the_same_stages(project):
    """A stage's code is declared in both tools (allogrid.workflow.STAGE_CODE): the jobs an
    edit of src/allogrid/grids/ triggers itself are the stages DVC sees as changed. A dry run
    of one rule's jobs at a time (`--allowed-rules`, its outputs as targets) shows the jobs
    the edit triggers directly: other rules' outputs count as done, so nothing is planned
    only because an earlier job reruns (Snakemake's own cascade, not the edit's reach)."""
    jobs = jobs_with_outputs(project)
    source = project / "src/allogrid/grids/config.py"
    source.write_text(source.read_text() + "\n# an edit\n")
    direct = []
    for rule, outputs in sorted(jobs.items()):
        planned = snakemake_planned(project, "--allowed-rules", rule, "--", *outputs)
        direct += [job for job in planned if job.split(":")[0] == rule]
    # DVC's one Fig. 2 stage is Snakemake's job for the figure scene
    direct = sorted(job.split(":")[0] if job.startswith("grids_figure:") else job for job in direct)
    changed = sorted(as_snakemake_job(s) for s in dvc_changed(project))
    assert direct == changed
    scenes = get_param(project, "synth.scenes_train") + get_param(project, "synth.scenes_test")
    assert len([j for j in changed if j.startswith("grids:")]) == scenes
    assert "grid_accuracy" in changed and "grids_figure" in changed
