"""End to end on tiny real-shaped arrays: `allogrid evaluate` for the baselines, then `allogrid report`."""

from __future__ import annotations

import csv
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from allogrid import cli
from allogrid.metrics.lpips import LPIPS, LPIPS_FORMAT

ROOT = Path(__file__).resolve().parents[1]
N, T, SIZE = 4, 35, 32
FRAMES_IN = 10  # params.yaml's sequence.frames_in


def write_sequences(root: Path, frame: str, seed: int) -> None:
    """What the sequences stage writes for one frame kind, with a moving agent and static walls."""
    rng = np.random.default_rng(seed)
    d = root / frame
    d.mkdir(parents=True)
    frames = np.zeros((N, T, 3, SIZE, SIZE), np.uint8)
    frames[:, :, 0] = 120
    frames[:, :, 2, :, :3] = 240
    frames[:, :, 2, :, -3:] = 240
    for t in range(T):
        frames[:, t, 1, 10:14, 8 + t // 3: 12 + t // 3] = 230
    frames[:, :, 2] += (rng.random((N, 1, SIZE, SIZE)) > 0.97).astype(np.uint8) * 10
    mask = np.ones((N, T, SIZE, SIZE), bool)
    mask[:, :, :, -2:] = False
    frames *= mask[:, :, None]
    pose = np.zeros((N, T, 3))
    pose[2, :, 2] = np.linspace(0, 1.0, T)   # sequence 2 turns
    # the filter's velocity on the agent: 1/3 px per frame to the right = 1/3 * 0.5 m / 0.1 s
    velocity = np.zeros((N, T, 2, SIZE, SIZE), np.float16)
    velocity[:, :, 0] = (frames[:, :, 1] > 0) * (0.5 / 3 / 0.1)
    np.save(d / f"test_last_input_velocity_{SIZE}.npy", velocity[:, FRAMES_IN - 1])
    np.save(d / f"test_future_velocity_{SIZE}.npy", velocity[:, FRAMES_IN:] * mask[:, FRAMES_IN:, None])
    np.save(d / f"test_{SIZE}.npy", frames)
    np.save(d / f"test_mask_{SIZE}.npy", mask)
    np.save(d / "test_ego_pose.npy", pose)
    windows = [{"scene": f"scene-{i // 2:04d}", "start_frame": 35 * (i % 2)} for i in range(N)]
    (d / "meta.json").write_text(json.dumps({"frame": frame, "size_m": SIZE * 0.5, "dt_s": 0.1,
                                             "velocity": {"frame": FRAMES_IN - 1},
                                             "future_velocity": {"size": SIZE, "first_frame": FRAMES_IN},
                                             "train": {"count": 12, "paper_count": 4250, "scenes_without_window": [],
                                                       "windows": [{"scene": "scene-0100", "start_frame": 0}] * 12},
                                             "test": {"count": N, "windows": windows, "paper_count": 750,
                                                      "scenes_without_window": ["scene-0009"]}}))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("run")
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    params["evaluate"].update(bootstrap_samples=50, batch_size=3, device="cpu")
    params["evaluate"]["qualitative_sequences"] = 2
    params["report"]["dpi"] = 40
    (root / "params.yaml").write_text(yaml.safe_dump(params))
    for i, frame in enumerate(("allo", "ego")):
        write_sequences(root / "sequences", frame, i)
    torch.manual_seed(0)
    torch.save({"state_dict": LPIPS().state_dict(), "format": LPIPS_FORMAT, "source": "tests",
                "source_sha256": params["evaluate"]["lpips_sha256"]}, root / "lpips.pt")
    for net in params["evaluate"]["baselines"]:
        for frame in ("allo", "ego"):
            rc = cli.main(["evaluate", "--params", str(root / "params.yaml"), "--net", net, "--frame", frame,
                           "--data", str(root / "sequences"), "--models", str(root / "models"),
                           "--lpips", str(root / "lpips.pt"), "--out", str(root / "metrics" / f"{net}_{frame}.json"),
                           "--per-frame", str(root / "metrics" / f"{net}_{frame}_per_frame.csv"),
                           "--predictions", str(root / "predictions" / f"{net}_{frame}.npz")])
            assert rc == 0
    rc = cli.main(["report", "--params", str(root / "params.yaml"), "--metrics", str(root / "metrics"),
                   "--predictions", str(root / "predictions"), "--data", str(root / "sequences"),
                   "--out", str(root / "results")])
    assert rc == 0
    return root


def test_evaluate_outputs(run_dir):
    result = json.loads((run_dir / "metrics" / "persistence_allo.json").read_text())
    assert result["n_sequences"] == N and result["input_size"] == SIZE
    mse = result["metrics"]["mse"]
    assert len(mse["per_horizon"]) == 25 and mse["ci95"][0] <= mse["mean"] <= mse["ci95"][1]
    # persistence of a moving agent: error grows, dynamic mass stays (the agent is just misplaced)
    assert mse["per_horizon"][0] < mse["per_horizon"][-1]
    assert result["metrics"]["dyn_survival"]["mean"] == pytest.approx(1.0, abs=0.05)
    assert result["qualitative_sequences"][0] == 2
    with open(run_dir / "metrics" / "persistence_allo_per_frame.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == N * 25 and float(rows[0]["horizon_s"]) == pytest.approx(0.1)
    z = np.load(run_dir / "predictions" / "persistence_allo.npz")
    assert z["predictions"].shape == (2, 25, 3, SIZE, SIZE) and z["indices"].tolist()[0] == 2
    assert not z["predictions"][..., -2:].any()          # masked like the targets


def test_filter_extrapolation_follows_the_agent(run_dir):
    """Moving the agent along the filter's velocity beats holding it where it was."""
    mse = {net: json.loads((run_dir / "metrics" / f"{net}_allo.json").read_text())["metrics"]["mse"]["mean"]
           for net in ("persistence", "extrapolation")}
    assert mse["extrapolation"] < 0.5 * mse["persistence"], mse


def test_table_has_every_row_and_na_for_missing_models(run_dir):
    full = (run_dir / "results" / "table.md").read_text()
    md, paired = full.split("**Allo − ego, paired")
    # the paired section has one row per model scored in both frames
    assert "| Persistence (baseline) |" in paired and "✓" in paired or "Δ MSE" in paired
    assert "profile: default" in md and "commit:" in md and "synth" in md
    # the run's window counts beside the paper's, from the sequences stage's record
    assert (f"test sequences: {N} (the paper: 750; training windows: 12, the paper: 4,250; 1 scene without a "
            "window);") in md
    assert md.count("| PredRNN |") == 2 and "n/a" in md and "Persistence (baseline)" in md
    assert md.count("| Filter extrapolation (baseline) |") == 2
    assert "| 0.882 |" in md  # the paper's allo PredRNN MSE stands beside ours
    with open(run_dir / "results" / "table.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 * 8  # 3 networks + 5 baselines per frame
    lmc = next(r for r in rows if r["net"] == "lmc" and r["frame"] == "ego")
    assert lmc["mse_x100"] == "n/a" and float(lmc["mse_x100_paper"]) == 1.302
    pers = next(r for r in rows if r["net"] == "persistence" and r["frame"] == "allo")
    assert float(pers["mse_x100"]) > 0 and pers["mse_x100_paper"] == "n/a"
    tex = (run_dir / "results" / "table.tex").read_text()
    assert r"\begin{tabular}" in tex and "LMC-Memory" in tex


def test_moving_part_scores_in_the_table_the_csv_and_the_dvc_metrics(run_dir):
    """The dynamic MSE, recall and precision are Table I columns; their comparisons with the base
    are in table.csv and metrics.json, and the filter's extrapolation recalls more of the agent."""
    md = (run_dir / "results" / "table.md").read_text().split("**Allo − ego, paired")[0]
    assert "| dyn. MSE (↓) | dyn. recall (↑) | dyn. precision (↑) |" in md
    with open(run_dir / "results" / "table.csv") as f:
        rows = {(r["net"], r["frame"]): r for r in csv.DictReader(f)}
    extra, pers = rows["extrapolation", "allo"], rows["persistence", "allo"]
    assert float(extra["dyn_recall"]) > float(pers["dyn_recall"])
    assert float(extra["dyn_recall_lo"]) <= float(extra["dyn_recall"]) <= float(extra["dyn_recall_hi"])
    # against persistence on the same windows: recall as a difference, the dynamic MSE as a ratio
    assert float(extra["dyn_recall_minus_base"]) == pytest.approx(float(extra["dyn_recall"]) - float(pers["dyn_recall"]),
                                                                  abs=1e-5)
    assert float(extra["dyn_mse_vs_base"]) < 1 and pers["dyn_mse_vs_base"] == "n/a"
    summary = json.loads((run_dir / "results" / "metrics.json").read_text())
    assert {"dyn_mse", "dyn_recall", "dyn_precision", "dyn_mse_vs_base", "dyn_recall_minus_base_lo",
            "dyn_precision_minus_base_hi"} <= set(summary["extrapolation_ego"])
    with open(run_dir / "results" / "plots" / "horizon" / "cv_allo.csv") as f:
        assert {"dyn_mse", "dyn_recall", "dyn_precision"} <= set(next(csv.DictReader(f)))
    # and in table.md (the docs' results page), below Table I: each row against its base
    moving = (run_dir / "results" / "table.md").read_text().split("**The moving cells against each row's base**")[1]
    line = next(x for x in moving.splitlines() if x.startswith("| Filter extrapolation (baseline) | allo |"))
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[2] == "Persistence"
    assert float(cells[3].split(" [")[0]) == pytest.approx(float(extra["dyn_mse_vs_base"]), abs=5e-4)
    assert float(cells[4].split(" [")[0]) == pytest.approx(float(extra["dyn_recall_minus_base"]), abs=5e-4)
    assert "| Persistence (baseline) | allo |" not in moving  # the base itself has no row


def test_velocity_end_point_error_of_the_extrapolations_and_na_for_the_others(run_dir):
    """The filter's extrapolation carries the agent's velocity, which the filter keeps at every
    future frame: its EPE is about 0 (float16 rounding) over most of the agent; the rows that
    predict no velocity have null and n/a, never 0."""
    scores = {net: json.loads((run_dir / "metrics" / f"{net}_allo.json").read_text())["metrics"]
              for net in ("extrapolation", "extrapolation_spread", "persistence")}
    for net in ("extrapolation", "extrapolation_spread"):
        assert scores[net]["epe"]["mean"] == pytest.approx(0.0, abs=1e-3), net
        assert 0.5 < scores[net]["epe_coverage"]["mean"] <= 1.0, net
    assert scores["persistence"]["epe"]["mean"] is None and scores["persistence"]["epe_coverage"]["mean"] is None
    md = (run_dir / "results" / "table.md").read_text().split("**Allo − ego, paired")[0]
    assert "| EPE m/s (↓) | EPE coverage (↑) |" in md
    with open(run_dir / "results" / "table.csv") as f:
        rows = {(r["net"], r["frame"]): r for r in csv.DictReader(f)}
    assert float(rows["extrapolation", "ego"]["epe_coverage"]) > 0.5
    for net in ("persistence", "cv", "ego_persistence", "predrnn"):
        assert rows[net, "allo"]["epe"] == "n/a" and rows[net, "allo"]["epe_lo"] == "n/a", net
    summary = json.loads((run_dir / "results" / "metrics.json").read_text())
    assert summary["persistence_allo"]["epe"] is None and summary["extrapolation_allo"]["epe"] is not None
    with open(run_dir / "results" / "plots" / "horizon" / "extrapolation_allo.csv") as f:
        first = next(csv.DictReader(f))
    assert float(first["epe"]) == pytest.approx(0.0, abs=1e-3) and float(first["epe_coverage"]) > 0.5
    with open(run_dir / "metrics" / "cv_allo_per_frame.csv") as f:
        assert next(csv.DictReader(f))["epe"] == "nan"


def test_a_baseline_size_without_the_future_velocity_scores_no_epe_and_says_so(run_dir, tmp_path, capsys):
    """The sequences stage keeps the future velocity at the largest size: a baseline run at
    another (evaluate.baseline_input_size) has no reference, so its EPE is null, with a warning."""
    data = tmp_path / "sequences"
    shutil.copytree(run_dir / "sequences" / "allo", data / "allo")
    meta = json.loads((data / "allo" / "meta.json").read_text())
    meta["future_velocity"]["size"] = 2 * SIZE   # as if a larger size were the folder's largest
    (data / "allo" / "meta.json").write_text(json.dumps(meta))
    out = tmp_path / "m.json"
    capsys.readouterr()
    rc = cli.main(["evaluate", "--params", str(run_dir / "params.yaml"), "--net", "extrapolation", "--frame",
                   "allo", "--data", str(data), "--lpips", str(run_dir / "lpips.pt"), "--out", str(out),
                   "--per-frame", str(tmp_path / "m.csv"), "--predictions", str(tmp_path / "m.npz")])
    assert rc == 0
    log = capsys.readouterr().err
    metrics = json.loads(out.read_text())["metrics"]
    assert metrics["epe"]["mean"] is None and metrics["mse"]["mean"] is not None
    assert "the velocity end-point error is not scored" in log and f"future velocity at {2 * SIZE} px" in log


def test_ego_motion_oracle_is_persistence_on_the_allo_grid_and_named_an_oracle(run_dir):
    scores = {net: json.loads((run_dir / "metrics" / f"{net}_allo.json").read_text())["metrics"]
              for net in ("persistence", "ego_persistence")}
    assert scores["ego_persistence"] == scores["persistence"]
    ego = {net: json.loads((run_dir / "metrics" / f"{net}_ego.json").read_text())["metrics"]["mse"]["per_sequence"]
           for net in ("persistence", "ego_persistence")}
    # the test windows' ego stands still but in sequence 2, which turns: only there do they differ
    differs = [a != b for a, b in zip(ego["persistence"]["num"], ego["ego_persistence"]["num"], strict=True)]
    assert differs == [False, False, True, False]
    md, paired = (run_dir / "results" / "table.md").read_text().split("**Allo − ego, paired")
    assert md.count("| Ego-motion persistence (oracle) (baseline) |") == 2
    # how much of each allo - ego gap the ego's own motion accounts for, in the findings and under the pairs
    assert "the oracle of the ego's own motion" in md and "Persistence " in md.split("the oracle of the ego's")[1]
    # here allo and ego hold the same pictures, so persistence has no gap to share out
    assert "Persistence (baseline) | +0.000 [+0.000, +0.000]" in paired
    assert "the ego's own motion accounts for" not in paired


def test_the_oracle_share_of_persistences_gap():
    from allogrid.report.paired import Difference, oracle_share

    diffs = [Difference("persistence", True, "mse", -0.4, -0.5, -0.3, -1),
             Difference("ego_persistence", True, "mse", -0.1, -0.15, -0.05, -1)]
    line = oracle_share(diffs)[1]
    assert "gap (-0.400 ×10⁻²), the ego's own motion accounts for -0.300 (75 %)" in line
    assert "Ego-motion persistence (oracle), given the future ego poses, is -0.100" in line
    assert oracle_share(diffs[:1]) == []


def test_spread_baseline_records_its_spread_and_the_table_names_it(run_dir):
    """The spread baseline takes its sigma from evaluate.extrapolation_spread_px, records it
    with its scores, predicts other frames than the sharp extrapolation, and Table I says what it is."""
    params = yaml.safe_load((run_dir / "params.yaml").read_text())
    spread_px = params["evaluate"]["extrapolation_spread_px"]
    assert spread_px > 0
    result = json.loads((run_dir / "metrics" / "extrapolation_spread_allo.json").read_text())
    assert result["baseline"] and result["net_config"] == {"spread_px": spread_px}
    sharp = np.load(run_dir / "predictions" / "extrapolation_allo.npz")["predictions"]
    spread = np.load(run_dir / "predictions" / "extrapolation_spread_allo.npz")["predictions"]
    assert sharp.shape == spread.shape
    # the blur moves dynamic mass (G) only; static and unknown are held by both
    assert np.abs(sharp[:, :, 1].astype(int) - spread[:, :, 1]).max() > 0
    assert np.array_equal(sharp[:, :, [0, 2]], spread[:, :, [0, 2]])
    md = (run_dir / "results" / "table.md").read_text().split("**Allo − ego, paired")[0]
    assert md.count("| Filter extrapolation, spread (baseline) |") == 2
    assert f"sigma {spread_px:g} px x the step (`evaluate.extrapolation_spread_px`" in md


def test_dvc_files(run_dir):
    summary = json.loads((run_dir / "results" / "metrics.json").read_text())
    assert set(summary) == {f"{net}_{frame}" for net in ("persistence", "cv", "extrapolation", "extrapolation_spread",
                                                         "ego_persistence") for frame in ("allo", "ego")}
    assert {"mse_x100", "ssim", "lpips", "dyn_survival", "static_iou"} <= set(summary["cv_ego"])
    # each model against its base on the same windows, for `dvc metrics diff`; persistence has none
    assert summary["cv_ego"]["mse_vs_base_lo"] <= summary["cv_ego"]["mse_vs_base"] <= summary["cv_ego"]["mse_vs_base_hi"]
    assert "mse_vs_base" not in summary["persistence_ego"]
    with open(run_dir / "results" / "plots" / "horizon.csv") as f:
        rows = list(csv.DictReader(f))
    assert rows[0].keys() >= {"horizon_s", "model", "frame", "mse", "ssim", "lpips"}
    assert len(rows) == 10 * 25
    assert (run_dir / "results" / "plots" / "horizon" / "cv_allo.csv").is_file()


def test_plots_and_figures(run_dir):
    for name in ("fig3.png", "beyond.png", "table1.png"):
        assert (run_dir / "results" / "plots" / name).stat().st_size > 1000
    from PIL import Image

    from allogrid.report.plots import FIG3_PANELS

    # Fig. 3 is the paper's three rows of panels and the dynamic recall below them: one row
    # (2.2 in) taller than the beyond-paper figure's three, over the same models
    assert [metric for metric, _, _ in FIG3_PANELS] == ["mse", "ssim", "lpips", "dyn_recall"]
    dpi = yaml.safe_load((run_dir / "params.yaml").read_text())["report"]["dpi"]
    with Image.open(run_dir / "results" / "plots" / "fig3.png") as fig3, \
            Image.open(run_dir / "results" / "plots" / "beyond.png") as beyond:
        assert fig3.size[0] == beyond.size[0]
        assert fig3.size[1] - beyond.size[1] == pytest.approx(2.2 * dpi, abs=1)
    figs = sorted(p.name for p in (run_dir / "results" / "figures").iterdir())
    assert figs == ["anim_allo_0.gif", "anim_allo_0.html", "anim_allo_1.gif", "anim_allo_1.html",
                    "anim_ego_0.gif", "anim_ego_0.html", "anim_ego_1.gif", "anim_ego_1.html",
                    "fig4_allo_0.png", "fig4_allo_1.png", "fig4_ego_0.png", "fig4_ego_1.png"]
    # each animation also inside a page of its own, which Snakemake's HTML report shows in place
    import base64

    page = (run_dir / "results" / "figures" / "anim_ego_0.html").read_text()
    embedded = page.split('src="data:image/gif;base64,')[1].split('"')[0]
    assert base64.b64decode(embedded) == (run_dir / "results" / "figures" / "anim_ego_0.gif").read_bytes()
    assert "the common region outlined" in page
    with Image.open(run_dir / "results" / "figures" / "anim_ego_0.gif") as gif:
        assert gif.n_frames == T
        # the truth beside every baseline of the frame (128 px tiles, 2 px apart)
        n_models = 1 + len(yaml.safe_load((run_dir / "params.yaml").read_text())["evaluate"]["baselines"])
        assert gif.size[0] == 128 * n_models + 2 * (n_models - 1)
        gif.seek(0)
        first = np.asarray(gif.convert("RGB"))
        gif.seek(T - 1)
        last = np.asarray(gif.convert("RGB"))
    # the common region (its last two columns are outside) is outlined on the predicted frames only
    yellow = (255, 255, 0)
    assert not (first == yellow).all(-1).any()
    assert (last[:, :128] == yellow).all(-1).sum() > 100 and (last[:, -128:] == yellow).all(-1).sum() > 100


def test_horizons_page_holds_fig3s_points_as_the_csv_has_them(run_dir):
    """plots/horizons.md (the docs' results page) is the per-horizon CSV at every 0.5 s."""
    text = (run_dir / "results" / "plots" / "horizons.md").read_text()
    rows = list(csv.DictReader((run_dir / "results" / "plots" / "horizon.csv").open()))
    assert "commit: " in text.splitlines()[0]
    header = next(line for line in text.splitlines() if line.startswith("| Allo-centric grid: MSE"))
    assert header.endswith("| 0.5 s | 1 s | 1.5 s | 2 s | 2.5 s |")
    line = next(line for line in text.splitlines()[text.splitlines().index(header):]
                if line.startswith("| Persistence (baseline) |"))
    cells = [c.strip() for c in line.strip("|").split("|")][1:]
    expected = [float(r["mse"]) * 100 for r in rows if r["model"] == "persistence" and r["frame"] == "allo"
                and float(r["horizon_s"]) in (0.5, 1.0, 1.5, 2.0, 2.5)]
    assert [float(c.split(" [")[0]) for c in cells] == pytest.approx(expected, abs=5e-4)
    assert all(" [" in c for c in cells)  # with the bootstrap interval
    for frame in ("Allo-centric grid", "Ego-centric grid"):
        for metric in ("MSE x10^-2", "SSIM", "LPIPS", "dyn. MSE", "dyn. recall", "dyn. precision"):
            assert f"| {frame}: {metric}" in text
    # the moving part's scores per horizon too, as the CSV has them
    header = next(line for line in text.splitlines() if line.startswith("| Ego-centric grid: dyn. recall"))
    line = next(line for line in text.splitlines()[text.splitlines().index(header):]
                if line.startswith("| Persistence (baseline) |"))
    cells = [c.strip() for c in line.strip("|").split("|")][1:]
    expected = [float(r["dyn_recall"]) for r in rows if r["model"] == "persistence" and r["frame"] == "ego"
                and float(r["horizon_s"]) in (0.5, 1.0, 1.5, 2.0, 2.5)]
    assert [float(c.split(" [")[0]) for c in cells] == pytest.approx(expected, abs=5e-4)


def test_report_without_any_result(tmp_path, run_dir):
    # an empty metrics folder (a folder that does not exist is refused: a wrong path)
    (tmp_path / "none").mkdir()
    rc = cli.main(["report", "--params", str(run_dir / "params.yaml"), "--metrics", str(tmp_path / "none"),
                   "--predictions", str(tmp_path / "none"), "--out", str(tmp_path / "out")])
    assert rc == 0
    assert json.loads((tmp_path / "out" / "metrics.json").read_text()) == {}
    assert "n/a" in (tmp_path / "out" / "table.md").read_text()


def _metrics_edit(edit):
    def damage(folder: Path) -> None:
        path = folder / "metrics" / "cv_ego.json"
        result = json.loads(path.read_text())
        edit(result)
        path.write_text(json.dumps(result))
    return damage


def _predictions_edit(edit):
    def damage(folder: Path) -> None:
        path = folder / "predictions" / "extrapolation_allo.npz"
        arrays = dict(np.load(path))
        edit(arrays)
        np.savez(path, **arrays)
    return damage


@pytest.mark.parametrize("damage, message", [
    (_metrics_edit(lambda r: r["metrics"]["mse"].update(mean="abc")),
     "cv_ego.json: `metrics.mse.mean` is 'abc', not a number"),
    (_metrics_edit(lambda r: r["metrics"]["ssim"]["per_horizon"].pop()),
     "cv_ego.json: `metrics.ssim.per_horizon` is not 25 numbers (frames_out)"),
    (_metrics_edit(lambda r: r.update(net="persistence")),
     "cv_ego.json: it scores net 'persistence' on frame 'ego', not 'cv' on 'ego'"),
    (_metrics_edit(lambda r: r.update(n_sequences="4")), "cv_ego.json: `n_sequences` is '4', not a positive integer"),
    (_metrics_edit(lambda r: r.pop("metrics")), "cv_ego.json: no `metrics` object"),
    (lambda folder: (folder / "predictions" / "extrapolation_allo.npz").write_bytes(b"PK\x03\x04garbage"),
     "extrapolation_allo.npz is truncated or not a .npz file"),
    (_predictions_edit(lambda z: z.pop("targets")), "extrapolation_allo.npz has no targets"),
    (_predictions_edit(lambda z: z.update(predictions=z["predictions"][:1])),
     "extrapolation_allo.npz: its arrays disagree"),
], ids=["not-a-number", "short-horizon", "another-model", "count-as-text", "no-metrics", "garbage-npz",
        "missing-array", "rows-disagree"])
def test_report_refuses_a_corrupt_result_before_writing_anything(run_dir, tmp_path, capsys, damage, message):
    """A damaged or inconsistent evaluation output is refused with its file and the broken
    invariant (exit 2), and the report writes nothing, not even the plots it could draw."""
    for folder in ("metrics", "predictions"):
        shutil.copytree(run_dir / folder, tmp_path / folder)
    damage(tmp_path)
    out = tmp_path / "out"
    rc = cli.main(["report", "--params", str(run_dir / "params.yaml"), "--metrics", str(tmp_path / "metrics"),
                   "--predictions", str(tmp_path / "predictions"), "--data", str(run_dir / "sequences"),
                   "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and "rerun the stage that writes it" in err, err
    assert not out.exists()


def test_evaluate_names_a_missing_input_size(run_dir, capsys):
    rc = cli.main(["evaluate", "--params", str(run_dir / "params.yaml"), "--net", "persistence", "--frame", "allo",
                   "--data", str(run_dir / "nowhere"), "--lpips", str(run_dir / "lpips.pt"),
                   "--out", str(run_dir / "x.json"), "--per-frame", str(run_dir / "x.csv"),
                   "--predictions", str(run_dir / "x.npz")])
    assert rc == 2 and "nowhere" in capsys.readouterr().err


def test_evaluate_a_network_checkpoint(run_dir, tmp_path):
    """A (untrained) PredRNN saved as the trainer saves it goes through the models API."""
    from allogrid.models import registry
    from allogrid.models.predict import MODEL_FORMAT

    params = yaml.safe_load((run_dir / "params.yaml").read_text())
    net_cfg = registry.split_config("predrnn", registry.block_with_head(params, "predrnn"))[0]
    torch.manual_seed(0)
    module = registry.create("predrnn", frames_in=10, frames_out=25, **net_cfg)
    out_dir = tmp_path / "models" / "predrnn_ego"
    out_dir.mkdir(parents=True)
    torch.save({"format": MODEL_FORMAT, "net": "predrnn", "frame": "ego", "frames_in": 10, "frames_out": 25,
                "input_size": SIZE, "net_config": net_cfg, "state_dict": module.state_dict()}, out_dir / "model.pt")
    out = tmp_path / "metrics" / "predrnn_ego.json"
    rc = cli.main(["evaluate", "--params", str(run_dir / "params.yaml"), "--net", "predrnn", "--frame", "ego",
                   "--data", str(run_dir / "sequences"), "--models", str(tmp_path / "models"),
                   "--lpips", str(run_dir / "lpips.pt"), "--out", str(out),
                   "--per-frame", str(tmp_path / "metrics" / "predrnn_ego_per_frame.csv"),
                   "--predictions", str(tmp_path / "predictions" / "predrnn_ego.npz")])
    assert rc == 0
    result = json.loads(out.read_text())
    assert result["baseline"] is False and result["input_size"] == SIZE
    assert 0 < result["metrics"]["mse"]["mean"] < 1 and (tmp_path / "metrics" / "predrnn_ego_per_frame.csv").is_file()
    # untrained, the residual head on the frame fed is persistence: Table I says so, 1 [1, 1]
    for src in (run_dir / "metrics").glob("*.json"):
        shutil.copy(src, tmp_path / "metrics" / src.name)
    rc = cli.main(["report", "--params", str(run_dir / "params.yaml"), "--metrics", str(tmp_path / "metrics"),
                   "--predictions", str(tmp_path / "none"), "--data", str(run_dir / "sequences"),
                   "--out", str(tmp_path / "out")])
    assert rc == 0
    with open(tmp_path / "out" / "table.csv") as f:
        row = next(r for r in csv.DictReader(f) if r["net"] == "predrnn" and r["frame"] == "ego")
    assert (row["head"], row["base"]) == ("residual", "persistence")
    # a network predicts no velocity field: its end-point error is null, n/a in the table, never 0
    assert result["metrics"]["epe"]["mean"] is None and result["metrics"]["epe_coverage"]["per_horizon"] == [None] * 25
    assert (row["epe"], row["epe_coverage"]) == ("n/a", "n/a")
    assert [float(row[k]) for k in ("mse_vs_base", "mse_vs_base_lo", "mse_vs_base_hi")] == pytest.approx([1, 1, 1])
    summary = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert summary["predrnn_ego"]["mse_vs_base"] == pytest.approx(1.0)
    findings = (tmp_path / "out" / "findings.md").read_text()
    assert "Indistinguishable from their base" in findings and "PredRNN on the ego grid 1.000" in findings
    assert findings in (tmp_path / "out" / "table.md").read_text()


def test_several_seed_folders_give_mean_and_spread(run_dir, tmp_path):
    """Each --metrics folder is one seed; the table shows the mean over seeds and their sd."""
    seeds = []
    for k, factor in enumerate((1.0, 1.2)):
        d = tmp_path / f"seed{k}"
        d.mkdir()
        for src in (run_dir / "metrics").glob("*.json"):
            result = json.loads(src.read_text())
            result["metrics"]["mse"]["mean"] *= factor
            (d / src.name).write_text(json.dumps(result))
        seeds.append(str(d))
    rc = cli.main(["report", "--params", str(run_dir / "params.yaml"), "--metrics", *seeds,
                   "--predictions", str(tmp_path / "no_figures"), "--data", str(run_dir / "sequences"),
                   "--out", str(tmp_path / "out")])
    assert rc == 0
    base = json.loads((run_dir / "metrics" / "cv_allo.json").read_text())["metrics"]["mse"]["mean"] * 100
    with open(tmp_path / "out" / "table.csv") as f:
        row = next(r for r in csv.DictReader(f) if r["net"] == "cv" and r["frame"] == "allo")
    assert row["n_seeds"] == "2"
    assert float(row["mse_x100"]) == pytest.approx(base * 1.1, rel=1e-5)
    assert float(row["mse_x100_seed_sd"]) == pytest.approx(np.std([base, 1.2 * base], ddof=1), rel=1e-5)
    assert "(2 seeds)" in (tmp_path / "out" / "table.md").read_text()
    summary = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert summary["cv_allo"]["n_seeds"] == 2


def _result(scale, cfg=None, n=20, seed=0):
    """An evaluate result whose every metric has per-sequence terms ``scale`` x a window's cost."""
    hard = np.random.default_rng(seed).uniform(0.5, 2.0, n)  # what a window costs, whatever the model
    den = np.full(n, 25.0)
    m = {"mean": float((hard * scale).mean()), "ci95": [0, 1],
         "per_sequence": {"num": list(hard * scale * 25), "den": list(den)}}
    return {"n_sequences": n, "bootstrap_samples": 200, "seed": 0, "net_config": dict(cfg or {}),
            "metrics": {k: m for k in ("mse", "ssim", "lpips", "dyn_survival", "static_iou")}}


RESIDUAL = {"residual": True, "residual_base": "fed", "hold_static": False, "base_spread_px": 0.0}
HYBRID = {"residual": True, "residual_base": "extrapolation", "hold_static": True, "base_spread_px": 0.06}


def test_table_marks_heads_and_gives_each_row_its_mse_vs_base():
    from allogrid.report.relative import all_vs_base
    from allogrid.report.results import Entry
    from allogrid.report.table import csv_text, latex, markdown

    info = {"dataset": "d", "profile": "p", "commit": "c", "test_sequences": "20"}
    rows = [Entry("predrnn", "allo", False, (_result(0.8, RESIDUAL),)),
            Entry("lmc", "allo", False, (_result(1.0, {"residual": False}),)),
            Entry("prednet", "allo", False, (_result(0.5, HYBRID),)),
            Entry("persistence", "allo", True, (_result(1.0),)),
            Entry("extrapolation_spread", "allo", True, (_result(0.4, {"spread_px": 0.06}),))]
    vs = all_vs_base(rows)
    # each against its own base on the same windows: a residual head and original outputs against
    # persistence, the hybrid against the spread extrapolation, the other baselines against persistence
    assert [(vs[e.key].base, round(vs[e.key].value, 6)) for e in rows if vs[e.key]] == [
        ("persistence", 0.8), ("persistence", 1.0), ("extrapolation_spread", 1.25), ("persistence", 0.4)]
    assert vs["persistence_allo"] is None
    # the same factor on every window: the paired interval is the point
    assert vs["predrnn_allo"].lo == pytest.approx(0.8) and vs["predrnn_allo"].below
    md = markdown(rows, info, 2.5, vs)
    assert "| PredRNN ‡ |" in md and "| LMC-Memory |" in md and "| PredNet (hybrid) ¶ |" in md
    assert "0.8000 [0.8000, 0.8000]" in md and "MSE vs base (↓1)" in md
    assert "‡ residual head" in md and "hybrid: the network predicts a change to the filter's extrapolation" in md
    assert "¶ static channel held" in md
    assert "‡" not in markdown(rows[1:], info, 2.5, vs) and "hybrid:" not in markdown(rows[:2], info, 2.5, vs)
    assert r"PredNet (hybrid)$^\P$" in latex(rows, info, 2.5, vs) and "1.2500 [1.2500, 1.2500]" in latex(rows, info, 2.5, vs)
    table = list(csv.DictReader(csv_text(rows, vs).splitlines()))
    assert [(r["head"], r["base"], r["mse_vs_base"]) for r in table] == [
        ("residual", "persistence", "0.8"), ("original", "persistence", "1"), ("hybrid", "extrapolation_spread", "1.25"),
        ("n/a", "n/a", "n/a"), ("n/a", "persistence", "0.4")]
    assert float(table[0]["mse_vs_base_lo"]) == pytest.approx(0.8) and float(table[0]["mse_vs_base_hi"]) == pytest.approx(0.8)


def test_a_hybrid_on_another_spread_than_its_base_is_refused():
    from allogrid.errors import AllogridError
    from allogrid.report.relative import mse_vs_base
    from allogrid.report.results import Entry

    hybrid = Entry("prednet", "allo", False, (_result(0.5, HYBRID),), (Path("prednet_allo.json"),))
    base = Entry("extrapolation_spread", "allo", True, (_result(0.4, {"spread_px": 0.1}),),
                 (Path("extrapolation_spread_allo.json"),))
    with pytest.raises(AllogridError, match="spread by 0.06 px a step.*spread_px = 0.1"):
        mse_vs_base(hybrid, [hybrid, base])


def test_findings_are_written_from_the_scores():
    from allogrid.report.findings import markdown
    from allogrid.report.relative import all_vs_base
    from allogrid.report.results import Entry

    entries = [Entry("predrnn", "allo", False, (_result(0.8, RESIDUAL),)),
               Entry("lmc", "allo", False, (_result(1.0, RESIDUAL),)),
               Entry("persistence", "allo", True, (_result(1.0),)),
               Entry("cv", "allo", True, (_result(0.7),)),
               Entry("predrnn", "ego", False, (_result(1.2, RESIDUAL),)),
               Entry("lmc", "ego", False, (_result(1.3, RESIDUAL),)),
               Entry("persistence", "ego", True, (_result(1.3),)),
               Entry("cv", "ego", True, (_result(1.0),))]
    text = markdown(entries, all_vs_base(entries), paired_windows=True)
    assert text.startswith("**Findings**")
    assert ("On the allo-centric grid, the networks whose MSE relative to a baseline's has its 95% paired interval "
            "below 1 — below Persistence: PredRNN 0.800 [0.800, 0.800] (not: LMC-Memory 1.000") in text
    assert "below Constant velocity: none (not: PredRNN 1.143" in text
    assert "On the ego-centric grid" in text and "below Persistence: PredRNN 0.923" in text
    assert "2 of 4 trained models are below 1 with the interval excluding it" in text
    assert "Indistinguishable from their base (nothing learnt that the test windows show): LMC-Memory on the allo" in text
    # PredRNN's gap: 0.8 - 1.2 = -0.4 window-weighted; persistence's 1.0 - 1.3 = -0.3; LMC's equals its base's
    assert "PredRNN -" in text.replace("−", "-") and "its interval excludes 0" in text
    assert "LMC-Memory" in text.split("Allo − ego")[1] and "+0.000 [+0.000, +0.000] (its interval includes 0)" in text
    # without both frames' windows paired, no gap sentence
    assert "Allo − ego" not in markdown(entries, all_vs_base(entries), paired_windows=False)
    assert markdown([], {}, True) == ""


def test_paired_allo_minus_ego_only_for_one_configuration():
    from allogrid.metrics.bootstrap import paired_difference
    from allogrid.report.paired import allo_minus_ego, markdown
    from allogrid.report.results import Entry

    rng = np.random.default_rng(0)
    hard = rng.uniform(0.5, 2.0, 20)
    den = np.full(20, 25.0)
    # allo 10 % lower everywhere: each pair differs by the same sign although the windows vary 4x
    v, lo, hi = paired_difference(hard * 0.9 * 25, den, hard * 25, den, 500, 0)
    assert v < 0 and hi < 0
    diffs, left_out = allo_minus_ego([Entry("predrnn", "allo", False, (_result(0.9, RESIDUAL),)),
                                      Entry("predrnn", "ego", False, (_result(1.0, RESIDUAL),))])
    by = {d.metric: d for d in diffs}
    assert left_out == [] and by["mse"].allo_better and by["mse"].excludes_zero and by["lpips"].allo_better
    assert not by["ssim"].allo_better  # lower SSIM in allo is worse
    text = markdown(diffs)
    assert "PredRNN" in text and "in 2 of 3 comparisons" in text
    # no pair without both frames
    assert allo_minus_ego([Entry("predrnn", "allo", False, (_result(0.9, RESIDUAL),))]) == ([], [])
    # a hybrid on one frame and a frame-fed head on the other are two systems: left out, with the key
    diffs, left_out = allo_minus_ego([Entry("predrnn", "allo", False, (_result(0.9, HYBRID),)),
                                      Entry("predrnn", "ego", False, (_result(1.0, RESIDUAL),)),
                                      Entry("cv", "allo", True, (_result(0.9),)),
                                      Entry("cv", "ego", True, (_result(1.0),))])
    assert {d.net for d in diffs} == {"cv"}
    assert left_out == ["PredRNN is left out: its allo and ego models are not one configuration read on two frames "
                        "(`base_spread_px` is 0.06 on the allo grid and 0.0 on the ego grid)."]
    assert left_out[0] in markdown(diffs, left_out) and "PredRNN |" not in markdown(diffs, left_out)


def test_rows_follow_table_i_whatever_the_order_of_train_nets():
    """Reordering train.nets changes no output (both tools then rerun nothing): the rows
    are the paper's networks in its order, then any other network by name, then baselines."""
    from allogrid.report.results import expected_models

    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    orders = []
    for nets in (["lmc", "predrnn", "prednet"], ["prednet", "lmc", "predrnn"], ["mynet", "predrnn", "abc"]):
        params["train"]["nets"] = nets
        orders.append(expected_models(params)[0])
    assert orders[0] == orders[1] == ["prednet", "predrnn", "lmc"]
    assert orders[2] == ["predrnn", "abc", "mynet"]
    assert expected_models(params)[1] == params["evaluate"]["baselines"]


def test_every_head_but_the_original_has_its_mark_and_the_report_needs_no_torch():
    """Table I marks each head that is not the paper's (in the heads' order), and the report
    command imports no torch: each report job saves its 2-3 s import."""
    import subprocess
    import sys

    from allogrid.report import table as table_module
    from allogrid.report.relative import BASE_OF_HEAD
    from allogrid.report.table import MARKS, NOTES, TEX_MARKS

    assert tuple(MARKS) == tuple(TEX_MARKS) == tuple(NOTES) == tuple(BASE_OF_HEAD)[1:]
    modules = ["allogrid.commands.report"] + [f"allogrid.report.{p.stem}" for p in Path(table_module.__file__).parent.glob("*.py")]
    code = f"import sys, {', '.join(modules)}; sys.exit('torch' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_findings_set_each_gap_beside_the_oracle_of_the_egos_motion():
    from allogrid.report.findings import oracle_gaps
    from allogrid.report.results import Entry

    rows = [Entry("persistence", "allo", True, (_result(1.0),)), Entry("persistence", "ego", True, (_result(2.0),)),
            Entry("ego_persistence", "allo", True, (_result(1.0),)),
            Entry("ego_persistence", "ego", True, (_result(1.5),)),
            Entry("predrnn", "allo", False, (_result(0.8, RESIDUAL),)),
            Entry("predrnn", "ego", False, (_result(1.6, RESIDUAL),)),
            Entry("cv", "allo", True, (_result(1.0),)), Entry("cv", "ego", True, (_result(2.0),))]
    text = oracle_gaps(rows)
    assert text.startswith("Allo − ego MSE ×10⁻² beside that of the oracle of the ego's own motion")
    # persistence's and PredRNN's gaps, each against the oracle's; not the other baselines'
    assert "Persistence " in text and "PredRNN " in text and "Constant velocity" not in text
    assert text.count("against Ego-motion persistence (oracle)'s") == 2
    # each gap's part beyond the oracle's and its share: persistence (-1 against -0.5) half,
    # PredRNN (-0.8 against -0.5) 3/8; that part is what the ego's motion accounts for
    shares = {name: int(pct) for name, pct in re.findall(r"(Persistence|PredRNN) [^;]*?, (\d+) % of its gap\)", text)}
    assert shares["Persistence"] == 50 and shares["PredRNN"] in (37, 38), text
    assert "the part the ego's own motion accounts for" in text and "does not explain" not in text
    assert oracle_gaps([r for r in rows if r.net != "ego_persistence"]) is None


def test_window_counts_need_the_sequences_record_of_this_version():
    from allogrid.report.provenance import window_counts

    assert window_counts(None) == "" and window_counts({"test": {"count": 3}, "train": {"count": 9}}) == ""
    meta = {"train": {"count": 4250, "paper_count": 4250, "scenes_without_window": []},
            "test": {"count": 748, "paper_count": 750, "scenes_without_window": ["scene-0001", "scene-0002"]}}
    assert window_counts(meta) == " (the paper: 750; training windows: 4,250, the paper: 4,250; 2 scenes without a window)"


def test_moving_table_names_rows_as_table_one_does():
    """A residual head's row keeps Table I's mark (‡, ¶ when it held the static channel) and a
    score it lacks is Table I's n/a; the base itself has no row."""
    from allogrid.report import moving_table
    from allogrid.report.relative import Relative
    from allogrid.report.results import Entry
    from allogrid.report.table import NA

    held = Entry("prednet", "allo", False, ({"net_config": {"residual": True, "hold_static": True}},))
    plain = Entry("persistence", "allo", True, ({"net_config": {}},))
    moving_vs = {"dyn_mse": {held.key: Relative("persistence", 0.9, 0.8, 0.95)},
                 "dyn_recall": {held.key: None},
                 "dyn_precision": {held.key: Relative("persistence", 0.01, -0.02, 0.04, "difference")}}
    text = moving_table.markdown([held, plain], moving_vs)
    row = next(line for line in text.splitlines() if line.startswith("| PredNet"))
    assert row.startswith("| PredNet ‡ ¶ | allo | Persistence |"), row
    assert f"| {NA} |" in row and "0.900 [0.800, 0.950] ✓" in row and "+0.010 [-0.020, +0.040] |" in row
    assert "Persistence (baseline)" not in text
