"""`allogrid train` end to end: outputs, determinism, and exact resume after SIGKILL."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from allogrid.models.predict import load_predictor
from allogrid.models.toy import tiny_params, write_toy_sequences

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    root = tmp_path_factory.mktemp("train")
    params = tiny_params(yaml.safe_load((REPO / "params.yaml").read_text()))
    (root / "params.yaml").write_text(yaml.safe_dump(params))
    write_toy_sequences(root / "seq" / "allo", 12, 7, 16)
    return root


def _cmd(root: Path, net: str, out: str, params: str = "params.yaml") -> list[str]:
    return [sys.executable, "-m", "allogrid.cli", "train", "--params", str(root / params), "--net", net,
            "--frame", "allo", "--data", str(root / "seq"), "--out", str(root / out), "--device", "cpu"]


def _env() -> dict[str, str]:
    return {**os.environ, "ALLOGRID_NO_PROGRESS": "1", "OMP_NUM_THREADS": "1"}


def _trained(root: Path, net: str, out: str) -> Path:
    """``out`` trained on the workspace's params.yaml, once a module: the tests that need an
    NCHW run of that configuration share it (a training is the bulk of each test's time)."""
    if not (root / out / "model.pt").is_file():
        subprocess.run(_cmd(root, net, out), check=True, env=_env(), capture_output=True)
    return root / out


def _weights(path: Path) -> dict[str, torch.Tensor]:
    return torch.load(path / "model.pt", map_location="cpu", weights_only=True)["state_dict"]


def test_train_writes_outputs_and_is_deterministic(workspace):
    _trained(workspace, "predrnn", "a")
    subprocess.run(_cmd(workspace, "predrnn", "b"), check=True, env=_env(), capture_output=True)
    a, b = _weights(workspace / "a"), _weights(workspace / "b")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    # the same bytes too: DVC hashes the file, so a rerun that trains the same weights
    # leaves the evaluation up to date
    assert (workspace / "a" / "model.pt").read_bytes() == (workspace / "b" / "model.pt").read_bytes()

    summary = json.loads((workspace / "a" / "train.json").read_text())
    assert summary["config"]["net"] == "predrnn" and summary["steps"] > 0
    assert len(summary["history"]) == 2 and "val/mse" in summary["history"][0]
    assert not (workspace / "a" / "checkpoint.pt").exists(), "a finished run keeps no checkpoint to resume"
    metrics = json.loads((workspace / "a" / "dvclive" / "metrics.json").read_text())
    assert "train" in metrics and "val" in metrics
    tsv = (workspace / "a" / "dvclive" / "plots" / "metrics" / "train" / "loss.tsv").read_text().splitlines()
    assert len(tsv) == 3  # header + one row per epoch


def test_predictor_loads_a_trained_model(workspace):
    models = _trained(workspace, "prednet", "models/prednet_allo").parent
    p = load_predictor("prednet", "allo", models_dir=models)
    assert p.input_size == 16 and p.frames_out == 4
    x = np.load(workspace / "seq" / "allo" / "train_16.npy")[:3, :3]
    # the default head is a change to the frame fed (models.head), in both frames: it needs no
    # velocity, unlike a hybrid on the filter's extrapolation
    assert not p.needs_velocity
    y = p.predict(x)
    assert y.shape == (3, 4, 3, 16, 16) and 0 <= y.min() and y.max() <= 1


def test_resume_after_sigkill_gives_the_same_weights(workspace):
    params = yaml.safe_load((workspace / "params.yaml").read_text())
    params["train"].update(epochs=6, checkpoint_steps=2)
    (workspace / "resume.yaml").write_text(yaml.safe_dump(params))

    subprocess.run(_cmd(workspace, "lmc", "full", "resume.yaml"), check=True, env=_env(), capture_output=True)

    out = workspace / "killed"
    proc = subprocess.Popen(_cmd(workspace, "lmc", "killed", "resume.yaml"), env=_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while not (out / "checkpoint.pt").exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run finished before it could be killed"
    assert not (out / "model.pt").exists()
    step = torch.load(out / "checkpoint.pt", weights_only=False)["state"]["step"]
    assert step < 6 * 4

    rerun = subprocess.run(_cmd(workspace, "lmc", "killed", "resume.yaml"), check=True, env=_env(),
                           capture_output=True, text=True)
    assert "resuming" in rerun.stderr
    a, b = _weights(workspace / "full"), _weights(out)
    assert all(torch.equal(a[k], b[k]) for k in a)
    ha = json.loads((workspace / "full" / "train.json").read_text())["history"]
    hb = json.loads((out / "train.json").read_text())["history"]
    assert [r["train/loss"] for r in ha] == [r["train/loss"] for r in hb]


def test_bad_inputs_name_the_file(workspace):
    cmd = _cmd(workspace, "predrnn", "x")
    cmd[cmd.index("--data") + 1] = str(workspace / "nowhere")
    r = subprocess.run(cmd, env=_env(), capture_output=True, text=True)
    assert r.returncode == 2 and "train_16.npy" in r.stderr
    r = subprocess.run(_cmd(workspace, "persistence", "x"), env=_env(), capture_output=True, text=True)
    assert r.returncode == 2 and "baseline" in r.stderr


def test_damaged_checkpoint_is_ignored_with_a_warning(workspace):
    # a checkpoint is only a resume aid: garbage in it costs its steps, not the run
    out = workspace / "damaged"
    out.mkdir()
    (out / "checkpoint.pt").write_bytes(b"\x00garbage" * 100)
    r = subprocess.run(_cmd(workspace, "predrnn", "damaged"), env=_env(), capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "checkpoint.pt is unreadable" in r.stderr and "starting afresh" in r.stderr
    assert (out / "model.pt").is_file() and not (out / "checkpoint.pt").exists()
    # afresh means afresh: the weights of a run that never had a checkpoint
    fresh, ref = _weights(out), _weights(_trained(workspace, "predrnn", "a"))
    assert all(torch.equal(fresh[k], ref[k]) for k in ref)


def test_keep_best_val_keeps_the_epoch_with_the_lowest_validation_mse(workspace):
    params = yaml.safe_load((workspace / "params.yaml").read_text())
    params["models"]["lmc"]["epochs"] = 4
    for keep in ("best_val", "last"):
        params["models"]["lmc"]["keep"] = keep
        (workspace / f"keep_{keep}.yaml").write_text(yaml.safe_dump(params))
        r = subprocess.run(_cmd(workspace, "lmc", f"keep_{keep}", params=f"keep_{keep}.yaml"), env=_env(),
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    best = json.loads((workspace / "keep_best_val" / "train.json").read_text())
    last = json.loads((workspace / "keep_last" / "train.json").read_text())
    val = [row["val/mse"] for row in best["history"]]
    assert best["kept_epoch"] == int(np.argmin(val)) + 1 and last["kept_epoch"] == 4
    # the same training, only the kept weights differ (unless the last epoch was the best)
    assert [row["val/mse"] for row in last["history"]] == val
    same = all(torch.equal(a, b) for a, b in zip(_weights(workspace / "keep_best_val").values(),
                                                   _weights(workspace / "keep_last").values(), strict=True))
    assert same == (best["kept_epoch"] == 4)


def test_channels_last_trains_the_same_weights_to_rounding(workspace):
    """`train.channels_last` is a layout: the weights agree with an NCHW run's to float
    rounding, model.pt holds them in the standard layout, and train.json says which ran."""
    params = yaml.safe_load((workspace / "params.yaml").read_text())
    assert params["train"]["channels_last"] is False  # the NCHW runs are the shared ones
    params["train"]["channels_last"] = True
    (workspace / "nhwc.yaml").write_text(yaml.safe_dump(params))
    for net, nchw in (("predrnn", "a"), ("prednet", "models/prednet_allo")):
        nchw = _trained(workspace, net, nchw)
        subprocess.run(_cmd(workspace, net, f"{net}_nhwc", "nhwc.yaml"), check=True, env=_env(),
                       capture_output=True)
        a, b = _weights(nchw), _weights(workspace / f"{net}_nhwc")
        assert a.keys() == b.keys()
        assert all(v.is_contiguous() for v in b.values())
        worst = max(float((a[k] - b[k]).abs().max()) for k in a)
        assert worst < 1e-4, f"{net}: max |dw| {worst} between the layouts"
        assert json.loads((workspace / f"{net}_nhwc" / "train.json").read_text())["channels_last"] is True
        assert json.loads((nchw / "train.json").read_text())["channels_last"] is False
