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


# the arrays of `allogrid evaluate --predictions` that the report's panels read
PREDICTION_KEYS = ("indices", "predictions", "inputs", "targets", "masks")


def _is_number(v) -> bool:
    # null stands for a score that is undefined on the test set (NaN); bool is not a score
    return v is None or (isinstance(v, int | float) and not isinstance(v, bool))


def _numbers(v, length: int | None = None) -> bool:
    return isinstance(v, list) and all(map(_is_number, v)) and (length is None or len(v) == length)


def _check_result(result, path: Path, net: str, frame: str) -> None:
    """The invariants the report relies on in one `allogrid evaluate` result, each refused
    with the key that broke it: the model and frame its name says, counts that are counts,
    and every metric a number per horizon, with its interval, for each test sequence."""
    def fail(what: str) -> None:
        raise AllogridError(f"{path}: {what}; expected the result of `allogrid evaluate --net {net} "
                            f"--frame {frame}`: rerun the stage that writes it")

    if not isinstance(result, dict) or not isinstance(result.get("metrics"), dict):
        fail("no `metrics` object")
    if (result.get("net"), result.get("frame")) != (net, frame):
        fail(f"it scores net {result.get('net')!r} on frame {result.get('frame')!r}, not {net!r} on {frame!r}")
    for key in ("n_sequences", "frames_out"):
        if not (isinstance(result.get(key), int) and not isinstance(result.get(key), bool) and result[key] > 0):
            fail(f"`{key}` is {result.get(key)!r}, not a positive integer")
    dt = result.get("dt_s")
    if not (_is_number(dt) and dt is not None and dt > 0):
        fail(f"`dt_s` is {dt!r}, not a positive number")
    if not isinstance(result.get("net_config", {}), dict):
        fail("`net_config` is not an object")
    steps, n = result["frames_out"], result["n_sequences"]
    for name, m in result["metrics"].items():
        where = f"metrics.{name}"
        if not isinstance(m, dict):
            fail(f"`{where}` is not an object")
        if not _is_number(m.get("mean")):
            fail(f"`{where}.mean` is {m.get('mean')!r}, not a number")
        if not _numbers(m.get("ci95"), 2):
            fail(f"`{where}.ci95` is not two numbers")
        for key in ("horizon_s", "per_horizon"):
            if not _numbers(m.get(key), steps):
                fail(f"`{where}.{key}` is not {steps} numbers (frames_out)")
        ci = m.get("per_horizon_ci95")
        if not (isinstance(ci, list) and len(ci) == 2 and all(_numbers(c, steps) for c in ci)):
            fail(f"`{where}.per_horizon_ci95` is not two lists of {steps} numbers")
        seq = m.get("per_sequence")
        if seq is not None and not (isinstance(seq, dict) and all(_numbers(seq.get(k), n) for k in ("num", "den"))):
            fail(f"`{where}.per_sequence` does not hold `num` and `den`, {n} numbers each (n_sequences)")


def _read(path: Path, net: str, frame: str) -> dict:
    try:
        result = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise AllogridError(f"{path}: not an `allogrid evaluate` result ({exc})") from exc
    _check_result(result, path, net, frame)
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
            found = tuple(_read(p, net, frame) for p in paths if p.is_file())
            if not found:
                log.warning("no %s: %s/%s is reported as n/a", paths[0], net, frame)
            entries.append(Entry(net, frame, net in baselines, found))
    return entries


def load_predictions(predictions_dir: str | Path, entry: Entry) -> dict[str, np.ndarray] | None:
    path = Path(predictions_dir) / f"{entry.key}.npz"
    if not path.is_file():
        return None
    expected = f"the qualitative predictions of `allogrid evaluate --net {entry.net} --frame {entry.frame}`"
    z = load_npz(path, expected)
    missing = [k for k in PREDICTION_KEYS if k not in z]
    if missing:
        raise AllogridError(f"{path} has no {', '.join(missing)}; expected {expected}: rerun the stage that writes it")
    n = len(z["indices"])
    # the panels index every array by the same kept sequence, frame after frame
    if z["predictions"].ndim != 5 or any(len(z[k]) != n for k in ("predictions", "inputs", "targets", "masks")) \
            or z["predictions"].shape[:2] != z["targets"].shape[:2]:
        raise AllogridError(
            f"{path}: its arrays disagree (indices {z['indices'].shape}, predictions {z['predictions'].shape}, "
            f"inputs {z['inputs'].shape}, targets {z['targets'].shape}, masks {z['masks'].shape}); expected "
            f"{expected}, one row per kept sequence and predictions shaped like the targets: rerun the stage that writes it")
    return z
