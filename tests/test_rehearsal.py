"""The paper-profile rehearsal (benchmarks/rehearse_paper.py) at a small count, through its
command line: it builds the project, runs every stage after the grids and prints each.

The grids are made coarse and the networks small so that it runs in about a minute; the
figures it prints are not looked at (a benchmark is never a timed test)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
STAGES = ["data", "grids (copies of computed files)", "lpips_weights", "sequences allo", "sequences ego",
          "train prednet allo", "evaluate_baseline persistence allo", "evaluate prednet allo", "report", "snakemake -n", "dvc status"]


def test_the_rehearsal_runs_every_stage_and_cleans_up(tmp_path, sdist):
    work = tmp_path / "project"
    cmd = [sys.executable, str(ROOT / "benchmarks" / "rehearse_paper.py"), "--scenes", "7", "--workdir", str(work),
           "--cache", str(tmp_path / "cache"), "--grid-sources", "2", "--grid-resolution", "2.0",
           "--grid-particles", "5000", "--train-steps", "1", "--nets", "prednet", "--frames", "allo",
           "--baselines", "persistence",
           "--set", "models.prednet.input_size=32", "--set", "models.prednet.channels=[4, 8, 16]",
           "--set", "evaluate.bootstrap_samples=10", "--lpips-sdist", str(sdist)]
    env = {**os.environ, "ALLOGRID_NO_PROGRESS": "1",
           "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT / "src"), os.environ.get("PYTHONPATH")]))}
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    out = proc.stdout
    assert "REHEARSAL of the paper profile (not results): 7 scenes = 6 train + 1 test" in out
    summary = out.split("SUMMARY (rehearsal, not results)", 1)[1].splitlines()
    printed = {line[:38].strip() for line in summary if line.strip()}
    assert [s for s in STAGES if s not in printed] == []
    # the second grid source pauses 1 s in its chain: the training scenes given its copy (3 of
    # 6) lose the window across it, and the sequences stage's counts, printed, say so
    counts = re.search(r"allo: train (\d+) windows of 6 scenes \(the paper: 4,250\), (\d+) dropped at a gap", out)
    assert counts is not None, out[-3000:]
    assert int(counts.group(2)) == 3 and int(counts.group(1)) > 0
    assert not work.exists()  # removed without --keep


@pytest.mark.parametrize("options, message", [
    (["--train-scenes", "3"], "--train-scenes and --test-scenes go together"),
    (["--train-scenes", "850", "--test-scenes", "150"], "that is --scenes 1000"),
    (["--train-scenes", "3", "--test-scenes", "151"], "1-850 and 1-150"),
    (["--sequence-frames", "allo", "--frames", "ego"], "--frames ego: not among --sequence-frames allo"),
    (["--nets", "predrnn", "--eval-net", "prednet"], "--eval-net prednet is not among --nets predrnn"),
])
def test_the_rehearsal_refuses_options_that_do_not_fit_before_any_work(tmp_path, options, message):
    work = tmp_path / "project"
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "rehearse_paper.py"), "--workdir", str(work),
                           "--cache", str(tmp_path / "cache"), *options], capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0 and message in proc.stderr, proc.stderr[-2000:]
    assert not work.exists() and not (tmp_path / "cache").exists()
