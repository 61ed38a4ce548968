"""The committed dvc.lock and the README's results come from a run of the committed code.

A code change that a stage depends on must be followed by a release run (`make reproduce`,
then `make readme`, committing dvc.lock, README.md and docs/results.md), or these fail: a
lock whose code hashes are not the code's makes `dvc status` on a fresh clone list every
stage as modified, and a README table of older code is not this code's result.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _git(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True)


def _code_paths() -> list[str]:
    """Every path a stage declares as its code (allogrid.workflow.STAGE_CODE), and the
    networks' own files."""
    from allogrid.params import load
    from allogrid.workflow import STAGE_CODE, network_source

    params = load([str(ROOT / "params.yaml")])
    nets = [network_source(params, net) for net in params["train"]["nets"]]
    return sorted({p for paths in STAGE_CODE.values() for p in paths} | set(nets))


@pytest.mark.skipif(shutil.which("dvc") is None, reason="dvc not installed")
def test_dvc_lock_holds_the_code_of_this_commit():
    if not (ROOT / ".dvc").is_dir() or not (ROOT / "dvc.lock").is_file():
        pytest.skip("no DVC project here")
    out = subprocess.run(["dvc", "status", "--json"], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    stale = {}
    for stage, entries in json.loads(out.stdout or "{}").items():
        for entry in entries:
            if not isinstance(entry, dict):
                continue
            changed = entry.get("changed deps", {})
            code = sorted(path for path, state in changed.items() if path.startswith("src/"))
            if code:
                stale[stage] = code
    assert stale == {}, (
        "dvc.lock was written by a run of other code than this commit's (the stages and the code they "
        f"depend on: {stale}); make a release run (make reproduce, make readme) and commit dvc.lock with "
        "README.md and docs/results.md")


def test_readme_results_come_from_this_code():
    if _git("rev-parse", "--git-dir").returncode != 0:
        pytest.skip("not a git checkout")
    readme = (ROOT / "README.md").read_text()
    found = re.search(r"commit: ([0-9a-f]{7,40})", readme)
    assert found, "README.md's results name no commit of the run that made them (`make readme` writes it)"
    run_commit = found.group(1)
    if _git("cat-file", "-e", f"{run_commit}^{{commit}}").returncode != 0:
        pytest.skip(f"commit {run_commit} is not in this clone's history (a shallow clone)")
    diff = _git("diff", "--name-only", run_commit, "HEAD", "--", *_code_paths())
    assert diff.returncode == 0, diff.stderr
    assert diff.stdout.strip() == "", (
        f"README.md's results are those of commit {run_commit}, and the code the stages run changed since "
        f"(git diff {run_commit} HEAD: {diff.stdout.split()}); make a release run")
