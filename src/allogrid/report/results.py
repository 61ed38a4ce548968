"""Reading the evaluation outputs the report is built from, tolerating missing models.

A model whose ``results/metrics/<net>_<frame>.json`` is absent is still a row of every
table (with "n/a"), so a partial run reports what it has instead of failing.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from allogrid.errors import AllogridError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Entry:
    net: str
    frame: str
    baseline: bool
    result: dict | None  # the evaluate JSON, or None when the model was not evaluated

    @property
    def key(self) -> str:
        return f"{self.net}_{self.frame}"

    def metric(self, name: str) -> dict | None:
        return None if self.result is None else self.result["metrics"].get(name)

    def mean(self, name: str) -> float | None:
        m = self.metric(name)
        return None if m is None else m["mean"]


def expected_models(params: dict) -> tuple[list[str], list[str], list[str]]:
    """(networks, baselines, frames) that a complete run evaluates."""
    nets = list(params["train"]["nets"])
    baselines = [b for b in params["evaluate"]["baselines"] if b not in nets]
    return nets, baselines, list(params["train"]["frames"])


def load_entries(metrics_dir: str | Path, params: dict) -> list[Entry]:
    """One entry per (frame, model) in table order: frames, then networks, then baselines."""
    metrics_dir = Path(metrics_dir)
    nets, baselines, frames = expected_models(params)
    entries = []
    for frame in frames:
        for net in nets + baselines:
            path = metrics_dir / f"{net}_{frame}.json"
            result = None
            if path.is_file():
                try:
                    result = json.loads(path.read_text())
                    result["metrics"]
                except (json.JSONDecodeError, KeyError, TypeError) as exc:
                    raise AllogridError(f"{path}: not an `allogrid evaluate` result ({exc})") from exc
            else:
                log.warning("no %s: %s/%s is reported as n/a", path, net, frame)
            entries.append(Entry(net, frame, net in baselines, result))
    return entries


def load_predictions(predictions_dir: str | Path, entry: Entry) -> dict[str, np.ndarray] | None:
    path = Path(predictions_dir) / f"{entry.key}.npz"
    if not path.is_file():
        return None
    with np.load(path) as z:
        return {k: z[k] for k in z.files}
