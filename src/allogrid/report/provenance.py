"""What a reader needs to place a table: which data, which profile, which code."""

from __future__ import annotations

import subprocess
from pathlib import Path


def git_commit(cwd: str | Path = ".") -> str:
    """Short hash of HEAD, with "+dirty" when tracked files differ from it; "unknown" outside git."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=cwd, capture_output=True,
                              text=True, check=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=cwd,
                               capture_output=True, text=True, check=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


def describe(params: dict, n_sequences, n_scenes: int | None = None, cwd: str | Path = ".") -> dict[str, str]:
    ds = params["dataset"]
    scenes = "" if n_scenes is None else f", {n_scenes} test scene{'' if n_scenes == 1 else 's'}"
    return {
        "dataset": f"{ds['source']} {ds['version']}{scenes}",
        "profile": params["report"]["profile"],
        "commit": git_commit(cwd),
        "test_sequences": "n/a" if n_sequences is None else str(n_sequences),
    }
