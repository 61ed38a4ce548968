"""After a SIGKILL at any point of a run, the documented command continues it, and the end
result equals an uninterrupted run's (micro profile). Its own project copy: the kills run
beside tests/test_workflow_e2e.py, which makes the uninterrupted run they are compared with.

The killed run is the micro DAG with one network on both frames and one baseline: every
kind of job (data, grids, Fig. 2, sequences, training, evaluation, report) is in it, and
the restarts cost less than with all six models (whose whole DAG the end-to-end file runs).
A model's results do not depend on which other models a run holds (tests/test_workflow_e2e.py
checks that the membership of train.nets reruns the report alone), so its metrics equal
those of the uninterrupted run's same models.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest

from micro_project import make_project, metrics_of, project_env, reference_run, run, set_param

pytestmark = pytest.mark.slow


def _reproduce_until(project: Path, started, what: str) -> None:
    """Start the documented command (`make reproduce` runs it), SIGKILL its process group
    as soon as ``started()`` holds."""
    proc = subprocess.Popen(["allogrid", "reproduce", "--cores", "2"], cwd=project, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, env=project_env(project))
    deadline = time.monotonic() + 600
    while not started() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    assert proc.poll() is None, f"the run ended (exit {proc.returncode}) before the kill during {what}"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL, f"the run ended before the kill during {what}"


def test_kill_at_any_point_then_the_documented_command_continues(tmp_path_factory):
    """SIGKILL during data, grids, Fig. 2, a training (mid-epoch) and an evaluation; each time
    the same command continues, and the end result equals the uninterrupted run's."""
    killed = make_project(tmp_path_factory.mktemp("killed"))
    set_param(killed, "train.nets", ["predrnn"])
    set_param(killed, "evaluate.baselines", ["persistence"])
    # DVC's view of the network set, as `make reproduce` writes it: without it the completed
    # run's onsuccess handler would find workflow/scenes.yaml stale and record nothing in DVC
    run(["allogrid", "scenes", "--write", "workflow/scenes.yaml"], killed)
    set_param(killed, "train.checkpoint_steps", 1)  # changes no result: resume is exact
    checkpoints: list[Path] = []

    def training_mid_epoch() -> bool:
        # either PredRNN training (3 steps an epoch in micro), whichever writes its first
        # mid-epoch checkpoint first (Snakemake picks the order)
        checkpoints[:] = sorted((killed / "results/models").glob("predrnn_*/checkpoint.pt"))
        return bool(checkpoints)

    # training right after the grids: no training can have run yet (they need every grid and
    # the sequences), whereas Fig. 2 may be scheduled after the trainings
    points = {
        "data": lambda: (killed / "logs/data.log").exists(),
        "grids": lambda: any((killed / "logs/grids").glob("*.log")),
        "train": training_mid_epoch,  # the first of its steps is done
        "grids_figure": lambda: any((killed / "logs/grids_figure").glob("*.log")),
        "evaluate": lambda: any((killed / "logs/evaluate").glob("*.log")),
    }
    # each run rewrites a job's log, and a training resumed in one run may be killed again in
    # the next (the machine is shared with the other test workers): read the logs after each
    resumed: set[tuple[str, int]] = set()

    def read_resumes() -> None:
        for log in (killed / "logs/train").glob("*.log"):
            found = re.findall(r"resuming (\w+) from .* \(epoch 0, step (\d+)\)", log.read_text())
            resumed.update((name, int(step)) for name, step in found)

    for what, started in points.items():
        _reproduce_until(killed, started, what)
        read_resumes()
    out = run(["allogrid", "reproduce", "--cores", "2"], killed)
    assert "LockException" not in out.stdout + out.stderr
    read_resumes()
    model = checkpoints[0].parent.name  # e.g. predrnn_allo
    assert any(name == model and 0 < step < 3 for name, step in resumed), f"training resumed mid-epoch: {resumed}"
    # the uninterrupted run: tests/test_workflow_e2e.py's, made meanwhile on another worker
    # (or here, where that file is not in the session)
    metrics = metrics_of(killed)
    assert sorted(metrics) == [f"{m}_{f}.json" for m in ("persistence", "predrnn") for f in ("allo", "ego")]
    reference = reference_run(tmp_path_factory)[1]
    assert metrics == {name: reference[name] for name in metrics}
    out = run(["snakemake", "-n", "--cores", "2"], killed)
    assert "Nothing to be done" in out.stdout + out.stderr
