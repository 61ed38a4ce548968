"""The training curves in DVCLive's format, for `dvc plots` and `dvc exp show`.

``results/models/<net>_<frame>/dvclive/`` holds ``metrics.json`` (the last value of each
curve and the last step) and ``plots/metrics/<curve>.tsv`` (a ``step`` column and one named
after the curve's last part), which is what ``dvclive.Live`` writes for the same history
with ``resume=False`` and no report, ``dvc.yaml`` or experiment of its own. Written here
instead because importing dvclive took about 1 s of every training job's start-up, for a few
lines of text (benchmarks/bench_startup.py); ``tests/test_train_live_log.py`` checks that
both write the same bytes.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from allogrid.atomic import atomic_path

# the curves, in the order they are logged at each epoch (it is the order of metrics.json)
CURVES = ("train/loss", "val/loss", "val/mse", "val/mse_persistence", "lr")


def write_dvclive(dvclive_dir: Path, history: list[dict[str, float]]) -> None:
    """Rewrite the logs from the whole history (one row an epoch), so a resumed run logs each
    epoch once. An epoch without a curve's key has no row in that curve's table. The folder
    is replaced whole (allogrid.atomic), as every output is: a kill between epochs leaves
    the last epoch's logs, not a folder half rewritten."""
    summary, tables = _logs(history)
    with atomic_path(dvclive_dir, directory=True) as tmp:
        metrics_dir = tmp / "plots" / "metrics"
        for curve, lines in tables.items():
            path = metrics_dir / f"{curve}.tsv"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text("".join(line + os.linesep for line in lines), encoding="utf-8")
        metrics_dir.mkdir(parents=True, exist_ok=True)
        (tmp / "metrics.json").write_text(json.dumps(summary, indent=4) + "\n", encoding="utf-8")


def _logs(history: list[dict[str, float]]) -> tuple[dict, dict[str, list[str]]]:
    """metrics.json's summary and each curve's table lines, from the history."""
    summary: dict = {}
    tables: dict[str, list[str]] = {}
    for step, row in enumerate(history):
        for curve in CURVES:
            if curve not in row:
                continue
            value = float(row[curve])
            *groups, leaf = curve.split("/")
            tables.setdefault(curve, [f"step\t{leaf}"]).append(f"{step}\t{value!r}")
            node = summary
            for group in groups:
                node = node.setdefault(group, {})
            node[leaf] = value
        summary["step"] = step  # placed after the first epoch's curves, as DVCLive places it
    return summary, tables
