"""The paper's three metrics and the moving part's scores at every ``report.plot_step_s``
horizon, as Markdown tables (``plots/horizons.md``).

Fig. 3 draws these curves (dynamic recall its fourth row); the tables give their values with
95 % bootstrap intervals over test sequences, so that the results page of the docs, like the
README's Table I, carries numbers a run wrote rather than numbers typed by hand (``allogrid
readme`` copies it there). With several training seeds a cell is the mean over seeds and its
interval the first seed's.
"""

from __future__ import annotations

import numpy as np

from allogrid.report.paper import FRAME_NAMES
from allogrid.report.relative import MOVING_VS_BASE
from allogrid.report.results import Entry
from allogrid.report.table import COLUMNS, NA, row_name

# (metric key, title, scale), taken from Table I's columns so that both name them alike:
# the paper's Fig. 3 panels (the columns with a paper value), MSE x 10^-2 as in its Table I,
METRICS = tuple((metric, title, scale) for metric, title, scale, paper in COLUMNS if paper is not None)
# and the moving part (``allogrid.metrics.moving``)
MOVING = tuple((metric, title, scale) for metric, title, scale, _ in COLUMNS if metric in MOVING_VS_BASE)


def marked_horizons(horizon_s: list[float], step_s: float) -> list[int]:
    """Indices of the horizons that are whole multiples of ``step_s`` (0.5 s: 5, 10, ... frames)."""
    return [k for k, t in enumerate(horizon_s) if abs(t / step_s - round(t / step_s)) < 1e-6 and t > 0]


def _cell(entry: Entry, metric: str, k: int, scale: float) -> str:
    curves = [r["metrics"][metric]["per_horizon"][k] for r in entry.results if metric in r["metrics"]]
    curves = [v for v in curves if v is not None]
    if not curves:
        return NA
    text = f"{float(np.mean(curves)) * scale:.3f}"
    bounds = entry.metric(metric).get("per_horizon_ci95")
    if bounds and bounds[0][k] is not None and bounds[1][k] is not None:
        text += f" [{bounds[0][k] * scale:.3f}, {bounds[1][k] * scale:.3f}]"
    return text


def markdown(entries: list[Entry], info: dict[str, str], step_s: float) -> str:
    """One table per frame and metric: a row per model, a column per marked horizon."""
    done = [e for e in entries if e.result is not None]
    if not done:
        return "No model was evaluated: no metrics per horizon.\n"
    horizon_s = done[0].metric("mse")["horizon_s"]
    ks = marked_horizons(horizon_s, step_s)
    lines = [f"Dataset: {info['dataset']}; profile: {info['profile']}; commit: {info['commit']}; "
             f"test sequences: {info['test_sequences']}. Each metric at every {step_s:g} s of the "
             f"{horizon_s[-1]:g} s horizon (the points of Fig. 3), [95% bootstrap interval over test "
             "sequences].", ""]
    for frame in dict.fromkeys(e.frame for e in done):
        for metric, title, scale in (*METRICS, *MOVING):
            if (metric, title, scale) in MOVING and not any(
                    metric in r["metrics"] for e in done if e.frame == frame for r in e.results):
                continue  # scores from before the moving part's
            titles = [f"{FRAME_NAMES.get(frame, frame)}: {title}", *(f"{horizon_s[k]:g} s" for k in ks)]
            lines += ["| " + " | ".join(titles) + " |", "|" + "|".join(["---"] + ["---:"] * len(ks)) + "|"]
            for e in (e for e in done if e.frame == frame):
                lines.append("| " + " | ".join([row_name(e), *(_cell(e, metric, k, scale) for k in ks)]) + " |")
            lines.append("")
    return "\n".join(lines)
