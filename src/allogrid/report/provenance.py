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


def describe(params: dict, n_sequences, n_scenes: int | None = None, cwd: str | Path = ".",
             sequences_meta: dict | None = None) -> dict[str, str]:
    """The header of Table I: data, profile, code, and the count of test sequences, with the
    training windows and the paper's counts beside them when the sequences stage's record
    (``sequences_meta``, a frame's ``meta.json``) is at hand, so that a run short of the
    paper's 4,250 / 750 windows (fewer scenes, gaps in the sweep chains) says so."""
    ds = params["dataset"]
    scenes = "" if n_scenes is None else f", {n_scenes} test scene{'' if n_scenes == 1 else 's'}"
    return {
        "dataset": f"{ds['source']} {ds['version']}{scenes}",
        "profile": params["report"]["profile"],
        "commit": git_commit(cwd),
        "test_sequences": "n/a" if n_sequences is None else str(n_sequences) + window_counts(sequences_meta),
    }


def window_counts(meta: dict | None) -> str:
    """" (the paper: 750; training windows: 120, the paper: 4,250; 2 scenes without a window)"
    from a sequences record; "" without one (an older record lacks the paper's counts)."""
    if not isinstance(meta, dict):
        return ""
    train, test = meta.get("train"), meta.get("test")
    if not (isinstance(train, dict) and isinstance(test, dict)) or "paper_count" not in test:
        return ""
    parts = [f"the paper: {test['paper_count']:,}" if test.get("paper_count") else None]
    if isinstance(train.get("count"), int):
        paper = f", the paper: {train['paper_count']:,}" if train.get("paper_count") else ""
        parts.append(f"training windows: {train['count']:,}{paper}")
    empty = len(train.get("scenes_without_window") or []) + len(test.get("scenes_without_window") or [])
    if empty:
        parts.append(f"{empty} scene{'' if empty == 1 else 's'} without a window")
    shown = [part for part in parts if part]
    return f" ({'; '.join(shown)})" if shown else ""
