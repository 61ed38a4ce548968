"""A model's MSE relative to another's on the same test windows, with a paired interval.

Table I's absolute MSEs of the networks and the baselines differ in the third digit; what a
network learnt is how far it moved from the predictor it starts at, its *base*. A residual
head on the frame fed starts at persistence (its change starts at zero), and so, in effect,
do the original outputs of a network that learns nothing; a hybrid head starts at the
filter's spread extrapolation. The ratio is resampled over test windows with both models
scored on the same rows (``bootstrap.paired_ratio``): an interval wholly below 1 is a gain
over the base that the test windows support.

The scores of the moving part (``allogrid.metrics.moving``) get the same paired comparison with
the same base (``moving_vs_base``): the dynamic MSE as a ratio, dynamic recall and precision as
a difference (a share is compared by how many points it gains; 0 is "no better than the base").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from allogrid.errors import AllogridError
from allogrid.metrics.bootstrap import paired_difference, paired_ratio
from allogrid.report.results import Entry

# the base of each kind of network row (Entry.head); a baseline's base is persistence
BASE_OF_HEAD = {"original": "persistence", "residual": "persistence", "hybrid": "extrapolation_spread"}
PERSISTENCE = "persistence"
# the moving-part scores compared with the base, and how: "ratio" (model / base, 1 is level)
# or "difference" (model - base, 0 is level)
MOVING_VS_BASE = {"dyn_mse": "ratio", "dyn_recall": "difference", "dyn_precision": "difference"}


@dataclass(frozen=True)
class Relative:
    base: str  # the model it is relative to
    value: float  # MSE(model) / MSE(base)
    lo: float
    hi: float
    kind: str = "ratio"  # or "difference": value = model - base

    @property
    def level(self) -> float:
        """The value of a model no different from its base: 1 for a ratio, 0 for a difference."""
        return 1.0 if self.kind == "ratio" else 0.0

    @property
    def below(self) -> bool:
        """Below the base, with the interval excluding the level (1; 0 for a difference)."""
        return not math.isnan(self.hi) and self.hi < self.level

    @property
    def above(self) -> bool:
        """Above the base, with the interval excluding the level (1; 0 for a difference)."""
        return not math.isnan(self.lo) and self.lo > self.level


def relative_mse(entry: Entry, other: Entry) -> Relative | None:
    """MSE(entry) / MSE(other) over the same test windows; None where either lacks the
    per-sequence terms (not evaluated, or a different number of windows)."""
    return relative_metric(entry, other, "mse", "ratio")


def relative_metric(entry: Entry, other: Entry, metric: str, kind: str) -> Relative | None:
    """``metric`` of ``entry`` against ``other``'s over the same test windows, as a ratio or a
    difference (``kind``); None where either lacks the per-sequence terms or a ratio's base is 0."""
    a, b = entry.terms(metric), other.terms(metric)
    if a is None or b is None or a[0].shape != b[0].shape or not a[1].sum() or not b[1].sum():
        return None
    samples = int(entry.result.get("bootstrap_samples", 1000))
    seed = int(entry.result.get("seed", 0))
    if kind == "ratio":
        if not b[0].sum():
            return None
        value, lo, hi = paired_ratio(a[0], a[1], b[0], b[1], samples, seed)
    else:
        value, lo, hi = paired_difference(a[0], a[1], b[0], b[1], samples, seed)
    return Relative(other.net, value, lo, hi, kind)


def base_name(entry: Entry) -> str | None:
    """The model ``entry`` is measured against: by its head for a network, persistence for a
    baseline (none for persistence itself)."""
    if entry.result is None:
        return None
    if entry.baseline:
        return None if entry.net == PERSISTENCE else PERSISTENCE
    return BASE_OF_HEAD[entry.head]


def _check_hybrid_base(entry: Entry, base: Entry) -> None:
    """A hybrid's base must be the baseline it is measured against: one spread, not two."""
    spread = base.net_config.get("spread_px")
    if spread is not None and not math.isclose(float(spread), entry.base_spread_px, abs_tol=1e-12):
        raise AllogridError(
            f"{entry.paths[0]} is a hybrid on an extrapolation spread by {entry.base_spread_px:g} px a step, but "
            f"{base.paths[0]} scores extrapolation_spread with spread_px = {spread:g}; expected one run's "
            "evaluate.extrapolation_spread_px for both: rerun the stages that write them")


def base_entry(entry: Entry, entries: list[Entry]) -> Entry | None:
    """The scored entry of ``entry``'s base (:func:`base_name`) on the same frame; None when missing."""
    name = base_name(entry)
    base = next((e for e in entries if e.net == name and e.frame == entry.frame and e.result), None)
    if name is None or base is None:
        return None
    if entry.head == "hybrid":
        _check_hybrid_base(entry, base)
    return base


def mse_vs_base(entry: Entry, entries: list[Entry]) -> Relative | None:
    """``entry``'s MSE relative to its base's (:func:`base_name`) on the same frame's test
    windows; None when either is missing."""
    base = base_entry(entry, entries)
    return None if base is None else relative_mse(entry, base)


def all_vs_base(entries: list[Entry]) -> dict[str, Relative | None]:
    """``mse_vs_base`` of every entry, by ``entry.key``."""
    return {e.key: mse_vs_base(e, entries) for e in entries}


def all_moving_vs_base(entries: list[Entry]) -> dict[str, dict[str, Relative | None]]:
    """{metric of ``MOVING_VS_BASE``: {entry.key: against its base}}, as ``all_vs_base`` for MSE."""
    bases = [(e, base_entry(e, entries)) for e in entries]
    return {metric: {e.key: None if base is None else relative_metric(e, base, metric, kind) for e, base in bases}
            for metric, kind in MOVING_VS_BASE.items()}
