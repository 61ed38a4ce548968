"""`dvc repro` after an edit runs what `snakemake` runs, with no manual step (micro profile).

DVC plans its per-scene and per-training stages from workflow/scenes.yaml, which its first
stage (`scenes`) keeps in step with params.yaml: after an edit that changes those lists, the
first `dvc repro` stops at that stage having rewritten the file, naming what changed, and the
same command run again runs exactly the jobs Snakemake plans for the same edit. Each case
starts from a copy of the uninterrupted Snakemake run (micro_project.copy_of_reference);
Snakemake's plan is read in a second copy, because Snakemake rewrites the file as it parses.
After DVC's run, Snakemake has nothing left to do (each stage recorded itself for it).
"""

from __future__ import annotations

import re
import shutil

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


def as_snakemake_job(stage: str) -> str:
    """DVC's stage name as micro_project.snakemake_planned names the same Snakemake job."""
    rule, _, item = stage.partition("@")
    if not item:
        return rule
    if rule == "grids" or rule == "grids_figure":
        return f"{rule}:scene={item}"
    if rule == "sequences":
        return f"{rule}:frame={item}"
    model, frame = item.rsplit("-", 1)
    key = "baseline" if rule == "evaluate_baseline" else "net"
    return f"{rule}:{key}={model}, frame={frame}"


def planned_by_snakemake(project, tmp_path, name: str, *targets: str) -> list[str]:
    twin = tmp_path / name
    shutil.copytree(project, twin, symlinks=True)
    return snakemake_planned(twin, *targets)


def repro_twice(project, *cmd: str) -> tuple[str, list[str]]:
    """The first run's refusal (its stderr) and the stages the second run ran."""
    first = run(list(cmd), project, check=False)
    assert first.returncode != 0, "DVC ran from lists that no longer match params.yaml"
    assert dvc_ran(first.stdout) == ["scenes"], "the check must stop the run before any other stage"
    return first.stderr, dvc_ran(run(list(cmd), project).stdout)


def assert_both_tools_done(project):
    assert snakemake_planned(project) == [], "a plain `dvc repro` must leave Snakemake nothing to do"
    assert dvc_changed(project) == []


@pytest.fixture
def project(tmp_path_factory):
    return copy_of_reference(tmp_path_factory, "dvc-plan")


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
