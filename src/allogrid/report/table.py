"""Table I: networks x {allo, ego} plus baselines, ours beside the paper's, in md, csv and tex.

Values are averages over the whole predicted horizon (2.5 s by default) with 95% bootstrap
intervals over test sequences; MSE is shown x 10^-2 as in the paper. Beyond the paper: each
row's MSE relative to its base's on the same test windows (``relative.mse_vs_base``, a paired
interval), surviving dynamic occupancy and static-structure IoU over the horizon, and the
scores of the moving part alone (``allogrid.metrics.moving``): the dynamic MSE, recall and
precision, whose paired comparisons with the base go to ``table.csv`` (and ``metrics.json``);
and the velocity end-point error with its coverage (``allogrid.metrics.velocity_error``),
"n/a" for the rows that predict no velocity.
"""

from __future__ import annotations

import csv
import io

from allogrid.report.dvc_outputs import VS_SUFFIX
from allogrid.report.paper import FRAME_NAMES, TABLE_I, display_name
from allogrid.report.relative import MOVING_VS_BASE, Relative
from allogrid.report.results import Entry

NA = "n/a"
# the mark after a network's name: a residual head on the frame fed (none: the original
# output); a hybrid row says so in words, since it is another system than the paper's
MARKS = {"residual": " ‡", "hybrid": " (hybrid)"}
TEX_MARKS = {"residual": r"$^\ddagger$", "hybrid": " (hybrid)"}
# and whether it held the static channel at its base's
HOLD_MARK, TEX_HOLD_MARK = " ¶", r"$^\P$"
NOTES = {"residual": "‡ residual head: the network predicts the change to the frame it was fed (its base: persistence)",
         "hybrid": "hybrid: the network predicts a change to the filter's extrapolation of each output frame, spread "
                   "as the `extrapolation_spread` baseline's (its base)"}
VS_TITLE, TEX_VS_TITLE = "MSE vs base (↓1)", r"MSE / base"
# (metric key in the evaluate JSON, column title, scale, paper column index or None)
COLUMNS = (
    ("mse", "MSE x10^-2 (↓)", 100.0, 0),
    ("ssim", "SSIM (↑)", 1.0, 1),
    ("lpips", "LPIPS (↓)", 1.0, 2),
    ("dyn_survival", "dyn. survival (→1)", 1.0, None),
    ("static_iou", "static IoU (↑)", 1.0, None),
    ("dyn_mse", "dyn. MSE (↓)", 1.0, None),
    ("dyn_recall", "dyn. recall (↑)", 1.0, None),
    ("dyn_precision", "dyn. precision (↑)", 1.0, None),
    ("epe", "EPE m/s (↓)", 1.0, None),
    ("epe_coverage", "EPE coverage (↑)", 1.0, None),
)


def _fmt(v: float | None, digits: int = 3) -> str:
    return NA if v is None else f"{v:.{digits}f}"


def cell(entry: Entry, metric: str, scale: float) -> tuple[float | None, float | None, float | None]:
    """(value, CI low, CI high); with several seeds the value is their mean and the
    interval is the first seed's (see ``spread`` for the seed-to-seed variation)."""
    m = entry.metric(metric)
    mean = entry.mean(metric)
    if m is None or mean is None:
        return None, None, None
    lo, hi = m["ci95"]
    return (mean * scale, None if lo is None else lo * scale, None if hi is None else hi * scale)


def spread(entry: Entry, metric: str, scale: float) -> float | None:
    sd = entry.seed_sd(metric)
    return None if sd is None else sd * scale


def _shown(entry: Entry, metric: str, scale: float) -> str:
    mean, lo, hi = cell(entry, metric, scale)
    sd = spread(entry, metric, scale)
    if sd is not None:
        return f"{_fmt(mean)} ± {sd:.3f} ({entry.n_seeds} seeds)"
    ci = "" if lo is None or hi is None else f" [{lo:.3f}, {hi:.3f}]"
    return _fmt(mean) + ci


def paper_value(entry: Entry, index: int | None) -> float | None:
    row = TABLE_I.get((entry.net, entry.frame))
    return None if row is None or index is None else row[index]


def _vs_shown(rel: Relative | None) -> str:
    return NA if rel is None else f"{rel.value:.4f} [{rel.lo:.4f}, {rel.hi:.4f}]"


def row_name(e: Entry, tex: bool = False) -> str:
    name = _tex_escape(display_name(e.net)) if tex else display_name(e.net)
    if e.baseline:
        return name + " (baseline)"
    return (name + (TEX_MARKS if tex else MARKS).get(e.head or "", "")
            + ((TEX_HOLD_MARK if tex else HOLD_MARK) if e.hold_static else ""))


def header_lines(info: dict[str, str], horizon_s: float | None) -> list[str]:
    h = NA if horizon_s is None else f"{horizon_s:g} s"
    return [f"Dataset: {info['dataset']}; profile: {info['profile']}; commit: {info['commit']}; "
            f"test sequences: {info['test_sequences']}; averages over the {h} horizon, "
            "[95% bootstrap CI over test sequences] (several seeds: mean ± sd over seeds); "
            "paper: Asghar et al., Table I (nuScenes)."]


def markdown(entries: list[Entry], info: dict[str, str], horizon_s: float | None,
             vs_base: dict[str, Relative | None]) -> str:
    titles = ["Network"]
    for metric, title, _, paper in COLUMNS:
        titles.append(title)
        if paper is not None:
            titles.append("paper")
        if metric == "mse":
            titles.append(VS_TITLE)
    lines = [*header_lines(info, horizon_s), ""]
    for frame in dict.fromkeys(e.frame for e in entries):
        lines += [f"**{FRAME_NAMES.get(frame, frame)}**", "", "| " + " | ".join(titles) + " |",
                  "|" + "|".join(["---"] + ["---:"] * (len(titles) - 1)) + "|"]
        for e in (e for e in entries if e.frame == frame):
            row = [row_name(e)]
            for metric, _, scale, paper in COLUMNS:
                row.append(_shown(e, metric, scale))
                if paper is not None:
                    row.append(_fmt(paper_value(e, paper)))
                if metric == "mse":
                    row.append(_vs_shown(vs_base.get(e.key)))
            lines.append("| " + " | ".join(row) + " |")
        lines.append("")
    heads = [h for h in NOTES if any(e.head == h for e in entries)]
    held = ["¶ static channel held: the change leaves P(static) at its base's"] if any(
        e.hold_static for e in entries) else []
    if heads or held:
        lines += ["; ".join([NOTES[h] for h in heads] + held)
                  + " (not in the paper; docs/models.md). Rows without a mark use the networks' original outputs.", ""]
    lines += [f"{VS_TITLE}: the row's MSE relative to its base's on the same test windows [95% paired bootstrap "
              "interval over test sequences]; the base is persistence for original outputs, a residual head on the "
              "frame fed and the other baselines, the spread extrapolation for a hybrid row. Below 1 with the "
              "interval excluding 1: a gain over the base the test windows support.", "",
              "dyn. MSE, recall, precision: the moving part alone (not in the paper; docs/evaluation.md): the MSE of "
              "P(dynamic) over the cells dynamic (P >= 0.5) in the truth or the prediction, and the share of the "
              "truth's dynamic cells with a predicted one within one cell, and of the predicted ones with a true one "
              "within one cell; their paired comparisons with the base are in table.csv.", "",
              "EPE: the velocity end-point error (not in the paper; docs/evaluation.md) of the rows that predict a "
              "velocity field (the filter's extrapolations: each moved mass keeps its velocity; n/a for the others), "
              "against the filter's own velocity at each future frame: the mean norm of the difference [m/s] over "
              "the truth's dynamic cells with a velocity estimate where the prediction has a velocity; EPE coverage: "
              "the share of those cells where it has one.", ""]
    baseline_spreads = sorted({e.result.get("net_config", {}).get("spread_px") for e in entries
                               if e.net == "extrapolation_spread" and e.result} - {None})
    if baseline_spreads:
        lines += ["Filter extrapolation, spread: the filter's extrapolation with each step's moved dynamic mass "
                  "blurred by a Gaussian of sigma " + " or ".join(f"{s:g}" for s in baseline_spreads)
                  + " px x the step (`evaluate.extrapolation_spread_px`; not in the paper; docs/evaluation.md).", ""]
    return "\n".join(lines)


def csv_text(entries: list[Entry], vs_base: dict[str, Relative | None],
             moving_vs: dict[str, dict[str, Relative | None]] | None = None) -> str:
    """Every column of Table I with its interval and spread; ``moving_vs``
    (``relative.all_moving_vs_base``) adds each moving-part score against the base."""
    moving_vs = moving_vs or {}
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    head = ["frame", "net", "name", "baseline", "head", "residual", "residual_base", "hold_static",
            "n_sequences", "n_seeds"]
    for metric, _, _scale, paper in COLUMNS:
        name = "mse_x100" if metric == "mse" else metric
        head += [name, f"{name}_lo", f"{name}_hi", f"{name}_seed_sd"] + ([f"{name}_paper"] if paper is not None else [])
        if metric == "mse":
            head += ["base", "mse_vs_base", "mse_vs_base_lo", "mse_vs_base_hi"]
        if metric in moving_vs:
            vs = metric + VS_SUFFIX[MOVING_VS_BASE[metric]]
            head += [vs, f"{vs}_lo", f"{vs}_hi"]
    w.writerow(head)
    for e in entries:
        row = [e.frame, e.net, display_name(e.net), int(e.baseline), e.head or NA, int(e.residual),
               e.residual_base or NA, int(e.hold_static), NA if e.result is None else e.result["n_sequences"],
               e.n_seeds]
        for metric, _, scale, paper in COLUMNS:
            row += [NA if v is None else f"{v:.6g}" for v in (*cell(e, metric, scale), spread(e, metric, scale))]
            if paper is not None:
                p = paper_value(e, paper)
                row.append(NA if p is None else p)
            if metric == "mse":
                rel = vs_base.get(e.key)
                row += [NA] * 4 if rel is None else [rel.base, *(f"{v:.6g}" for v in (rel.value, rel.lo, rel.hi))]
            if metric in moving_vs:
                rel = moving_vs[metric].get(e.key)
                row += [NA] * 3 if rel is None else [f"{v:.6g}" for v in (rel.value, rel.lo, rel.hi)]
        w.writerow(row)
    return buf.getvalue()


def _tex_escape(s: str) -> str:
    return s.replace("\\", r"\textbackslash{}").replace("_", r"\_").replace("%", r"\%").replace("&", r"\&").replace("#", r"\#")


def latex(entries: list[Entry], info: dict[str, str], horizon_s: float | None,
          vs_base: dict[str, Relative | None]) -> str:
    n_cols = 2 + sum(2 if p is not None else 1 for *_, p in COLUMNS)
    titles = [r"\textbf{Network}"]
    tex_titles = {"mse": r"MSE $\times10^{-2}\downarrow$", "ssim": r"SSIM $\uparrow$", "lpips": r"LPIPS $\downarrow$",
                  "dyn_survival": r"dyn.\ surv.", "static_iou": r"static IoU $\uparrow$",
                  "dyn_mse": r"dyn.\ MSE $\downarrow$", "dyn_recall": r"dyn.\ rec.\ $\uparrow$",
                  "dyn_precision": r"dyn.\ prec.\ $\uparrow$", "epe": r"EPE m/s $\downarrow$",
                  "epe_coverage": r"EPE cov.\ $\uparrow$"}
    for metric, _, _, paper in COLUMNS:
        titles.append(tex_titles[metric])
        if paper is not None:
            titles.append("paper")
        if metric == "mse":
            titles.append(TEX_VS_TITLE)
    out = ["% " + _tex_escape(line) for line in header_lines(info, horizon_s)]
    out += [r"\begin{tabular}{l" + "r" * (n_cols - 1) + "}", r"\hline", " & ".join(titles) + r" \\", r"\hline"]
    for frame in dict.fromkeys(e.frame for e in entries):
        out.append(rf"\multicolumn{{{n_cols}}}{{c}}{{\textbf{{{FRAME_NAMES.get(frame, frame)}}}}} \\ \hline")
        for e in (e for e in entries if e.frame == frame):
            row = [row_name(e, tex=True)]
            for metric, _, scale, paper in COLUMNS:
                sd = spread(e, metric, scale)
                row.append(_fmt(cell(e, metric, scale)[0]) + ("" if sd is None else rf" $\pm$ {sd:.3f}"))
                if paper is not None:
                    row.append(_fmt(paper_value(e, paper)))
                if metric == "mse":
                    row.append(_vs_shown(vs_base.get(e.key)))
            out.append(" & ".join(row) + r" \\")
        out.append(r"\hline")
    out.append(r"\end{tabular}")
    return "\n".join(out) + "\n"
