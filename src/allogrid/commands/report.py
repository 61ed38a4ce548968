"""Table I, Fig. 3 and Fig. 4 (and the beyond-paper measures) from the evaluation outputs.

Reads ``<metrics>/<net>_<frame>.json`` and ``<predictions>/<net>_<frame>.npz`` of every
network in ``train.nets`` and baseline in ``evaluate.baselines`` for every frame in
``train.frames`` (missing ones become "n/a") and writes, under ``--out``:
``table.md`` (with the generated findings), ``findings.md``, ``table.csv``, ``table.tex``,
``metrics.json`` (DVC metrics),
``plots/`` (fig3.png, beyond.png, table1.png, horizon.csv, horizon/<net>_<frame>.csv, horizons.md: the
metrics at Fig. 3's horizons, for the docs' results page) and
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


# what the two frames' sequences share when they come from one run: the same grid files,
# rendered at the same sizes over the same side and period (only the view differs)
SHARED_META = ("sizes", "channels", "size_m", "dt_s", "grids")


def _first_difference(key: str, a, b) -> tuple[str, object, object]:
    """The dotted key of the first leaf at which two parsed JSON values differ, and both leaves
    (a whole grids record in a message would hide the one parameter that differs)."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(a.keys() | b.keys()):
            if a.get(k) != b.get(k):
                return _first_difference(f"{key}.{k}", a.get(k), b.get(k))
    return key, a, b


def _check_sequences(metas: dict, entries) -> None:
    """Refuse sequences records of another run than each other or than the scores: Table I
    sets the frames side by side and the paired table subtracts them window by window."""
    from allogrid.errors import AllogridError

    if "allo" in metas and "ego" in metas:
        (allo_path, allo), (ego_path, ego) = metas["allo"], metas["ego"]
        for key in SHARED_META:
            if allo.get(key) != ego.get(key):
                where, a, b = _first_difference(key, allo.get(key), ego.get(key))
                raise AllogridError(
                    f"{ego_path} has `{where}` = {b!r}, but {allo_path} has {a!r}: expected the two frames' "
                    "sequences of one run of `allogrid sequences` (made from the same grids): rerun the stages "
                    "that write them")
    for e in entries:
        if e.result is None or e.frame not in metas:
            continue
        meta_path, meta = metas[e.frame]
        count = meta.get("test", {}).get("count")
        if count is not None and count != e.result["n_sequences"]:
            raise AllogridError(
                f"{e.paths[0]} scores n_sequences = {e.result['n_sequences']} test sequences, but {meta_path} lists "
                f"{count}: expected the evaluation of these sequences; rerun the stages that write them")
        if meta.get("dt_s") is not None and meta["dt_s"] != e.result["dt_s"]:
            raise AllogridError(
                f"{e.paths[0]} was evaluated at dt_s = {e.result['dt_s']!r}, but {meta_path} has dt_s = "
                f"{meta['dt_s']!r}: expected the evaluation of these sequences; rerun the stages that write them")


def run(args: argparse.Namespace) -> int:
    from allogrid.atomic import atomic_path, write_text_atomic
    from allogrid.params import load
    from allogrid.progress import progress
    from allogrid.report import dvc_outputs, figures
    from allogrid.report.paper import use_network_names
    from allogrid.report.provenance import describe
    from allogrid.report.results import load_entries, load_predictions
    from allogrid.sequences.files import read_meta
    from allogrid.writable import check_outputs

    params = load(args.params)
    use_network_names(params)
    rp = params["report"]
    frames = params["train"]["frames"]
    out = Path(args.out)
    check_outputs(files=[out / name for name in ("table.md", "findings.md", "table.csv", "table.tex", "metrics.json")],
                  folders=[out / "plots", out / "figures"])
    # "read and check everything before writing anything": every input is read and refused
    # if corrupt or of another run here, and every text is composed, so that a bad file
    # leaves nothing behind (not the plots of this run beside the figures of the last)
    # read, compare, plots, a figure set per frame
    steps = progress(total=3 + len(frames), desc="report", unit="step")
    entries = load_entries(args.metrics, params)
    done = [e for e in entries if e.result is not None]
    n_seq = sorted({e.result["n_sequences"] for e in done})
    horizons = sorted({e.result["frames_out"] * e.result["dt_s"] for e in done})
    horizon_s = horizons[-1] if horizons else None
    metas = {}
    for frame in frames:
        meta_path = Path(args.data) / frame / "meta.json"
        if meta_path.is_file():
            metas[frame] = (meta_path, read_meta(meta_path.parent, frame))
    _check_sequences(metas, entries)
    windows = {frame: meta.get("test", {}).get("windows") for frame, (_, meta) in metas.items()}
    scenes = {w.get("scene") for ws in windows.values() if ws for w in ws}
    info = describe(params, n_seq[0] if len(n_seq) == 1 else (None if not n_seq else "/".join(map(str, n_seq))),
                    len(scenes) if scenes else None, sequences_meta=next((m for _, m in metas.values()), None))
    log.info("report: %d of %d models evaluated", len(done), len(entries))
    predictions = {}
    for frame in frames:
        predictions[frame] = {}
        # a model without scores is still checked against its frame's (all share one run)
        of_frame = next((e.result for e in done if e.frame == frame), None)
        for e in (e for e in entries if e.frame == frame):
            z = load_predictions(args.predictions, e, e.result or of_frame)
            if z is not None and len(z["indices"]):
                predictions[frame][e.net] = z
    steps.update()

    # the paired allo - ego comparison needs both test sets to hold the same windows in order
    same_windows = windows.get("allo") is not None and windows.get("allo") == windows.get("ego")
    texts = _texts(entries, info, horizon_s, same_windows)
    horizon_csvs = {e.key: dvc_outputs.horizon_csv_model(e) for e in done}
    steps.update()

    # both folders are drawn in full before either replaces the last run's, and the tables
    # are written last, once nothing but a rename is left to fail
    with atomic_path(out / "plots", directory=True) as plots_tmp, \
            atomic_path(out / "figures", directory=True) as figures_tmp:
        _plots(entries, info, rp, horizon_csvs, plots_tmp)
        steps.update()
        for frame in frames:
            figures.qualitative(frame, predictions[frame], rp["figure_horizons_s"], figures_tmp, rp["gif_fps"],
                                rp["dpi"], windows.get(frame))
            steps.update()
        for name, text in texts.items():
            write_text_atomic(out / name, text)
    steps.close()
    return 0


def _texts(entries, info: dict, horizon_s: float | None, same_windows: bool) -> dict[str, str]:
    """Every table and text file of the report, by name: Table I with the findings, the paired
    allo - ego table and the moving part against each base; the CSV, LaTeX and DVC metrics."""
    from allogrid.report import dvc_outputs, findings, moving_table, paired, relative, table

    diffs, left_out = paired.allo_minus_ego(entries) if same_windows else ([], [])
    vs_base = relative.all_vs_base(entries)
    moving_vs = relative.all_moving_vs_base(entries)
    found = findings.markdown(entries, vs_base, same_windows)
    return {"table.md": "\n".join(filter(None, [table.markdown(entries, info, horizon_s, vs_base), found,
                                               paired.markdown(diffs, left_out),
                                               moving_table.markdown(entries, moving_vs)])),
            "findings.md": found or "No trained network was evaluated: nothing to compare.\n",
            "table.csv": table.csv_text(entries, vs_base, moving_vs),
            "table.tex": table.latex(entries, info, horizon_s, vs_base),
            "metrics.json": dvc_outputs.metrics_json(entries, vs_base, moving_vs)}


def _plots(entries, info: dict, rp: dict, horizon_csvs: dict[str, str], plots_tmp: Path) -> None:
    """Fig. 3, the beyond-paper panels, Table I against the paper and the horizon tables."""
    from allogrid.report import dvc_outputs, plots
    from allogrid.report.horizons import markdown as horizons_markdown

    plots.horizon_grid(entries, plots.FIG3_PANELS, plots_tmp / "fig3.png", rp["plot_step_s"], rp["dpi"],
                       f"Fig. 3: metrics per horizon ({info['dataset']}, profile {info['profile']})")
    plots.horizon_grid(entries, plots.BEYOND_PANELS, plots_tmp / "beyond.png", None, rp["dpi"],
                       "Beyond the paper: dynamic occupancy kept and static structure kept")
    plots.table_vs_paper(entries, plots_tmp / "table1.png", rp["dpi"])
    (plots_tmp / "horizon.csv").write_text(dvc_outputs.horizon_csv_all(entries))
    (plots_tmp / "horizons.md").write_text(horizons_markdown(entries, info, rp["plot_step_s"]))
    (plots_tmp / "horizon").mkdir()
    for key, text in horizon_csvs.items():
        (plots_tmp / "horizon" / f"{key}.csv").write_text(text)
