"""Fig. 3 (each metric per network at every 0.5 s horizon, allo blue, ego orange, with 95%
bands; below the paper's three, the dynamic recall of ``allogrid.metrics.moving``) and the same
layout for the beyond-paper measures, over all predicted frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from allogrid.report.paper import display_name
from allogrid.report.results import Entry

COLORS = {"allo": "tab:blue", "ego": "tab:orange"}
PAPER_PANELS = (("mse", "MSE x10^-2", 100.0), ("ssim", "SSIM", 1.0), ("lpips", "LPIPS", 1.0))
# Fig. 3 as drawn: the paper's panels and, beyond them, the recall of the moving part
FIG3_PANELS = PAPER_PANELS + (("dyn_recall", "dynamic recall", 1.0),)
BEYOND_PANELS = (("dyn_survival", "surviving dynamic occupancy", 1.0),
                 ("static_recall", "static recall", 1.0), ("static_iou", "static IoU", 1.0))


def curve(entry: Entry, metric: str, scale: float):
    """(horizon_s, value, lo, hi) arrays of one model's per-horizon curve, or None."""
    m = entry.metric(metric)
    if m is None:
        return None
    as_float = np.vectorize(lambda v: np.nan if v is None else float(v), otypes=[float])
    h = np.asarray(m["horizon_s"], float)
    v = as_float(np.asarray(m["per_horizon"], object)) * scale
    lo, hi = (as_float(np.asarray(b, object)) * scale for b in m["per_horizon_ci95"])
    return h, v, lo, hi


def at_steps(h: np.ndarray, step_s: float) -> np.ndarray:
    """Indices of horizons that are whole multiples of ``step_s`` (0.5, 1.0, ... s)."""
    k = h / step_s
    return np.flatnonzero(np.isclose(k, np.round(k), atol=1e-6) & (np.round(k) > 0))


def horizon_grid(entries: list[Entry], panels, path: Path, step_s: float | None, dpi: int, title: str) -> None:
    """Rows = metrics, columns = models; one line per frame kind with its band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    models = list(dict.fromkeys(e.net for e in entries))
    fig, axes = plt.subplots(len(panels), len(models), figsize=(2.6 * len(models) + 0.6, 2.2 * len(panels) + 0.6),
                             squeeze=False, sharex=True)
    for r, (metric, label, scale) in enumerate(panels):
        for c, net in enumerate(models):
            ax = axes[r, c]
            drawn = 0
            for e in (e for e in entries if e.net == net):
                cv = curve(e, metric, scale)
                if cv is None:
                    continue
                drawn += 1
                h, v, lo, hi = cv
                idx = at_steps(h, step_s) if step_s else np.arange(len(h))
                ax.plot(h[idx], v[idx], marker="o" if step_s else None, ms=3, color=COLORS.get(e.frame), label=e.frame)
                ax.fill_between(h[idx], lo[idx], hi[idx], color=COLORS.get(e.frame), alpha=0.25, lw=0)
            if not drawn:
                ax.text(0.5, 0.5, "n/a", ha="center", va="center", transform=ax.transAxes, color="0.4")
            if r == 0:
                ax.set_title(display_name(net), fontsize=9)
            if c == 0:
                ax.set_ylabel(label, fontsize=8)
            if r == len(panels) - 1:
                ax.set_xlabel("horizon [s]", fontsize=8)
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
    handles, labels = [], []
    for ax in axes.ravel():
        for hd, lb in zip(*ax.get_legend_handles_labels(), strict=True):
            if lb not in labels:
                handles.append(hd)
                labels.append(lb)
    if handles:
        fig.legend(handles, labels, loc="upper right", fontsize=8)
    fig.suptitle(title, fontsize=10)
    # fixed margins: tight_layout costs seconds per figure and the layout is regular
    fig.subplots_adjust(left=0.07, right=0.95, bottom=0.09, top=0.88, wspace=0.3, hspace=0.25)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def table_vs_paper(entries: list[Entry], path: Path, dpi: int) -> None:
    """Table I as bars: ours (solid) beside the paper's (hatched), allo blue, ego orange."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from allogrid.report.paper import TABLE_I

    models = list(dict.fromkeys(e.net for e in entries))
    fig, axes = plt.subplots(1, len(PAPER_PANELS), figsize=(3.2 * len(PAPER_PANELS) + 0.4, 3.0), squeeze=False)
    x = np.arange(len(models))
    frames = list(dict.fromkeys(e.frame for e in entries))
    width = 0.8 / (2 * max(len(frames), 1))
    for col, (metric, label, scale) in enumerate(PAPER_PANELS):
        ax = axes[0, col]
        for j, frame in enumerate(frames):
            by_net = {e.net: e for e in entries if e.frame == frame}
            ours = [by_net[n].mean(metric) if n in by_net else None for n in models]
            paper = [TABLE_I.get((n, frame), (None,) * 3)[col] for n in models]
            offset = (2 * j - len(frames)) * width + width / 2
            ax.bar(x + offset, [np.nan if v is None else v * scale for v in ours], width,
                   color=COLORS.get(frame), label=f"{frame} (ours)")
            ax.bar(x + offset + width, [np.nan if v is None else v for v in paper], width,
                   color="none", edgecolor=COLORS.get(frame), hatch="///", label=f"{frame} (paper)")
        ax.set_xticks(x, [display_name(n) for n in models], rotation=30, ha="right", fontsize=7)
        ax.set_title(label, fontsize=9)
        ax.tick_params(axis="y", labelsize=7)
        ax.grid(axis="y", alpha=0.3)
    axes[0, -1].legend(fontsize=6, loc="best")
    fig.subplots_adjust(left=0.06, right=0.98, bottom=0.3, top=0.8, wspace=0.3)
    fig.suptitle("Table I: ours and the paper's (2.5 s averages)", fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
