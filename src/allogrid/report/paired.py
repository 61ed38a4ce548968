"""Allo minus ego, model by model, with paired bootstrap intervals over the test sequences.

The paper's claim is a difference: the same network predicts allo-centric grids better than
ego-centric ones. Both test sets hold the same windows in the same order (the sequences stage
renders both views of each window), so the comparison is paired: a replicate resamples test
sequences once and scores both frames on them, and what a window costs in both frames cancels.
The baselines get the same row, because part of the gap is the representation itself (a static
scene stands still in the allo frame), not anything a network learnt.

A pair is only the paper's comparison when the two models are one system read on two
representations: their configurations (``model.pt``'s ``net_config``, a baseline's options)
must be equal. A pair that differs otherwise (another head, another base) is left out, with a
line that says in which key, since its difference would mix the frame's effect with the head's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from allogrid.metrics.bootstrap import paired_difference
from allogrid.report.paper import display_name
from allogrid.report.results import Entry

# metric, title, scale (MSE x 10^-2 as in Table I), sign of "allo better" (lower MSE/LPIPS, higher SSIM)
METRICS = (("mse", "MSE x10^-2", 100.0, -1), ("ssim", "SSIM", 1.0, +1), ("lpips", "LPIPS", 1.0, -1))


@dataclass
class Difference:
    net: str
    baseline: bool
    metric: str
    value: float  # allo - ego, scaled
    lo: float
    hi: float
    direction: int  # -1 where lower is better (MSE, LPIPS), +1 where higher is (SSIM)

    @property
    def allo_better(self) -> bool:
        return self.value * self.direction > 0

    @property
    def excludes_zero(self) -> bool:
        return not (math.isnan(self.lo) or math.isnan(self.hi)) and (self.lo > 0 or self.hi < 0)


def _terms(entry: Entry, metric: str) -> tuple[np.ndarray, np.ndarray] | None:
    # with several seeds, their mean (Entry.terms), as Table I's values and the findings
    return entry.terms(metric)


def config_difference(allo: Entry, ego: Entry) -> str | None:
    """The first key in which two models' configurations differ, with both values; None if equal."""
    a, b = allo.net_config, ego.net_config
    for key in sorted(a.keys() | b.keys()):
        if a.get(key) != b.get(key):
            return f"`{key}` is {a.get(key)!r} on the allo grid and {b.get(key)!r} on the ego grid"
    return None


def allo_minus_ego(entries: list[Entry]) -> tuple[list[Difference], list[str]]:
    """One Difference per model scored in both frames with equal configurations and metric with
    per-sequence terms; and, per model left out for unequal configurations, the line saying why."""
    by_key = {(e.net, e.frame): e for e in entries if e.result is not None}
    out, left_out = [], []
    for (net, frame), allo in by_key.items():
        ego = by_key.get((net, "ego"))
        if frame != "allo" or ego is None:
            continue
        why = config_difference(allo, ego)
        if why is not None:
            left_out.append(f"{display_name(net)} is left out: its allo and ego models are not one configuration "
                            f"read on two frames ({why}).")
            continue
        samples = int(allo.result.get("bootstrap_samples", 1000))
        seed = int(allo.result.get("seed", 0))
        for metric, _, scale, direction in METRICS:
            a, b = _terms(allo, metric), _terms(ego, metric)
            if a is None or b is None or a[0].shape != b[0].shape or not b[1].sum() or not a[1].sum():
                continue
            value, lo, hi = paired_difference(a[0], a[1], b[0], b[1], samples, seed)
            out.append(Difference(net, allo.baseline, metric, value * scale, lo * scale, hi * scale, direction))
    return out, left_out


def markdown(diffs: list[Difference], left_out: list[str] = ()) -> str:
    if not diffs:
        return "".join(line + "\n" for line in left_out)
    nets = list(dict.fromkeys((d.net, d.baseline) for d in diffs))
    lines = ["**Allo − ego, paired over the same test windows** (95% paired bootstrap interval; "
             "✓ = allo better and the interval excludes 0)", "",
             "| Model | " + " | ".join(f"Δ {title}" for _, title, _, _ in METRICS) + " |",
             "|---|" + "---:|" * len(METRICS)]
    for net, baseline in nets:
        row = [display_name(net) + (" (baseline)" if baseline else "")]
        for metric, *_ in METRICS:
            d = next((d for d in diffs if d.net == net and d.metric == metric), None)
            if d is None:
                row.append("n/a")
                continue
            mark = " ✓" if d.allo_better and d.excludes_zero else ""
            row.append(f"{d.value:+.3f} [{d.lo:+.3f}, {d.hi:+.3f}]{mark}")
        lines.append("| " + " | ".join(row) + " |")
    networks = [d for d in diffs if not d.baseline]
    if networks:
        won = sum(d.allo_better and d.excludes_zero for d in networks)
        lines += ["", f"Networks: allo better with an interval excluding 0 in {won} of {len(networks)} comparisons."]
    lines += oracle_share(diffs)
    if left_out:
        lines += ["", *left_out]
    return "\n".join(lines) + "\n"


def oracle_share(diffs: list[Difference]) -> list[str]:
    """The line saying how much of persistence's allo - ego MSE gap the ego's own motion accounts
    for: the oracle (``ego_persistence``) is persistence on the allo grid and persistence moved
    with the ego on the ego grid, so the two gaps differ by the ego's motion alone."""
    mse = {d.net: d for d in diffs if d.metric == "mse"}
    persistence, oracle = mse.get("persistence"), mse.get("ego_persistence")
    if persistence is None or oracle is None or persistence.value == 0:
        return []
    share = (persistence.value - oracle.value) / persistence.value
    return ["", f"Of persistence's allo − ego MSE gap ({persistence.value:+.3f} ×10⁻²), the ego's own motion accounts "
            f"for {persistence.value - oracle.value:+.3f} ({100 * share:.0f} %): the gap of "
            f"{display_name('ego_persistence')}, given the future ego poses, is {oracle.value:+.3f} "
            "(the intervals of each network's gap against the oracle's are in the findings)."]
