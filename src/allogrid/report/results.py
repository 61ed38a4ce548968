"""Reading the evaluation outputs the report is built from, tolerating missing models.

A model whose ``results/metrics/<net>_<frame>.json`` is absent is still a row of every
table (with "n/a"), so a partial run reports what it has instead of failing.

Several training seeds: each metrics folder given to the report holds one seed's results
(e.g. ``results/metrics/seed0``, ``results/metrics/seed1``). A model's table value is then
the mean over the seeds that have it, with the spread (sample standard deviation) beside
it; curves and intervals are those of the first folder that has the model.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from allogrid.errors import AllogridError
from allogrid.npy import load_npz
from allogrid.report.paper import table_order

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Entry:
    net: str
    frame: str
    baseline: bool
    results: tuple[dict, ...] = ()  # one evaluate JSON per seed folder that has the model

    @property
    def key(self) -> str:
        return f"{self.net}_{self.frame}"

    @property
    def result(self) -> dict | None:
        """The first seed's result (curves, intervals, counts), or None when not evaluated."""
        return self.results[0] if self.results else None

    @property
    def residual(self) -> bool:
        """Whether the network predicted changes to the frame it was fed (docs/models.md)."""
        return bool(self.result and self.result.get("net_config", {}).get("residual"))

    @property
    def residual_base(self) -> str | None:
        """What the residual head adds its change to: ``fed`` (the frame fed at that step) or
        ``extrapolation`` (the grid filter's prediction); None without a residual head."""
        return self.result["net_config"].get("residual_base", "fed") if self.residual else None

    @property
    def hold_static(self) -> bool:
        """Whether the residual head left P(static) at its base's (docs/models.md)."""
        return bool(self.residual and self.result["net_config"].get("hold_static"))

    @property
    def base_spread_px(self) -> float:
        """The spread of the extrapolation base, pixels of sigma per step (0: sharp, or no such base)."""
        if self.residual_base != "extrapolation":
            return 0.0
        return float(self.result["net_config"].get("base_spread_px", 0.0))

    @property
    def n_seeds(self) -> int:
        return len(self.results)

    def metric(self, name: str) -> dict | None:
        return None if self.result is None else self.result["metrics"].get(name)

    def _seed_means(self, name: str) -> list[float]:
        vals = [r["metrics"].get(name, {}).get("mean") for r in self.results]
        return [v for v in vals if v is not None]

    def mean(self, name: str) -> float | None:
        """Horizon average, averaged over seeds."""
        vals = self._seed_means(name)
        return float(np.mean(vals)) if vals else None

    def seed_sd(self, name: str) -> float | None:
        """Spread over seeds (sample sd); None with fewer than two seeds."""
        vals = self._seed_means(name)
        return float(np.std(vals, ddof=1)) if len(vals) > 1 else None


def expected_models(params: dict) -> tuple[list[str], list[str], list[str]]:
    """(networks, baselines, frames) that a complete run evaluates, in table order: the
    networks in Table I's order (`paper.table_order`), the baselines and frames as listed."""
    nets = table_order(params["train"]["nets"])
    baselines = [b for b in params["evaluate"]["baselines"] if b not in nets]
    return nets, baselines, list(params["train"]["frames"])


def _read(path: Path) -> dict:
    try:
        result = json.loads(path.read_text())
        result["metrics"]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise AllogridError(f"{path}: not an `allogrid evaluate` result ({exc})") from exc
    return result


def load_entries(metrics_dirs, params: dict) -> list[Entry]:
    """One entry per (frame, model) in table order: frames, then networks, then baselines.

    ``metrics_dirs``: one folder or a list of folders, one per training seed.
    """
    dirs = [Path(metrics_dirs)] if isinstance(metrics_dirs, str | Path) else [Path(d) for d in metrics_dirs]
    nets, baselines, frames = expected_models(params)
    entries = []
    for frame in frames:
        for net in nets + baselines:
            paths = [d / f"{net}_{frame}.json" for d in dirs]
            found = tuple(_read(p) for p in paths if p.is_file())
            if not found:
                log.warning("no %s: %s/%s is reported as n/a", paths[0], net, frame)
            entries.append(Entry(net, frame, net in baselines, found))
    return entries


def load_predictions(predictions_dir: str | Path, entry: Entry) -> dict[str, np.ndarray] | None:
    path = Path(predictions_dir) / f"{entry.key}.npz"
    if not path.is_file():
        return None
    return load_npz(path, f"the qualitative predictions of `allogrid evaluate --net {entry.net} --frame {entry.frame}`")
