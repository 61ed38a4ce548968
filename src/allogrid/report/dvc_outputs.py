"""Files made for DVC: a flat metrics summary (``dvc metrics diff``) and per-horizon CSVs
(``dvc plots diff``), one long file for all models and one small file per model."""

from __future__ import annotations

import csv
import io
import json

from allogrid.metrics.names import METRICS
from allogrid.report.relative import Relative
from allogrid.report.results import Entry

# the name of a moving-part score's comparison with the base, by its kind (as table.csv's)
VS_SUFFIX = {"ratio": "_vs_base", "difference": "_minus_base"}


def metrics_summary(entries: list[Entry], vs_base: dict[str, Relative | None],
                    moving_vs: dict[str, dict[str, Relative | None]] | None = None) -> dict:
    """{"<net>_<frame>": {metric: horizon average (mean over seeds)}}; MSE as x10^-2, and the
    MSE relative to the model's base with its paired interval (``mse_vs_base``, ``_lo``, ``_hi``),
    and so each moving-part score of ``moving_vs`` (``dyn_mse_vs_base``, ``dyn_recall_minus_base``, ...)."""
    moving_vs = moving_vs or {}
    out = {}
    for e in entries:
        if e.result is None:
            continue
        row = {}
        for m in METRICS:
            v = e.mean(m)
            row["mse_x100" if m == "mse" else m] = None if v is None else round(v * (100 if m == "mse" else 1), 6)
        rel = vs_base.get(e.key)
        if rel is not None:
            row.update(mse_vs_base=round(rel.value, 6), mse_vs_base_lo=round(rel.lo, 6),
                       mse_vs_base_hi=round(rel.hi, 6))
        for metric, by_key in moving_vs.items():
            rel = by_key.get(e.key)
            if rel is not None:
                name = metric + VS_SUFFIX[rel.kind]
                row.update({name: round(rel.value, 6), f"{name}_lo": round(rel.lo, 6), f"{name}_hi": round(rel.hi, 6)})
        row["n_sequences"] = e.result["n_sequences"]
        row["n_seeds"] = e.n_seeds
        out[e.key] = row
    return out


def metrics_json(entries: list[Entry], vs_base: dict[str, Relative | None],
                 moving_vs: dict[str, dict[str, Relative | None]] | None = None) -> str:
    return json.dumps(metrics_summary(entries, vs_base, moving_vs), indent=1) + "\n"


def horizon_rows(entry: Entry) -> list[list]:
    if entry.result is None:
        return []
    curves = {m: entry.metric(m) for m in METRICS}
    h = curves["mse"]["horizon_s"]
    return [[t, *(curves[m]["per_horizon"][k] for m in METRICS)] for k, t in enumerate(h)]


def _csv(header: list[str], rows: list[list]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows([["" if v is None else v for v in r] for r in rows])
    return buf.getvalue()


def horizon_csv_all(entries: list[Entry]) -> str:
    """Long format: horizon_s, model, frame, then one column per metric (MSE unscaled)."""
    rows = [[r[0], e.net, e.frame, *r[1:]] for e in entries for r in horizon_rows(e)]
    return _csv(["horizon_s", "model", "frame", *METRICS], rows)


def horizon_csv_model(entry: Entry) -> str:
    return _csv(["horizon_s", *METRICS], horizon_rows(entry))
