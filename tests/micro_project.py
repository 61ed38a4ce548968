"""A throwaway copy of the project on the micro profile, for end-to-end workflow tests."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

COPY = ["Snakefile", "workflow", "dvc.yaml", ".dvcignore", "src"]


def project_env(cwd) -> dict[str, str]:
    """The environment of a command in a project copy: its own snapshot of src/ comes first,
    so that edits to the working tree during a test run cannot reach the copy's jobs (and
    the code DVC hashes is the code that runs)."""
    env = {**os.environ, "ALLOGRID_NO_PROGRESS": "1"}
    src = Path(cwd) / "src"
    if (src / "allogrid").is_dir():
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(src), env.get("PYTHONPATH")]))
    return env


def run(cmd, cwd, check=True, **kw):
    env = project_env(cwd)
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, env=env, **kw)
    if check and proc.returncode != 0:
        raise AssertionError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}")
    return proc


def make_project(dest: Path, profile: str = "micro") -> Path:
    for name in COPY:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, dest / name, symlinks=True, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
        else:
            shutil.copy2(src, dest / name)
    shutil.copy2(ROOT / "profiles" / f"{profile}.yaml", dest / "params.yaml")
    shutil.copytree(ROOT / "profiles" / "default", dest / "profiles" / "default")  # Snakemake's workflow profile
    (dest / ".gitignore").write_text("/resources/\n/results/\n/logs/\n.snakemake/\n")
    run(["allogrid", "scenes", "--write", "workflow/scenes.yaml"], dest)
    run(["git", "init", "-q"], dest)
    run(["git", "config", "user.email", "ci@allogrid"], dest)
    run(["git", "config", "user.name", "ci"], dest)
    run(["dvc", "init", "-q"], dest)
    run(["dvc", "config", "core.analytics", "false"], dest)
    run(["git", "add", "-A"], dest)
    run(["git", "commit", "-qm", "micro project"], dest)
    return dest


