"""What users do with the workflow, end to end on the micro profile (profiles/micro.yaml).

One project copy is built once per session (micro_project.reference_run): Snakemake runs
the whole study in it, then the tests change parameters and check what each front end
reruns. The order of the tests matters (they share the copy), so they run top to bottom.
The kill test (tests/test_workflow_kill.py) compares its end result with that first run.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml

from micro_project import get_param, metrics_of, project_env, reference_run, run, set_param

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow

def snakemake_planned(project: Path, *targets: str, force: bool = False) -> list[str]:
    """Jobs a dry run would execute, as `rule` or `rule:wildcards` strings."""
    args = ["snakemake", "-n", "--cores", "2", *targets] + (["--forceall"] if force else [])
    out = run(args, project).stdout
    jobs = []
    for block in re.split(r"\n(?=\[[^\n]*\]\n(?:local)?rule )", out):
        m = re.search(r"^(?:local)?rule (\w+):", block, re.M)
        if not m or m.group(1) == "all":
            continue
        wc = re.search(r"^    wildcards: (.*)$", block, re.M)
        jobs.append(m.group(1) + (f":{wc.group(1)}" if wc else ""))
    return sorted(jobs)


def dvc_ran(output: str) -> list[str]:
    return sorted(set(re.findall(r"Running stage '([^']+)'", output)))


def dvc_changed(project: Path) -> list[str]:
    """Stages `dvc status` reports as changed."""
    return sorted(json.loads(run(["dvc", "status", "--json"], project).stdout or "{}"))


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
    t0 = time.monotonic()
    out = run(["snakemake", "--cores", "2"], project)
    assert "Nothing to be done" in out.stdout + out.stderr
    assert time.monotonic() - t0 < 30


def test_dvc_sees_the_snakemake_run_as_up_to_date(project):
    """Snakemake's onsuccess handler recorded the run in dvc.lock (allogrid.workflow.record_in_dvc)."""
    assert (project / "dvc.lock").is_file()
    assert dvc_changed(project) == []
    # and recording it changed no time stamp that Snakemake compares
    out = run(["snakemake", "-n", "--cores", "2"], project)
    assert "Nothing to be done" in out.stdout + out.stderr


# The table: an edit of params.yaml, and what each tool must rerun for it.
EDITS = {
    "train.threads 0 -> 1": ("train.threads", lambda v: 1, [], []),
    "train.device auto -> cpu": ("train.device", lambda v: "cpu", [], []),
    "train.checkpoint_steps 0 -> 2": ("train.checkpoint_steps", lambda v: 2, [], []),
    # the table follows Table I's order, whatever the order of train.nets
    "order of train.nets": ("train.nets", lambda v: v[::-1], [], []),
    "evaluate.baselines: []": ("evaluate.baselines", lambda v: [], ["report"], ["report"]),
    "evaluate.device auto -> cpu": ("evaluate.device", lambda v: "cpu", [], []),
}


@pytest.mark.parametrize("edit", list(EDITS))
def test_run_only_edits_rerun_what_they_change(project, edit):
    key, change, snakemake_jobs, dvc_stages = EDITS[edit]
    old = get_param(project, key)
    set_param(project, key, change(old))
    try:
        planned, changed = snakemake_planned(project), dvc_changed(project)
    finally:
        set_param(project, key, old)
    assert planned == snakemake_jobs, f"snakemake -n after {edit}"
    assert changed == dvc_stages, f"dvc status after {edit}"


def test_a_network_left_out_reruns_the_report_alone(project):
    """Membership of train.nets does change the table: both tools rebuild the report (DVC
    once workflow/scenes.yaml is regenerated, as `make dvc-repro` and `make reproduce` do)."""
    nets = get_param(project, "train.nets")
    set_param(project, "train.nets", nets[:-1])
    try:
        run(["allogrid", "scenes", "--write", "workflow/scenes.yaml"], project)
        planned, changed = snakemake_planned(project), dvc_changed(project)
    finally:
        set_param(project, "train.nets", nets)
        run(["allogrid", "scenes", "--write", "workflow/scenes.yaml"], project)
    assert planned == ["report"]
    assert changed == ["report"]
    assert dvc_changed(project) == []


def test_snakemake_learning_rate_change_reruns_that_network_only(project):
    old = get_param(project, "models.predrnn.lr")
    set_param(project, "models.predrnn.lr", old * 2)
    try:
        planned = snakemake_planned(project)
    finally:
        set_param(project, "models.predrnn.lr", old)
    frames = get_param(project, "train.frames")
    expected = sorted(
        [f"train:net=predrnn, frame={f}" for f in frames]
        + [f"evaluate:net=predrnn, frame={f}" for f in frames]
        + ["report"]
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


def test_snakemake_interrupted_training_leaves_nothing_complete(project):
    model = project / "results/models/lmc_allo/model.pt"
    model.unlink()
    log = project / "logs/train/lmc_allo.log"
    # the complete run's log already says "training lmc": without it gone, the wait below
    # could end (and the Ctrl-C come) before this run's training has started
    log.unlink(missing_ok=True)
    # the micro training is one step (about a second after its first log line): with the
    # test workers sharing the cores, the Ctrl-C could come after it. Many epochs for the
    # interrupted run leave no doubt that it comes during the training.
    epochs = get_param(project, "models.lmc.epochs")
    set_param(project, "models.lmc.epochs", 1000)
    proc = subprocess.Popen(
        ["snakemake", "--cores", "1", str(model.relative_to(project))], cwd=project,
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
        env=project_env(project),
    )
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and "training lmc" not in (log.read_text() if log.exists() else ""):
            time.sleep(0.1)
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C while the network trains
        proc.wait(timeout=60)
    finally:
        set_param(project, "models.lmc.epochs", epochs)
        if proc.poll() is None:  # the Ctrl-C failed: no 1000-epoch training left behind
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode != 0
    assert not model.exists(), "an interrupted training must not leave model.pt"
    # Snakemake removes the interrupted job's outputs, and with them their emptied folder
    leftovers = [p for p in model.parent.iterdir() if ".partial-" in p.name] if model.parent.exists() else []
    assert not leftovers
    run(["snakemake", "--cores", "2", str(model.relative_to(project))], project)
    assert model.is_file()
    run(["snakemake", "--cores", "2"], project)  # the newer model reruns its evaluation and the report


def test_dvc_one_model_alone(project):
    """One model's evaluation builds just what it needs (a forced dry run: all is up to date)."""
    ran = dvc_ran(run(["dvc", "repro", "--dry", "--force", "evaluate@predrnn-allo"], project).stdout)
    scenes = yaml.safe_load((project / "workflow/scenes.yaml").read_text())["scenes"]
    expected = ["data", "lpips_weights", "sequences@allo", "train@predrnn-allo", "evaluate@predrnn-allo"]
    assert ran == sorted(expected + [f"grids@{s}" for s in scenes])


def test_dvc_repro_after_snakemake_runs_nothing(project):
    """The retrained lmc_allo and the whole run after it were recorded for DVC too."""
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
    models after them (their evaluations and the report), as the Snakemake test above lists."""
    old = get_param(project, "models.predrnn.lr")
    set_param(project, "models.predrnn.lr", old * 2)
    try:
        changed = dvc_changed(project)
    finally:
        set_param(project, "models.predrnn.lr", old)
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
        run(["snakemake", "--touch", "--cores", "1"], project)
        assert snakemake_planned(project) == [] and dvc_changed(project) == []
    finally:
        set_param(project, "report.dpi", old)
    run(["dvc", "repro"], project)  # back to the committed state (from the run cache)
    run(["snakemake", "--touch", "--cores", "1"], project)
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


def test_dvc_experiments_compare_variants(project):
    lr = get_param(project, "models.prednet.lr")
    run(["git", "add", "-A"], project)
    run(["git", "commit", "-qm", "state before experiments", "--allow-empty"], project)
    run(["dvc", "exp", "run", "-n", "fast-prednet", "-S", f"models.prednet.lr={lr * 3}"], project)
    shown = run(["dvc", "exp", "show", "--json"], project).stdout
    assert "fast-prednet" in shown
