"""Table I, Fig. 3 and Fig. 4 (and the beyond-paper measures) from the evaluation outputs.

Reads ``<metrics>/<net>_<frame>.json`` and ``<predictions>/<net>_<frame>.npz`` of every
network in ``train.nets`` and baseline in ``evaluate.baselines`` for every frame in
``train.frames`` (missing ones become "n/a") and writes, under ``--out``:
``table.md``, ``table.csv``, ``table.tex``, ``metrics.json`` (DVC metrics),
``plots/`` (fig3.png, beyond.png, table1.png, horizon.csv, horizon/<net>_<frame>.csv) and
``figures/`` (fig4_<frame>_<k>.png, anim_<frame>_<k>.gif).
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--metrics", default=["results/metrics"], nargs="+",
                        help="folder(s) of evaluate JSONs; several folders = several training seeds")
    parser.add_argument("--predictions", default="results/predictions", help="folder of evaluate npz files")
    parser.add_argument("--data", default="resources/sequences",
                        help="sequences folder: its <frame>/meta.json names the test scenes")
    parser.add_argument("--out", default="results", help="output folder")


def run(args: argparse.Namespace) -> int:
    from allogrid.atomic import atomic_path, write_text_atomic
    from allogrid.params import load
    from allogrid.report import dvc_outputs, figures, paired, plots, table
    from allogrid.report.provenance import describe
    from allogrid.report.results import load_entries, load_predictions
    from allogrid.sequences import read_meta
    from allogrid.writable import check_outputs

    params = load(args.params)
    rp = params["report"]
    out = Path(args.out)
    check_outputs(files=[out / name for name in ("table.md", "table.csv", "table.tex", "metrics.json")],
                  folders=[out / "plots", out / "figures"])
    entries = load_entries(args.metrics, params)
    done = [e for e in entries if e.result is not None]
    n_seq = sorted({e.result["n_sequences"] for e in done})
    horizons = sorted({e.result["frames_out"] * e.result["dt_s"] for e in done})
    horizon_s = horizons[-1] if horizons else None
    windows = {}
    for frame in params["train"]["frames"]:
        meta_path = Path(args.data) / frame / "meta.json"
        if meta_path.is_file():
            windows[frame] = read_meta(meta_path.parent, frame).get("test", {}).get("windows")
    scenes = {w.get("scene") for ws in windows.values() if ws for w in ws}
    info = describe(params, n_seq[0] if len(n_seq) == 1 else (None if not n_seq else "/".join(map(str, n_seq))),
                    len(scenes) if scenes else None)
    log.info("report: %d of %d models evaluated", len(done), len(entries))
    # every input read, and refused if corrupt, before anything is written: a bad file
    # must not leave the plots of this run beside the figures and tables of the last
    predictions = {}
    for frame in params["train"]["frames"]:
        predictions[frame] = {}
        for e in (e for e in entries if e.frame == frame):
            z = load_predictions(args.predictions, e)
            if z is not None and len(z["indices"]):
                predictions[frame][e.net] = z

    with atomic_path(out / "plots", directory=True) as tmp:
        plots.horizon_grid(entries, plots.PAPER_PANELS, tmp / "fig3.png", rp["plot_step_s"], rp["dpi"],
                           f"Fig. 3: metrics per horizon ({info['dataset']}, profile {info['profile']})")
        plots.horizon_grid(entries, plots.BEYOND_PANELS, tmp / "beyond.png", None, rp["dpi"],
                           "Beyond the paper: dynamic occupancy kept and static structure kept")
        plots.table_vs_paper(entries, tmp / "table1.png", rp["dpi"])
        (tmp / "horizon.csv").write_text(dvc_outputs.horizon_csv_all(entries))
        (tmp / "horizon").mkdir()
        for e in done:
            (tmp / "horizon" / f"{e.key}.csv").write_text(dvc_outputs.horizon_csv_model(e))

    with atomic_path(out / "figures", directory=True) as tmp:
        for frame in params["train"]["frames"]:
            figures.qualitative(frame, predictions[frame], rp["figure_horizons_s"], tmp, rp["gif_fps"], rp["dpi"],
                                windows.get(frame))

    # the paired allo - ego comparison needs both test sets to hold the same windows in order
    same_windows = windows.get("allo") is not None and windows.get("allo") == windows.get("ego")
    diffs = paired.allo_minus_ego(entries) if same_windows else []
    write_text_atomic(out / "table.md", table.markdown(entries, info, horizon_s) + "\n" + paired.markdown(diffs))
    write_text_atomic(out / "table.csv", table.csv_text(entries))
    write_text_atomic(out / "table.tex", table.latex(entries, info, horizon_s))
    write_text_atomic(out / "metrics.json", dvc_outputs.metrics_json(entries))
    return 0
