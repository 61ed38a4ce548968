"""Ctrl-C during a training leaves no model behind, and the next run makes it and what
depends on it (micro profile). In a copy of the uninterrupted run of
tests/test_workflow_e2e.py (micro_project.copy_of_reference), so that it runs beside that
file's tests instead of after them.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time

import pytest

from micro_project import copy_of_reference, dvc_changed, get_param, project_env, run, set_param

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    return copy_of_reference(tmp_path_factory, "interrupt")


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
    # the training repeated is the same bytes (model.pt and train.json): Snakemake has no
    # evaluation to redo, and DVC's record of the complete run still holds
    out = run(["snakemake", "--cores", "2"], project)
    assert "Nothing to be done" in out.stdout + out.stderr
    assert dvc_changed(project) == []
