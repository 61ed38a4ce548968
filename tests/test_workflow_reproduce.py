"""`allogrid reproduce` alone, with a stand-in for Snakemake that logs how it was called.

The end-to-end kill test (tests/test_workflow_e2e.py) runs the real thing; these check the
decisions it makes about Snakemake's lock, in a few milliseconds.
"""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
from pathlib import Path

import pytest

from allogrid.errors import AllogridError
from allogrid.workflow import RUN_LOCK, RUN_MARKER, record_in_dvc, reproduce


@pytest.fixture
def fake(tmp_path):
    """A `snakemake` that appends its arguments to calls.txt and exits with $FAKE_EXIT."""
    script = tmp_path / "snakemake"
    script.write_text(f"#!{sys.executable}\nimport os, sys\n"
                      "open('calls.txt', 'a').write(' '.join(sys.argv[1:]) + '\\n')\n"
                      "code = int(os.environ.get('FAKE_EXIT', '0'))\n"
                      "os.kill(os.getpid(), 9) if code == -9 else sys.exit(code)\n")
    script.chmod(0o755)
    work = tmp_path / "work"
    work.mkdir()
    return work, str(script)


def calls(work: Path) -> list[str]:
    return (work / "calls.txt").read_text().splitlines()


def test_a_clean_start_runs_snakemake_once_and_leaves_no_marker(fake):
    work, snakemake = fake
    assert reproduce(["--cores", "2"], work, snakemake) == 0
    assert calls(work) == ["--cores 2"]
    assert not (work / RUN_MARKER).exists()


def test_after_a_killed_run_its_lock_is_removed_first(fake, monkeypatch):
    work, snakemake = fake
    monkeypatch.setenv("FAKE_EXIT", "-9")  # Snakemake itself killed: its lock stays
    assert reproduce(["--cores", "2"], work, snakemake) == -9
    assert (work / RUN_MARKER).exists()
    monkeypatch.setenv("FAKE_EXIT", "0")
    assert reproduce(["--cores", "2"], work, snakemake) == 0
    assert calls(work) == ["--cores 2", "--unlock", "--cores 2"]
    assert not (work / RUN_MARKER).exists()


def test_a_failed_run_is_not_taken_for_a_killed_one(fake, monkeypatch):
    """Snakemake that ends with an error removed its lock itself: nothing to unlock."""
    work, snakemake = fake
    monkeypatch.setenv("FAKE_EXIT", "1")
    assert reproduce(["--cores", "2"], work, snakemake) == 1
    monkeypatch.setenv("FAKE_EXIT", "0")
    reproduce(["--cores", "2"], work, snakemake)
    assert "--unlock" not in calls(work)


def test_a_live_run_is_never_unlocked(fake):
    """While another reproduce holds the kernel lock, a second one refuses and touches nothing."""
    work, snakemake = fake
    (work / ".snakemake").mkdir()
    (work / RUN_MARKER).write_text("12345\n")  # the live run's marker
    holder = subprocess.Popen([sys.executable, "-c",
                               "import fcntl, sys, time; f = open(sys.argv[1], 'a+'); "
                               "fcntl.flock(f, fcntl.LOCK_EX); print('held', flush=True); time.sleep(60)",
                               str(work / RUN_LOCK)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(AllogridError, match="another `allogrid reproduce`"):
            reproduce(["--cores", "2"], work, snakemake)
    finally:
        holder.kill()
        holder.wait()
    assert not (work / "calls.txt").exists()
    # once it is gone (killed: the kernel dropped its lock), the next run cleans up after it
    with open(work / RUN_LOCK) as f:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)  # free again
        fcntl.flock(f, fcntl.LOCK_UN)
    assert reproduce(["--cores", "2"], work, snakemake) == 0
    assert calls(work) == ["--unlock", "--cores 2"]
    assert os.path.exists(work / RUN_LOCK)


def test_a_touch_after_dvc_repro_does_not_commit_again(tmp_path, monkeypatch):
    """A stage that DVC ran sets ALLOGRID_DVC_LOCK_CURRENT for its `snakemake --touch`
    (allogrid.workflow.record_in_snakemake): the onsuccess handler then leaves dvc.lock (DVC's own, current) alone and runs nothing;
    without it the same call checks the scene list and commits."""
    (tmp_path / ".dvc").mkdir()
    ran = []
    monkeypatch.setattr(subprocess, "run", lambda cmd, **kw: ran.append(cmd[:2]) or subprocess.CompletedProcess(cmd, 0))
    monkeypatch.setenv("ALLOGRID_DVC_LOCK_CURRENT", "1")
    assert record_in_dvc(str(tmp_path), dvc=sys.executable) is False and ran == []
    monkeypatch.delenv("ALLOGRID_DVC_LOCK_CURRENT")
    assert record_in_dvc(str(tmp_path), dvc=sys.executable) is True
    assert ran == [["allogrid", "scenes"], [sys.executable, "commit"]]
