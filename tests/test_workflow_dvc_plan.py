"""`dvc repro` after an edit runs what `snakemake` runs, with no manual step (micro profile).

DVC plans its per-scene and per-training stages from workflow/scenes.yaml, which its first
stage (`scenes`) keeps in step with params.yaml: after an edit that changes those lists, the
first `dvc repro` stops at that stage having rewritten the file, naming what changed, and the
same command run again runs exactly the jobs Snakemake plans for the same edit (one more scene
and an edit of a stage's code: test_workflow_dvc_inputs.py). Each case
starts from a copy of the uninterrupted Snakemake run (micro_project.copy_of_reference);
Snakemake's plan is read in a second copy, because Snakemake rewrites the file as it parses.
After DVC's run, Snakemake has nothing left to do (each stage recorded itself for it).
"""

from __future__ import annotations

import shutil

import pytest

from micro_project import (
    as_snakemake_job,
    assert_both_tools_done,
    copy_of_reference,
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
    return copy_of_reference(tmp_path_factory, "dvc-plan")


@pytest.mark.parametrize("key, change", [
    ("train.nets", lambda nets: nets[:-1]),
    ("train.frames", lambda frames: frames[:1]),
])
def test_fewer_networks_or_frames_rerun_the_report(project, tmp_path, key, change):
    set_param(project, key, change(get_param(project, key)))
    expected = planned_by_snakemake(project, tmp_path, "snakemake")
    refusal, ran = repro_twice(project, "dvc", "repro")
    assert key.split(".")[1] in refusal
    assert expected == ["report", "scenes"]
    assert sorted(as_snakemake_job(s) for s in ran) == expected
    assert_both_tools_done(project)


def test_dvc_exp_run_of_the_networks(project, tmp_path):
    nets = get_param(project, "train.nets")
    run(["git", "add", "-A"], project)
    run(["git", "commit", "-qm", "before the experiment", "--allow-empty"], project)
    value = "[" + ",".join(nets[:-1]) + "]"
    first = run(["dvc", "exp", "run", "-S", f"train.nets={value}"], project, check=False)
    assert first.returncode != 0 and "run the same command again" in first.stderr
    assert dvc_ran(first.stdout) == ["scenes"]
    assert get_param(project, "train.nets") == nets[:-1]
    set_param(project, "train.nets", nets)  # what Snakemake plans for the same edit, in a copy
    twin = tmp_path / "snakemake"
    shutil.copytree(project, twin, symlinks=True)
    set_param(twin, "train.nets", nets[:-1])
    expected = snakemake_planned(twin)
    ran = dvc_ran(run(["dvc", "exp", "run", "-S", f"train.nets={value}"], project).stdout)
    assert sorted(as_snakemake_job(s) for s in ran) == expected == ["report", "scenes"]
