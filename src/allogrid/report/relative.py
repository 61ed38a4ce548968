"""A model's MSE relative to another's on the same test windows, with a paired interval.

Table I's absolute MSEs of the networks and the baselines differ in the third digit; what a
network learnt is how far it moved from the predictor it starts at, its *base*. A residual
head on the frame fed starts at persistence (its change starts at zero), and so, in effect,
do the original outputs of a network that learns nothing; a hybrid head starts at the
filter's spread extrapolation. The ratio is resampled over test windows with both models
scored on the same rows (``bootstrap.paired_ratio``): an interval wholly below 1 is a gain
over the base that the test windows support.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from allogrid.errors import AllogridError
from allogrid.metrics.bootstrap import paired_ratio
from allogrid.report.results import Entry

# the base of each kind of network row (Entry.head); a baseline's base is persistence
BASE_OF_HEAD = {"original": "persistence", "residual": "persistence", "hybrid": "extrapolation_spread"}
PERSISTENCE = "persistence"


@dataclass(frozen=True)
class Relative:
    base: str  # the model it is relative to
    value: float  # MSE(model) / MSE(base)
    lo: float
    hi: float

    @property
    def below(self) -> bool:
        """Better than the base, with the interval excluding 1."""
        return not math.isnan(self.hi) and self.hi < 1.0

    @property
    def above(self) -> bool:
        """Worse than the base, with the interval excluding 1."""
        return not math.isnan(self.lo) and self.lo > 1.0


def relative_mse(entry: Entry, other: Entry) -> Relative | None:
    """MSE(entry) / MSE(other) over the same test windows; None where either lacks the
    per-sequence terms (not evaluated, or a different number of windows)."""
    a, b = entry.terms("mse"), other.terms("mse")
    if a is None or b is None or a[0].shape != b[0].shape or not a[1].sum() or not b[0].sum():
        return None
    samples = int(entry.result.get("bootstrap_samples", 1000))
    seed = int(entry.result.get("seed", 0))
    value, lo, hi = paired_ratio(a[0], a[1], b[0], b[1], samples, seed)
    return Relative(other.net, value, lo, hi)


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


def mse_vs_base(entry: Entry, entries: list[Entry]) -> Relative | None:
    """``entry``'s MSE relative to its base's (:func:`base_name`) on the same frame's test
    windows; None when either is missing."""
    name = base_name(entry)
    base = next((e for e in entries if e.net == name and e.frame == entry.frame and e.result), None)
    if name is None or base is None:
        return None
    if entry.head == "hybrid":
        _check_hybrid_base(entry, base)
    return relative_mse(entry, base)


def all_vs_base(entries: list[Entry]) -> dict[str, Relative | None]:
    """``mse_vs_base`` of every entry, by ``entry.key``."""
    return {e.key: mse_vs_base(e, entries) for e in entries}
