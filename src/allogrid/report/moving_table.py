"""The moving part's scores against each row's base, as a Markdown table (in ``table.md``).

Table I gives each row's dynamic MSE, recall and precision (``allogrid.metrics.moving``); what a
network changed in the moving cells is how far it moved them from its base, the predictor it
starts at (``relative``). The dynamic MSE is compared as a ratio (below 1: better), recall and
precision as differences (above 0: better), each with its paired bootstrap interval over the
same test windows; ``table.csv`` and ``metrics.json`` hold the same figures.
"""

from __future__ import annotations

from allogrid.report.paper import display_name
from allogrid.report.relative import MOVING_VS_BASE, Relative
from allogrid.report.results import Entry
from allogrid.report.table import NA, row_name

TITLES = {"dyn_mse": "dyn. MSE / base (↓1)", "dyn_recall": "dyn. recall − base (↑0)",
          "dyn_precision": "dyn. precision − base (↑0)"}


def _better(rel: Relative, metric: str) -> bool:
    """Better than the base with the interval excluding the level (a lower MSE, a higher share)."""
    return rel.below if metric == "dyn_mse" else rel.above


def _shown(rel: Relative | None, metric: str) -> str:
    if rel is None:
        return NA
    mark = " ✓" if _better(rel, metric) else ""
    if rel.kind == "ratio":
        return f"{rel.value:.3f} [{rel.lo:.3f}, {rel.hi:.3f}]{mark}"
    return f"{rel.value:+.3f} [{rel.lo:+.3f}, {rel.hi:+.3f}]{mark}"


def markdown(entries: list[Entry], moving_vs: dict[str, dict[str, Relative | None]]) -> str:
    """One row per model with a base (not the base itself), frame by frame; "" without any."""
    metrics = [m for m in MOVING_VS_BASE if m in moving_vs]
    rows = [e for e in entries if any(moving_vs[m].get(e.key) is not None and moving_vs[m][e.key].base != e.net
                                      for m in metrics)]
    if not rows:
        return ""
    lines = ["**The moving cells against each row's base**, paired over the same test windows (95% paired "
             "bootstrap interval; ✓ = better than the base and the interval excludes the level: 1 for the "
             "ratio, 0 for the differences)", "",
             "| Model | grid | base | " + " | ".join(TITLES[m] for m in metrics) + " |",
             "|---|---|---|" + "---:|" * len(metrics)]
    for e in rows:
        base = next(moving_vs[m][e.key].base for m in metrics if moving_vs[m].get(e.key) is not None)
        cells = [_shown(moving_vs[m].get(e.key), m) for m in metrics]
        # the row's name as Table I writes it: a residual head or a held static channel keeps its mark
        lines.append("| " + " | ".join([row_name(e), e.frame, display_name(base), *cells]) + " |")
    return "\n".join(lines) + "\n"
