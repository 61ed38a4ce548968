"""Corrupt or inconsistent inputs of `allogrid report` and `allogrid grid-accuracy`, tried
as a user meets them: the plain `allogrid` command line, one damaged file at a time.

Each must end with a message that names the file and what was expected, exit status 2,
and no output at all (the report reads and checks every input before it draws anything).
The report's inputs are made once per module the way tests/test_report.py makes them
(two baselines evaluated on tiny sequences, no network); the grid-accuracy records by the
filter's own scorer, fed by hand, since running the filter costs a minute.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from allogrid import cli
from allogrid.grids.accuracy import AccuracyScorer, _Occlusion
from allogrid.grids.config import AccuracyConfig
from allogrid.metrics.lpips import LPIPS
from test_corrupt_inputs import allogrid, nothing_written, refused, save_lpips
from test_report import write_sequences

ROOT = Path(__file__).resolve().parents[1]
BASELINES = ("persistence", "cv")
OUTPUTS = ("table.md", "findings.md", "table.csv", "table.tex", "metrics.json", "plots", "figures")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("report_inputs")
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    params["evaluate"].update(baselines=list(BASELINES), bootstrap_samples=20, batch_size=4, device="cpu",
                                  qualitative_sequences=1)
    params["report"]["dpi"] = 30
    (root / "params.yaml").write_text(yaml.safe_dump(params))
    for i, frame in enumerate(("allo", "ego")):
        write_sequences(root / "sequences", frame, i)
        # what the sequences stage records of the grids both views were rendered from
        meta_path = root / "sequences" / frame / "meta.json"
        meta = json.loads(meta_path.read_text())
        meta["grids"] = {"format_version": 2, "resolution_m": 0.5, "grids_params": {"seed": 0, "size_m": 16.0}}
        meta_path.write_text(json.dumps(meta))
    torch.manual_seed(0)
    save_lpips(LPIPS().state_dict(), root / "lpips.pt", params["evaluate"]["lpips_sha256"])
    for net in BASELINES:
        for frame in ("allo", "ego"):
            assert cli.main(["evaluate", "--params", str(root / "params.yaml"), "--net", net, "--frame", frame,
                                 "--data", str(root / "sequences"), "--lpips", str(root / "lpips.pt"),
                                 "--out", str(root / "metrics" / f"{net}_{frame}.json"),
                                 "--per-frame", str(root / "metrics" / f"{net}_{frame}_per_frame.csv"),
                                 "--predictions", str(root / "predictions" / f"{net}_{frame}.npz")]) == 0
    return root


def copy_inputs(run: Path, tmp_path: Path) -> Path:
    """A private copy of the metrics, predictions and sequence records to damage."""
    for folder in ("metrics", "predictions"):
        shutil.copytree(run / folder, tmp_path / folder)
    for frame in ("allo", "ego"):
        (tmp_path / "sequences" / frame).mkdir(parents=True)
        shutil.copy(run / "sequences" / frame / "meta.json", tmp_path / "sequences" / frame / "meta.json")
    return tmp_path


def report(run: Path, inputs: Path, out: Path, metrics: Path | None = None):
    return allogrid("report", "--params", run / "params.yaml", "--metrics", metrics or inputs / "metrics",
                        "--predictions", inputs / "predictions", "--data", inputs / "sequences", "--out", out)


def edit_json(path: Path, edit) -> None:
    data = json.loads(path.read_text())
    edit(data)
    # json.dumps writes NaN and Infinity as Python reads them back: the damage a hand edit
    # or another tool can leave
    path.write_text(json.dumps(data))


def edit_npz(path: Path, edit) -> None:
    arrays = dict(np.load(path))
    edit(arrays)
    np.savez_compressed(path, **arrays)


def report_refused(run: Path, inputs: Path, *fragments: str, metrics: Path | None = None) -> str:
    """Run the report on ``inputs``: refused, by the named fragments, with no output at all."""
    out = inputs / "out"
    message = refused(report(run, inputs, out, metrics), *fragments)
    nothing_written(*(out / name for name in OUTPUTS))
    assert not out.exists(), f"{out} was created"
    return message


def test_the_evaluated_outputs_pass_every_check(run, tmp_path):
    """The outputs `allogrid evaluate` writes are reported: the checks refuse only damage."""
    out = tmp_path / "out"
    proc = report(run, run, out)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Allo − ego, paired" in (out / "table.md").read_text()
    # baselines only: no network to compare, and the findings say so rather than nothing
    assert (out / "findings.md").read_text() == "No trained network was evaluated: nothing to compare.\n"
    assert sorted(p.name for p in (out / "figures").iterdir()) == [
        "anim_allo_0.gif", "anim_allo_0.html", "anim_ego_0.gif", "anim_ego_0.html", "fig4_allo_0.png",
        "fig4_ego_0.png"]


def _metrics(name, edit, *fragments):
    return pytest.param(lambda d: edit_json(d / "metrics" / "cv_ego.json", edit), fragments, id=name)


@pytest.mark.parametrize("damage, fragments", [
    # gap 1: a score the table, the plots and the DVC files all read
    _metrics("no-mse", lambda r: r["metrics"].pop("mse"), "cv_ego.json", "`metrics` has no mse"),
    _metrics("no-metric-at-all", lambda r: r.update(metrics={}),
             "cv_ego.json", "`metrics` has no mse, ssim, lpips, dyn_survival, static_recall, static_iou"),
    # gap 13: NaN and Infinity are no scores (evaluate writes an undefined one as null)
    _metrics("nan-mean", lambda r: r["metrics"]["mse"].update(mean=math.nan),
             "cv_ego.json", "`metrics.mse.mean` is nan, not a finite number"),
    _metrics("infinite-interval", lambda r: r["metrics"]["ssim"]["per_horizon_ci95"][1].__setitem__(3, math.inf),
             "cv_ego.json", "`metrics.ssim.per_horizon_ci95[1][3]` is inf, not a finite number"),
    _metrics("infinite-per-sequence", lambda r: r["metrics"]["lpips"]["per_sequence"]["den"].__setitem__(0, -math.inf),
             "cv_ego.json", "`metrics.lpips.per_sequence.den[0]` is -inf, not a finite number"),
    _metrics("horizons-of-another-period", lambda r: r["metrics"]["ssim"].update(horizon_s=[9.9] * 25),
             "cv_ego.json", "`metrics.ssim.horizon_s` is not 0.1, 0.2, ... 2.5 s"),
])
def test_a_damaged_metrics_file_is_refused(run, tmp_path, damage, fragments):
    inputs = copy_inputs(run, tmp_path)
    damage(inputs)
    report_refused(run, inputs, *fragments, "rerun the stage that writes it")


def _at_period(period):
    def edit(result):
        result["dt_s"] = period
        for m in result["metrics"].values():
            m["horizon_s"] = [round((k + 1) * period, 6) for k in range(result["frames_out"])]
    return edit


def _on_fewer_sequences(result):
    result["n_sequences"] = 3
    for m in result["metrics"].values():
        m["per_sequence"] = {k: v[:3] for k, v in m["per_sequence"].items()}


def test_a_metrics_file_of_another_frame_period_is_refused(run, tmp_path):
    """Gap 14: one result at 0.2 s beside the others at 0.1 s made the header say "5 s horizon"."""
    inputs = copy_inputs(run, tmp_path)
    edit_json(inputs / "metrics" / "cv_ego.json", _at_period(0.2))
    report_refused(run, inputs, "cv_ego.json was evaluated with dt_s = 0.2",
                   "persistence_allo.json with dt_s = 0.1")


def test_models_of_one_frame_scored_on_other_test_sets_are_refused(run, tmp_path):
    """Gap 14: rows of one frame are compared with each other, on the same test windows."""
    inputs = copy_inputs(run, tmp_path)
    edit_json(inputs / "metrics" / "cv_ego.json", _on_fewer_sequences)
    report_refused(run, inputs, "cv_ego.json scores n_sequences = 3",
                   "persistence_ego.json scores 4 on the same 'ego' frame")


def test_a_metrics_file_of_another_test_set_than_the_sequences_is_refused(run, tmp_path):
    inputs = copy_inputs(run, tmp_path)
    for net in BASELINES:
        edit_json(inputs / "metrics" / f"{net}_ego.json", _on_fewer_sequences)
    report_refused(run, inputs, "persistence_ego.json scores n_sequences = 3",
                   f"{inputs / 'sequences' / 'ego' / 'meta.json'} lists 4")


def test_ego_sequences_of_other_grids_than_the_allo_ones_are_refused(run, tmp_path):
    """Gap 14: the paired allo - ego table subtracted the scores of two runs' grids."""
    inputs = copy_inputs(run, tmp_path)
    edit_json(inputs / "sequences" / "ego" / "meta.json", lambda m: m["grids"]["grids_params"].update(seed=1))
    report_refused(run, inputs,
                   f"{inputs / 'sequences' / 'ego' / 'meta.json'} has `grids.grids_params.seed` = 1",
                   f"{inputs / 'sequences' / 'allo' / 'meta.json'} has 0")


def test_a_metrics_folder_that_does_not_exist_is_refused(run, tmp_path):
    """Gap 15: a mistyped --metrics gave exit 0 and an all-"n/a" table."""
    inputs = copy_inputs(run, tmp_path)
    report_refused(run, inputs, f"metrics folder {tmp_path / 'metrcs'} does not exist", metrics=tmp_path / "metrcs")


def _predictions(name, edit, *fragments, net="persistence"):
    return pytest.param(lambda d: edit_npz(d / "predictions" / f"{net}_allo.npz", edit), fragments, id=name)


def _frames(count):
    def edit(z):
        for key in ("predictions", "targets", "masks"):
            z[key] = z[key][:, :count]
    return edit


@pytest.mark.parametrize("damage, fragments", [
    # gap 2, one per failure the probe found, each in the figures after the plots were written
    _predictions("no-period", lambda z: z.pop("dt_s"), "persistence_allo.npz has no dt_s"),
    _predictions("no-heading", lambda z: z.pop("heading_change_rad"),
                 "persistence_allo.npz has no heading_change_rad"),
    _predictions("zero-period", lambda z: z.update(dt_s=np.float64(0.0)),
                 "persistence_allo.npz: `dt_s` is [0.0]", "not one positive frame period"),
    _predictions("period-as-text", lambda z: z.update(dt_s=np.array("abc")),
                 "persistence_allo.npz: `dt_s` is ['abc']", "not one positive frame period"),
    _predictions("other-period", lambda z: z.update(dt_s=np.float64(0.2)),
                 "persistence_allo.npz: `dt_s` is 0.2, but persistence_allo.json was evaluated at dt_s = 0.1"),
    _predictions("no-heading-per-sequence", lambda z: z.update(heading_change_rad=np.array([])),
                 "persistence_allo.npz: `heading_change_rad` is float64 (0,), not 1 angles"),
    _predictions("float-predictions", lambda z: z.update(predictions=z["predictions"].astype(np.float32) / 255),
                 "persistence_allo.npz: `predictions` is float32 (1, 25, 3, 32, 32), not uint8"),
    _predictions("one-channel", lambda z: z.update(predictions=z["predictions"][:, :, :1]),
                 "persistence_allo.npz: `predictions` is uint8 (1, 25, 1, 32, 32), not uint8",
                 "(kept sequences, 25, 3 channels, height, width)"),
    _predictions("ten-frames", _frames(10),
                 "persistence_allo.npz: `predictions` is uint8 (1, 10, 3, 32, 32), not uint8 (kept sequences, 25,"),
    _predictions("inputs-4d", lambda z: z.update(inputs=z["inputs"][:, 0]),
                 "persistence_allo.npz: `inputs` is uint8 (1, 3, 32, 32), not uint8 (kept sequences, 10,"),
    _predictions("index-outside-the-test-set", lambda z: z.update(indices=np.array([99])),
                 "persistence_allo.npz: `indices` holds sequence 99, but the test set has 4"),
    _predictions("negative-index", lambda z: z.update(indices=np.array([-1])),
                 "persistence_allo.npz: `indices` is [-1]", "not test sequence numbers"),
    # not the first model of its frame: the figures take the target rows from the first one
    _predictions("second-model-no-period", lambda z: z.pop("dt_s"), "cv_allo.npz has no dt_s", net="cv"),
])
def test_damaged_predictions_are_refused_before_any_plot(run, tmp_path, damage, fragments):
    """Gap 2: the report wrote out/plots in full and then failed with a traceback in the figures."""
    inputs = copy_inputs(run, tmp_path)
    damage(inputs)
    report_refused(run, inputs, *fragments, "rerun the stage that writes it")


# ---------------------------------------------------------------- grid-accuracy

SCENES = ("synth-test-0000", "synth-test-0001")


def scored_record(scene: str, seed: int) -> dict:
    """A per-scene record as `allogrid grids` writes it, the scores from the filter's own scorer."""
    rng = np.random.default_rng(seed)
    scorer = AccuracyScorer(AccuracyConfig(moving_speed_mps=1.0, seen_for_s=1.0, persistence_min_seen_s=1.0),
                                static_lookup=lambda pts: np.zeros(pts.shape[:-1], bool), max_range_m=50.0)
    scorer.frames, scorer.moving_cells, scorer.moving_dynamic = 30, 200, 170
    scorer.static_cells, scorer.static_dynamic = 5000, 90
    scorer.velocity_errors = list(rng.uniform(0, 2, 20))
    for k, detected in enumerate((True, True, False)):
        # one hidden agent each, its dynamic mass falling under half its last value or not
        scorer.occluded[f"agent-{k}"] = _Occlusion(0.0, 2.0, detected, [(0.1, 0.9), (0.2, 0.6 - 0.2 * k)])
    return {"scene": scene, "scored": True, "accuracy": scorer.result(),
            "timing": {"frames": 30, "filter_s": 1.0, "total_s": 1.5, "filter_fps": 30.0, "device": "cpu",
                           "threads": 1}}


@pytest.fixture
def records(tmp_path):
    grids = []
    for i, scene in enumerate(SCENES):
        grid = tmp_path / "grids" / f"{scene}.npz"
        grid.parent.mkdir(exist_ok=True)
        grid.with_name(f"{scene}.accuracy.json").write_text(json.dumps(scored_record(scene, i), indent=1))
        grids.append(grid)
    return grids


def grid_accuracy(grids, out: Path):
    return allogrid("grid-accuracy", "--params", ROOT / "params.yaml", "--grids", *grids, "--out", out)


def test_the_scorers_records_are_aggregated(records, tmp_path):
    from allogrid.grids.accuracy import summary

    out = tmp_path / "grid_accuracy.json"
    proc = grid_accuracy(records, out)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads(out.read_text())
    parts = [json.loads(g.with_name(f"{g.stem}.accuracy.json").read_text())["accuracy"] for g in records]
    assert result["moving_visible_dynamic_fraction"] == pytest.approx(summary(parts)["moving_visible_dynamic_fraction"])
    assert result["scenes"] == 2 and set(result["per_scene"]) == set(SCENES)


def _record(name, edit, *fragments):
    return pytest.param(edit, fragments, id=name)


def _event(key, value):
    return lambda r: r["accuracy"]["occlusions"][1].update({key: value})


@pytest.mark.parametrize("edit, fragments", [
    # gap 16: each summed into the run's figures (nan, -3.47, 6944) before
    _record("nan-count", lambda r: r["accuracy"].update(moving_visible_dynamic=math.nan),
            "`accuracy.moving_visible_dynamic` is nan, not a count"),
    _record("negative-count", lambda r: r["accuracy"].update(moving_visible_dynamic=-700),
            "`accuracy.moving_visible_dynamic` is -700, not a count"),
    _record("part-above-whole", lambda r: r["accuracy"].update(moving_visible_dynamic=1388800),
            "`accuracy.moving_visible_dynamic` = 1388800 exceeds `accuracy.moving_visible_cells` = 200"),
    _record("static-part-above-whole", lambda r: r["accuracy"].update(static_dynamic=5001),
            "`accuracy.static_dynamic` = 5001 exceeds `accuracy.static_cells` = 5000"),
    _record("count-as-float", lambda r: r["accuracy"].update(static_cells=5000.5),
            "`accuracy.static_cells` is 5000.5, not a count"),
    _record("another-scene", lambda r: r.update(scene="synth-test-0007"),
                 "`scene` is 'synth-test-0007', not 'synth-test-0001' (the scene its file name says)"),
    _record("scored-as-text", lambda r: r.update(scored="no"), "`scored` is 'no', not true or false"),
    _record("nan-velocity-error", lambda r: r["accuracy"]["velocity_errors_mps"].__setitem__(4, math.nan),
            "`accuracy.velocity_errors_mps[4]` is nan, not a finite non-negative speed"),
    _record("negative-velocity-error", lambda r: r["accuracy"]["velocity_errors_mps"].__setitem__(0, -1.0),
            "`accuracy.velocity_errors_mps[0]` is -1.0"),
    _record("event-censored-as-text", _event("censored", "yes"),
            "`accuracy.occlusions[1].censored` is 'yes', not true or false"),
    _record("event-nan-persistence", _event("persistence_s", math.nan),
            "`accuracy.occlusions[1].persistence_s` is nan, not a finite non-negative number"),
    _record("event-past-its-occlusion", _event("persistence_s", 5.0),
            "`accuracy.occlusions[1].persistence_s` = 5.0 exceeds its `occluded_s` = 0.2"),
    _record("event-not-an-object", lambda r: r["accuracy"]["occlusions"].append([0.1, True]),
            "`accuracy.occlusions[3]` is [0.1, True], not an event object"),
    _record("event-of-the-older-scorer", lambda r: r["accuracy"]["occlusions"][0].pop("detected"),
            "`accuracy.occlusions[0]` has no `detected` flag"),
])
def test_a_damaged_accuracy_record_is_refused(records, tmp_path, edit, fragments):
    edit_json(records[1].with_name(f"{SCENES[1]}.accuracy.json"), edit)
    out = tmp_path / "grid_accuracy.json"
    refused(grid_accuracy(records, out), f"{SCENES[1]}.accuracy.json: ", *fragments)
    nothing_written(out)


def test_a_scene_given_twice_is_refused(records, tmp_path):
    out = tmp_path / "grid_accuracy.json"
    refused(grid_accuracy([*records, records[0]], out), f"scene {SCENES[0]!r} is given twice")
    nothing_written(out)
