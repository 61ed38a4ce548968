"""What users do with the workflow, end to end on the micro profile (profiles/micro.yaml).

One project copy is built once per session (micro_project.reference_run): Snakemake runs
the whole study in it, then the tests change parameters and check what each front end
reruns. The order of the tests matters (they share the copy), so they run top to bottom.
The kill test (tests/test_workflow_kill.py) compares its end result with that first run,
and the DVC tests (tests/test_workflow_dvc.py) work in a copy of it, beside these.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from micro_project import (
    dvc_changed,
    edited,
    get_param,
    metrics_of,
    project_env,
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
    t0 = time.monotonic()
    out = run(["snakemake", "--cores", "2"], project)
    assert "Nothing to be done" in out.stdout + out.stderr
    assert time.monotonic() - t0 < 30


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
    with edited(project, "models.predrnn.lr", lambda lr: lr * 2):
        planned = snakemake_planned(project)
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
    # ...and that whole run was recorded for DVC too (the Snakefile's onsuccess handler)
    assert dvc_changed(project) == []
