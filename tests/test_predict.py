"""`allogrid predict` through its command line: a tiny PredRNN trained on two synthetic
scenes predicts from a grid file and from a sequences folder; the predictions are the ones
`allogrid evaluate` keeps, and a grid of another resolution or size, a missing file and a
damaged model are refused by name with nothing written."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

from allogrid.grids import storage
from allogrid.models.toy import tiny_params as tiny_models
from synth_fixtures import make_tiny_dataroot, trained_allo_run

ALLOGRID = Path(sys.executable).with_name("allogrid")
TRAIN, TEST = "synth-train-0000", "synth-test-0000"
SIZE = 32
FRAMES_IN, FRAMES_OUT = 3, 4


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("predict")
    params = tiny_models(make_tiny_dataroot(root), size=SIZE, frames_in=FRAMES_IN, frames_out=FRAMES_OUT)
    params["sequence"].update(warmup_s=0.5, window_stride=7, per_scene=3)
    params["grids"]["resolution_m"] = 1.0
    params["grids"]["filter"]["particles"] = 5000
    params["evaluate"].update(device="cpu", bootstrap_samples=20, qualitative_sequences=3)
    p = trained_allo_run(root, params, (TRAIN, TEST))
    assert allogrid("evaluate", "--params", p, "--net", "predrnn", "--frame", "allo", "--data", root / "seq",
                    "--models", root / "models", "--lpips", root / "lpips.pt", "--out", root / "m.json",
                    "--per-frame", root / "m.csv", "--predictions", root / "evaluated.npz").returncode == 0
    return root


def allogrid(*args) -> subprocess.CompletedProcess:
    env = {**os.environ, "ALLOGRID_NO_PROGRESS": "1", "OMP_NUM_THREADS": "1"}
    return subprocess.run([str(ALLOGRID), *map(str, args)], capture_output=True, text=True, env=env)


def predict(run: Path, out: Path, *args) -> subprocess.CompletedProcess:
    return allogrid("predict", "--params", run / "params.yaml", "--model", run / "models" / "predrnn_allo" / "model.pt",
                    "--out", out, "--device", "cpu", *args)


def succeeded(proc: subprocess.CompletedProcess) -> None:
    assert proc.returncode == 0, proc.stderr[-3000:]


def refused(proc: subprocess.CompletedProcess, *fragments: str) -> str:
    assert proc.returncode == 2, f"exit {proc.returncode}:\n{proc.stderr[-3000:]}"
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    lines = [line for line in proc.stderr.splitlines() if ": error: " in line]
    assert len(lines) == 1, proc.stderr
    for fragment in fragments:
        assert fragment in lines[0], f"{fragment!r} not in {lines[0]!r}"
    return lines[0]


def nothing_written(folder: Path) -> None:
    assert not folder.exists() or not any(folder.iterdir()), sorted(p.name for p in folder.iterdir())


def test_sequences_test_windows_are_predicted_as_evaluate_predicts_them(run, tmp_path):
    out = tmp_path / "p.npz"
    succeeded(predict(run, out, "--sequences", run / "seq" / "allo", "--all"))
    z, ev = np.load(out), np.load(run / "evaluated.npz")
    n = len(np.load(run / "seq" / "allo" / f"test_{SIZE}.npy", mmap_mode="r"))
    assert z["indices"].tolist() == list(range(n))
    assert z["inputs"].shape == (n, FRAMES_IN, 3, SIZE, SIZE) and z["inputs"].dtype == np.uint8
    assert z["predictions"].shape == z["targets"].shape == (n, FRAMES_OUT, 3, SIZE, SIZE)
    assert z["masks"].shape == (n, FRAMES_OUT, SIZE, SIZE) and z["input_masks"].shape == (n, FRAMES_IN, SIZE, SIZE)
    assert bool(z["masked"]) and str(z["net"]) == "predrnn" and str(z["frame"]) == "allo"
    assert set(z["scenes"].tolist()) == {TEST}
    # every window evaluate kept, byte for byte: the same batch, inputs and arithmetic
    rows = ev["indices"]
    assert len(rows) == min(3, n) and n <= 8  # one batch of evaluate.batch_size in both commands
    for key in ("predictions", "inputs", "targets", "masks"):
        assert np.array_equal(z[key][rows], ev[key]), key
    # outside the common region nothing is predicted
    assert not (z["predictions"] * ~z["masks"][:, :, None]).any()


def test_a_grid_file_window_is_the_sequences_test_window_it_became(run, tmp_path):
    z_seq = tmp_path / "seq.npz"
    succeeded(predict(run, z_seq, "--sequences", run / "seq" / "allo", "--windows", "1"))
    start = int(np.load(z_seq)["start_frame"][0])
    with storage.GridFile(run / "grids" / f"{TEST}.npz") as grid:
        row = int(np.flatnonzero(np.asarray(grid["window_start"]) == start)[0])
    z_grid, gif = tmp_path / "grid.npz", tmp_path / "out.gif"
    succeeded(predict(run, z_grid, "--grids", run / "grids" / f"{TEST}.npz", "--windows", str(row), "--gif", gif))
    a, b = np.load(z_seq), np.load(z_grid)
    assert b["indices"].tolist() == [row] and b["start_frame"].tolist() == [start]
    for key in ("inputs", "targets", "masks", "input_masks", "predictions"):
        assert np.array_equal(a[key], b[key]), key
    with Image.open(gif) as im:
        assert im.n_frames == FRAMES_IN + FRAMES_OUT
        # truth and prediction side by side, each at least 128 px
        assert im.size[0] >= 2 * 128
        im.seek(FRAMES_IN)
        # the common region's edge is drawn in yellow
        assert (np.asarray(im.convert("RGB")) == (255, 255, 0)).all(axis=-1).any()


def test_several_windows_and_the_training_split(run, tmp_path):
    out, gif = tmp_path / "p.npz", tmp_path / "a.gif"
    succeeded(predict(run, out, "--sequences", run / "seq" / "allo", "--split", "train", "--windows", "2,0",
                      "--gif", gif))
    z = np.load(out)
    train = np.load(run / "seq" / "allo" / f"train_{SIZE}.npy")
    assert z["indices"].tolist() == [2, 0] and not bool(z["masked"]) and str(z["split"]) == "train"
    assert np.array_equal(z["inputs"], train[[2, 0], :FRAMES_IN])
    assert np.array_equal(z["targets"], train[[2, 0], FRAMES_IN:])
    assert z["masks"].all()
    assert sorted(p.name for p in tmp_path.glob("*.gif")) == ["a_0.gif", "a_2.gif"]


def _regridded(run: Path, dest: Path, key: str) -> tuple[Path, float]:
    """The test scene's grid file made anew at twice the cell size (every other cell) or
    half the side (the far-left quarter), consistent in itself; and the new value of ``key``."""
    arrays, meta = storage.read(run / "grids" / f"{TEST}.npz")
    cells = arrays["allo"].shape[-1]
    assert cells % 2 == 0
    cut = slice(None, None, 2) if key == "resolution_m" else slice(0, cells // 2)
    for name in ("ego", "allo", "ego_velocity", "allo_velocity", "common_ego", "common_allo"):
        arrays[name] = np.ascontiguousarray(arrays[name][..., cut, cut])
    value = meta[key] * 2 if key == "resolution_m" else meta[key] / 2
    storage.write(dest, arrays, {**meta, key: value})
    return dest, value


@pytest.mark.parametrize("key", ["resolution_m", "size_m"])
def test_a_grid_of_another_resolution_or_size_is_refused(run, tmp_path, key):
    grid, value = _regridded(run, tmp_path / "in" / "mine.npz", key)
    out = tmp_path / "out"
    proc = predict(run, out / "p.npz", "--grids", grid, "--all", "--gif", out / "p.gif")
    expected = yaml.safe_load((run / "params.yaml").read_text())["grids"][key]
    refused(proc, str(grid), f"{key} = {value!r}", f"the model expects {key} = {expected!r}", f"grids.{key}")
    nothing_written(out)


def test_missing_inputs_and_a_damaged_model_are_named(run, tmp_path):
    out = tmp_path / "out"
    refused(predict(run, out / "p.npz", "--grids", tmp_path / "none.npz", "--all"),
            f"grid file not found: {tmp_path / 'none.npz'}")
    refused(predict(run, out / "p.npz", "--sequences", tmp_path / "none", "--all"),
            f"no sequences folder at {tmp_path / 'none'}")
    refused(predict(run, out / "p.npz", "--sequences", run / "seq" / "allo", "--windows", "99"),
            "--windows 99", "test windows (0 to")
    bad = tmp_path / "model.pt"
    proc = allogrid("predict", "--params", run / "params.yaml", "--model", bad, "--grids",
                    run / "grids" / f"{TEST}.npz", "--all", "--out", out / "p.npz")
    refused(proc, f"no trained model at {bad}")
    bad.write_bytes(np.random.default_rng(0).bytes(4000))
    proc = allogrid("predict", "--params", run / "params.yaml", "--model", bad, "--grids",
                    run / "grids" / f"{TEST}.npz", "--all", "--out", out / "p.npz")
    refused(proc, f"{bad} is damaged or not a torch file", "allogrid train")
    nothing_written(out)
