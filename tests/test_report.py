"""End to end on tiny real-shaped arrays: `allogrid evaluate` for the baselines, then `allogrid report`."""

from __future__ import annotations

import csv
import json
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
    np.save(d / f"test_velocity_{SIZE}.npy", velocity)
    np.save(d / f"test_{SIZE}.npy", frames)
    np.save(d / f"test_mask_{SIZE}.npy", mask)
    np.save(d / "test_ego_pose.npy", pose)
    windows = [{"scene": f"scene-{i // 2:04d}", "start_frame": 35 * (i % 2)} for i in range(N)]
    (d / "meta.json").write_text(json.dumps({"frame": frame, "size_m": SIZE * 0.5, "dt_s": 0.1,
                                             "test": {"count": N, "windows": windows}}))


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
    assert md.count("| PredRNN |") == 2 and "n/a" in md and "Persistence (baseline)" in md
    assert md.count("| Filter extrapolation (baseline) |") == 2
    assert "| 0.882 |" in md  # the paper's allo PredRNN MSE stands beside ours
    with open(run_dir / "results" / "table.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 * 7  # 3 networks + 4 baselines per frame
    lmc = next(r for r in rows if r["net"] == "lmc" and r["frame"] == "ego")
    assert lmc["mse_x100"] == "n/a" and float(lmc["mse_x100_paper"]) == 1.302
    pers = next(r for r in rows if r["net"] == "persistence" and r["frame"] == "allo")
    assert float(pers["mse_x100"]) > 0 and pers["mse_x100_paper"] == "n/a"
    tex = (run_dir / "results" / "table.tex").read_text()
    assert r"\begin{tabular}" in tex and "LMC-Memory" in tex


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
    assert set(summary) == {f"{net}_{frame}" for net in ("persistence", "cv", "extrapolation", "extrapolation_spread")
                            for frame in ("allo", "ego")}
    assert {"mse_x100", "ssim", "lpips", "dyn_survival", "static_iou"} <= set(summary["cv_ego"])
    with open(run_dir / "results" / "plots" / "horizon.csv") as f:
        rows = list(csv.DictReader(f))
    assert rows[0].keys() >= {"horizon_s", "model", "frame", "mse", "ssim", "lpips"}
    assert len(rows) == 8 * 25
    assert (run_dir / "results" / "plots" / "horizon" / "cv_allo.csv").is_file()


def test_plots_and_figures(run_dir):
    for name in ("fig3.png", "beyond.png", "table1.png"):
        assert (run_dir / "results" / "plots" / name).stat().st_size > 1000
    figs = sorted(p.name for p in (run_dir / "results" / "figures").iterdir())
    assert figs == ["anim_allo_0.gif", "anim_allo_1.gif", "anim_ego_0.gif", "anim_ego_1.gif",
                    "fig4_allo_0.png", "fig4_allo_1.png", "fig4_ego_0.png", "fig4_ego_1.png"]
    from PIL import Image

    with Image.open(run_dir / "results" / "figures" / "anim_ego_0.gif") as gif:
        assert gif.n_frames == T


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
    net_cfg = registry.split_config("predrnn", params["models"]["predrnn"], "allo")[0]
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
                   "--predictions", str(tmp_path / "no_figures"), "--out", str(tmp_path / "out")])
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


def test_table_marks_residual_heads():
    from allogrid.report.results import Entry
    from allogrid.report.table import csv_text, latex, markdown

    def result(residual, base=None, hold=False):
        m = {"mean": 0.01, "ci95": [0.009, 0.011]}
        cfg = {"residual": residual, "hold_static": hold, **({} if base is None else {"residual_base": base})}
        return {"n_sequences": 3, "net_config": cfg,
                "metrics": {k: m for k in ("mse", "ssim", "lpips", "dyn_survival", "static_iou")}}

    info = {"dataset": "d", "profile": "p", "commit": "c", "test_sequences": "3"}
    rows = [Entry("predrnn", "allo", False, (result(True),)), Entry("lmc", "allo", False, (result(False),)),
            Entry("prednet", "allo", False, (result(True, "extrapolation", hold=True),))]
    md = markdown(rows, info, 2.5)
    assert "PredRNN ‡ |" in md and "LMC-Memory |" in md and "PredNet § ¶ |" in md
    assert "‡ residual head" in md and "§ residual head on the filter's extrapolation" in md
    assert "¶ static channel held" in md
    assert "‡" not in markdown(rows[1:], info, 2.5) and "§" not in markdown(rows[:2], info, 2.5)
    assert "¶" not in markdown(rows[:2], info, 2.5)
    assert r"PredNet$^\S$$^\P$" in latex(rows, info, 2.5)
    assert "spread" not in md
    spread = result(True, "extrapolation")
    spread["net_config"]["base_spread_px"] = 0.06
    assert "spread by a Gaussian of sigma 0.06 px x the step" in markdown(rows + [Entry("lmc", "ego", False, (spread,))],
                                                                         info, 2.5)
    lines = csv_text(rows).splitlines()
    assert lines[0].split(",")[4:8] == ["residual", "residual_base", "hold_static", "extra_inputs"]
    assert [r.split(",")[4:8] for r in lines[1:]] == [["1", "fed", "0", "n/a"], ["0", "n/a", "0", "n/a"],
                                                      ["1", "extrapolation", "1", "n/a"]]
    assert "†" not in md
    reads = result(True, "extrapolation", hold=True)
    reads["net_config"].update(input_base=True, input_velocity=True)
    with_inputs = rows + [Entry("predrnn", "ego", False, (reads,))]
    md = markdown(with_inputs, info, 2.5)
    assert "PredRNN § ¶ † |" in md
    assert "† extra input channels: the base of the step it predicts and the filter's velocity" in md
    assert r"PredRNN$^\S$$^\P$$^\dagger$" in latex(with_inputs, info, 2.5)
    assert csv_text(with_inputs).splitlines()[-1].split(",")[7] == "input_base+input_velocity"


def test_paired_allo_minus_ego():
    import numpy as np

    from allogrid.metrics.bootstrap import paired_difference
    from allogrid.report.paired import allo_minus_ego, markdown
    from allogrid.report.results import Entry

    rng = np.random.default_rng(0)
    hard = rng.uniform(0.5, 2.0, 20)  # what a window costs in both frames
    den = np.full(20, 25.0)

    def result(scale, metric_scale):
        per = {"num": list(hard * scale * 25), "den": list(den)}
        m = {"mean": float(hard.mean() * scale), "ci95": [0, 1], "per_sequence": per}
        return {"n_sequences": 20, "bootstrap_samples": 500, "seed": 0,
                "metrics": {k: m for k in ("mse", "ssim", "lpips", "dyn_survival", "static_iou")}}

    # allo 10 % lower everywhere: each pair differs by the same sign although the windows vary 4x
    v, lo, hi = paired_difference(hard * 0.9 * 25, den, hard * 25, den, 500, 0)
    assert v < 0 and hi < 0
    diffs = allo_minus_ego([Entry("predrnn", "allo", False, (result(0.9, 1),)),
                            Entry("predrnn", "ego", False, (result(1.0, 1),))])
    by = {d.metric: d for d in diffs}
    assert by["mse"].allo_better and by["mse"].excludes_zero and by["lpips"].allo_better
    assert not by["ssim"].allo_better  # lower SSIM in allo is worse
    text = markdown(diffs)
    assert "PredRNN" in text and "in 2 of 3 comparisons" in text
    # no pair without both frames
    assert allo_minus_ego([Entry("predrnn", "allo", False, (result(0.9, 1),))]) == []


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


def test_every_residual_base_has_its_mark_and_the_report_needs_no_torch():
    """Table I marks each residual base (in the models' order), and the report command
    imports no torch: each report job saves its 2-3 s import."""
    import subprocess
    import sys

    from allogrid.models.base import RESIDUAL_BASES
    from allogrid.report import table as table_module
    from allogrid.report.table import MARKS, TEX_MARKS

    assert tuple(MARKS) == RESIDUAL_BASES and tuple(TEX_MARKS) == RESIDUAL_BASES
    modules = ["allogrid.commands.report"] + [f"allogrid.report.{p.stem}" for p in Path(table_module.__file__).parent.glob("*.py")]
    code = f"import sys, {', '.join(modules)}; sys.exit('torch' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
