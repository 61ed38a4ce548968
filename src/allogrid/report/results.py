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
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from allogrid.errors import AllogridError
from allogrid.metrics.names import METRICS
from allogrid.models.registry import RESIDUAL_BASES
from allogrid.npy import load_npz
from allogrid.report.paper import table_order
from allogrid.values import is_count

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Entry:
    net: str
    frame: str
    baseline: bool
    results: tuple[dict, ...] = ()  # one evaluate JSON per seed folder that has the model
    paths: tuple[Path, ...] = ()  # the files they were read from, to name in messages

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
    def head(self) -> str | None:
        """How a network's output is made: ``original`` (the paper's outputs), ``residual`` (a
        change to the frame fed; its base is persistence) or ``hybrid`` (a change to the filter's
        extrapolation: a hybrid of filter and network); None for a baseline or no result."""
        if self.baseline or self.result is None:
            return None
        return {None: "original", "fed": "residual", "extrapolation": "hybrid"}[self.residual_base]

    @property
    def net_config(self) -> dict:
        """What the model is (``model.pt``'s constructor keys; a baseline's options)."""
        return dict(self.result.get("net_config", {})) if self.result else {}

    def terms(self, name: str) -> tuple[np.ndarray, np.ndarray] | None:
        """Per-test-sequence (num, den) of a metric; with several seeds the numerators are
        averaged over them (the test windows, hence the denominators, are the same), so a
        ratio of these sums is the mean of the seeds' scores. None without per-sequence terms."""
        found = [r["metrics"].get(name, {}).get("per_sequence") for r in self.results]
        found = [f for f in found if f]
        if not found or any(len(f["num"]) != len(found[0]["num"]) for f in found):
            return None
        num = np.mean([np.asarray(f["num"], float) for f in found], axis=0)
        return num, np.asarray(found[0]["den"], float)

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
PREDICTION_KEYS = ("indices", "predictions", "inputs", "targets", "masks", "heading_change_rad", "dt_s")

# what the scores of one run share: a file evaluated at another frame period, horizon,
# MSE region or static threshold is another run's, and Table I's header (one horizon, one
# count of test sequences) would describe only some of its rows
RUN_FIELDS = ("dt_s", "frames_in", "frames_out", "mse_over", "static_threshold")


def _is_number(v) -> bool:
    # null stands for a score that is undefined on the test set (NaN); bool is not a score;
    # NaN and Infinity (which Python's json reads) are refused before this is asked
    return v is None or (isinstance(v, int | float) and not isinstance(v, bool))


def _numbers(v, length: int | None = None, null: bool = True) -> bool:
    return (isinstance(v, list) and all(_is_number(x) and (null or x is not None) for x in v)
            and (length is None or len(v) == length))


def _non_finite(value, key: str = "") -> tuple[str, float] | None:
    """(key, value) of the first NaN or infinite number anywhere in a parsed JSON value.

    `allogrid evaluate` writes an undefined score as null, so a NaN or Infinity is a
    damaged or hand-edited file; averaged, it would print as "nan" in Table I."""
    if isinstance(value, float) and not math.isfinite(value):
        return key, value
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    for k, v in items:
        found = _non_finite(v, f"{key}[{k}]" if isinstance(k, int) else f"{key}.{k}" if key else str(k))
        if found:
            return found
    return None


def _check_result(result, path: Path, net: str, frame: str) -> None:
    """The invariants the report relies on in one `allogrid evaluate` result, each refused
    with the key that broke it: the model and frame its name says, counts that are counts,
    finite numbers, and every metric of `METRICS` a number per horizon, with its interval,
    for each test sequence."""
    def fail(what: str) -> None:
        raise AllogridError(f"{path}: {what}; expected the result of `allogrid evaluate --net {net} "
                            f"--frame {frame}`: rerun the stage that writes it")

    if not isinstance(result, dict) or not isinstance(result.get("metrics"), dict):
        fail("no `metrics` object")
    bad = _non_finite(result)
    if bad:
        fail(f"`{bad[0]}` is {bad[1]!r}, not a finite number")
    if (result.get("net"), result.get("frame")) != (net, frame):
        fail(f"it scores net {result.get('net')!r} on frame {result.get('frame')!r}, not {net!r} on {frame!r}")
    for key in ("n_sequences", "frames_out"):
        if not is_count(result.get(key), 1):
            fail(f"`{key}` is {result.get(key)!r}, not a positive integer")
    if "frames_in" in result and not is_count(result["frames_in"], 1):
        fail(f"`frames_in` is {result['frames_in']!r}, not a positive integer")
    dt = result.get("dt_s")
    if not (_is_number(dt) and dt is not None and dt > 0):
        fail(f"`dt_s` is {dt!r}, not a positive number")
    # the paired comparison resamples with these (int() of a text would be a traceback)
    if "bootstrap_samples" in result and not is_count(result["bootstrap_samples"], 1):
        fail(f"`bootstrap_samples` is {result['bootstrap_samples']!r}, not a positive integer")
    if "seed" in result and not is_count(result["seed"]):
        fail(f"`seed` is {result['seed']!r}, not a non-negative integer")
    cfg = result.get("net_config", {})
    if not isinstance(cfg, dict):
        fail("`net_config` is not an object")
    # the table's marks and notes read these
    if cfg.get("residual") and cfg.get("residual_base", "fed") not in RESIDUAL_BASES:
        fail(f"`net_config.residual_base` is {cfg.get('residual_base')!r}, not one of {list(RESIDUAL_BASES)}")
    for key in ("base_spread_px", "spread_px"):
        if key in cfg and not (_is_number(cfg[key]) and cfg[key] is not None and cfg[key] >= 0):
            fail(f"`net_config.{key}` is {cfg[key]!r}, not a non-negative number")
    missing = [name for name in METRICS if name not in result["metrics"]]
    if missing:
        fail(f"`metrics` has no {', '.join(missing)} (every score `allogrid evaluate` writes: {', '.join(METRICS)})")
    steps, n = result["frames_out"], result["n_sequences"]
    horizons = [(k + 1) * dt for k in range(steps)]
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
        # the curves are drawn against these: they must be the horizons of this dt_s
        if not all(h is not None and abs(h - want) <= 1e-6 for h, want in zip(m["horizon_s"], horizons, strict=True)):
            fail(f"`{where}.horizon_s` is not {dt:g}, {2 * dt:g}, ... {steps * dt:g} s "
                 f"(frames_out = {steps} steps of dt_s = {dt:g} s)")
        ci = m.get("per_horizon_ci95")
        if not (isinstance(ci, list) and len(ci) == 2 and all(_numbers(c, steps) for c in ci)):
            fail(f"`{where}.per_horizon_ci95` is not two lists of {steps} numbers")
        seq = m.get("per_sequence")
        if seq is not None and not (isinstance(seq, dict)
                                    and all(_numbers(seq.get(k), n, null=False) for k in ("num", "den"))):
            fail(f"`{where}.per_sequence` does not hold `num` and `den`, {n} numbers each (n_sequences)")


def _read(path: Path, net: str, frame: str) -> dict:
    try:
        result = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise AllogridError(f"{path}: not an `allogrid evaluate` result ({exc})") from exc
    _check_result(result, path, net, frame)
    return result


def _check_one_run(found: list[tuple[Path, dict]]) -> None:
    """Refuse results of different runs side by side: every file must share `RUN_FIELDS`,
    and the models of one frame must be scored on the same number of test sequences (the
    table states one count, and the rows of a frame are compared with each other)."""
    if not found:
        return
    first_path, first = found[0]
    first_of_frame: dict[str, tuple[Path, dict]] = {}
    for path, result in found:
        for key in RUN_FIELDS:
            if result.get(key) != first.get(key):
                raise AllogridError(
                    f"{path} was evaluated with {key} = {result.get(key)!r}, but {first_path} with {key} = "
                    f"{first.get(key)!r}; expected the results of one run: the metrics folders mix evaluations "
                    "of different parameters, rerun the stages that write them")
        other_path, other = first_of_frame.setdefault(result["frame"], (path, result))
        if result["n_sequences"] != other["n_sequences"]:
            raise AllogridError(
                f"{path} scores n_sequences = {result['n_sequences']} test sequences, but {other_path} scores "
                f"{other['n_sequences']} on the same {result['frame']!r} frame; expected every model of a frame "
                "scored on the same test set: rerun the stages that write them")


def load_entries(metrics_dirs, params: dict) -> list[Entry]:
    """One entry per (frame, model) in table order: frames, then networks, then baselines.

    ``metrics_dirs``: one folder or a list of folders, one per training seed. Each must
    exist (a missing model is "n/a", a missing folder is a wrong path, not a partial run),
    and every result is checked, alone and against the others, before any is used.
    """
    dirs = [Path(metrics_dirs)] if isinstance(metrics_dirs, str | Path) else [Path(d) for d in metrics_dirs]
    for d in dirs:
        if not d.is_dir():
            raise AllogridError(f"metrics folder {d} {'is not a folder' if d.exists() else 'does not exist'}; "
                                "expected the folder `allogrid evaluate` writes <net>_<frame>.json into")
    nets, baselines, frames = expected_models(params)
    entries, found_all = [], []
    for frame in frames:
        for net in nets + baselines:
            paths = [d / f"{net}_{frame}.json" for d in dirs]
            found = [(p, _read(p, net, frame)) for p in paths if p.is_file()]
            if not found:
                log.warning("no %s: %s/%s is reported as n/a", paths[0], net, frame)
            found_all += found
            entries.append(Entry(net, frame, net in baselines, tuple(r for _, r in found),
                                 tuple(p for p, _ in found)))
    _check_one_run(found_all)
    return entries


def _size_one_number(a: np.ndarray) -> bool:
    return a.size == 1 and a.dtype.kind in "iuf"


def load_predictions(predictions_dir: str | Path, entry: Entry,
                     scored: dict | None = None) -> dict[str, np.ndarray] | None:
    """The qualitative predictions of one model, or None when it has none; refused by name
    when they are not what the figures draw.

    ``scored``: the evaluate result these predictions must agree with (frames, period,
    number of test sequences); the model's own by default.
    """
    path = Path(predictions_dir) / f"{entry.key}.npz"
    if not path.is_file():
        return None
    scored = scored if scored is not None else entry.result
    source = None if scored is None else f"{scored['net']}_{scored['frame']}.json"
    expected = f"the qualitative predictions of `allogrid evaluate --net {entry.net} --frame {entry.frame}`"

    def fail(what: str) -> None:
        raise AllogridError(f"{path}: {what}; expected {expected}: rerun the stage that writes it")

    z = load_npz(path, expected)
    missing = [k for k in PREDICTION_KEYS if k not in z]
    if missing:
        raise AllogridError(f"{path} has no {', '.join(missing)}; expected {expected}: rerun the stage that writes it")
    idx = z["indices"]
    if idx.ndim != 1:
        fail(f"`indices` has shape {idx.shape}, not one index per kept sequence")
    n = len(idx)
    # the panels index every array by the same kept sequence, frame after frame
    if z["predictions"].ndim != 5 or any(len(z[k]) != n for k in ("predictions", "inputs", "targets", "masks")) \
            or z["predictions"].shape[:2] != z["targets"].shape[:2]:
        fail(f"its arrays disagree (indices {idx.shape}, predictions {z['predictions'].shape}, "
             f"inputs {z['inputs'].shape}, targets {z['targets'].shape}, masks {z['masks'].shape}), "
             "one row per kept sequence and predictions shaped like the targets")
    if idx.dtype.kind not in "iu" or (n and idx.min() < 0):
        fail(f"`indices` is {idx.tolist()[:5]} ({idx.dtype}), not test sequence numbers (non-negative integers)")
    if scored is not None and n and idx.max() >= scored["n_sequences"]:
        fail(f"`indices` holds sequence {int(idx.max())}, but the test set has {scored['n_sequences']} "
             f"(n_sequences of {source})")
    frames_out = scored["frames_out"] if scored is not None else z["targets"].shape[1]
    frames_in = scored.get("frames_in") if scored is not None else None
    for key, frames in (("predictions", frames_out), ("targets", frames_out), ("inputs", frames_in)):
        a = z[key]
        # what the figures show as RGB = P(unknown), P(dynamic), P(static), stored as uint8
        if a.dtype != np.uint8 or a.ndim != 5 or a.shape[2] != 3 or (frames is not None and a.shape[1] != frames):
            fail(f"`{key}` is {a.dtype} {a.shape}, not uint8 (kept sequences, "
                 f"{frames if frames is not None else 'frames'}, 3 channels, height, width)")
    if z["predictions"].shape != z["targets"].shape or z["inputs"].shape[3:] != z["targets"].shape[3:] \
            or z["masks"].shape != z["targets"].shape[:2] + z["targets"].shape[3:]:
        fail(f"its grids differ in size (inputs {z['inputs'].shape}, predictions {z['predictions'].shape}, "
             f"targets {z['targets'].shape}, masks {z['masks'].shape}), not all of the targets' size")
    dt = z["dt_s"]
    if not (_size_one_number(dt) and math.isfinite(float(dt.reshape(-1)[0])) and float(dt.reshape(-1)[0]) > 0):
        fail(f"`dt_s` is {dt.reshape(-1)[:3].tolist()} ({dt.dtype}), not one positive frame period in seconds")
    dt = float(dt.reshape(-1)[0])
    if scored is not None and not math.isclose(dt, scored["dt_s"], rel_tol=1e-9):
        fail(f"`dt_s` is {dt:g}, but {source} was evaluated at dt_s = {scored['dt_s']:g}")
    turn = z["heading_change_rad"]
    # NaN stands for a test set without poses; anything else is one angle per kept sequence
    if turn.dtype.kind != "f" or turn.shape != (n,) or np.isinf(turn).any():
        fail(f"`heading_change_rad` is {turn.dtype} {turn.shape}, not {n} angles in radians (NaN: no pose)")
    return z
