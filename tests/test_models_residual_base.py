"""``residual_base: extrapolation``: the residual head adds its change to the grid filter's own
prediction at the output steps, so an untrained network is the ``extrapolation`` baseline and
training learns a correction to it. Checked on every network, in training and inference, and
through ``allogrid train`` with the sequences stage's velocity file."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from allogrid.errors import AllogridError
from allogrid.models import registry
from allogrid.models.baselines import filter_extrapolation
from allogrid.models.predict import load_predictor
from allogrid.models.toy import TINY_CONFIGS, moving_boxes, tiny_params, write_toy_sequences
from allogrid.training.methods import create_method

REPO = Path(__file__).resolve().parents[1]
VELOCITY = "train_last_input_velocity_16.npy"  # the sequences stage's name at 16 px
NETS = ("predrnn", "prednet", "lmc")
torch.set_num_threads(1)


def _toy(n: int, seed: int, frames: int = 6):
    x, v = moving_boxes(n, frames, 16, box_px=3, max_speed_px=1.0, seed=seed, with_velocity=True)
    return torch.from_numpy(x).float() / 255, torch.from_numpy(v)


def _net(name: str, base: str = "extrapolation", **extra):
    torch.manual_seed(0)
    return registry.create(name, frames_in=3, frames_out=3, residual=True, residual_base=base, **TINY_CONFIGS[name],
                           **extra)


@pytest.mark.parametrize("name", NETS)
def test_untrained_network_is_the_filter_extrapolation(name):
    x, v = _toy(3, seed=4)
    net = _net(name).eval()
    want = filter_extrapolation(x[:, 2], v[:, 2], 3)
    with torch.no_grad():
        got = net(x[:, :3], v[:, 2])
    torch.testing.assert_close(got, want, atol=1e-6, rtol=0)
    # ...and it is not persistence: the boxes moved
    assert (want - x[:, 2:3]).abs().max() > 0.5


def test_spread_keeps_the_mass_and_widens_with_the_horizon():
    """``base_spread_px``: step k's moved mass blurred by a Gaussian of sigma s x k px; the
    mass stays (away from the frame's edge), and a point's variance per axis is (s k)^2 once
    sigma reaches a pixel (a kernel sampled on the cells is narrower below that)."""
    last = torch.zeros(1, 3, 41, 41)
    last[0, 1, 20, 20] = 0.8
    still = torch.zeros(1, 2, 41, 41)
    sharp = filter_extrapolation(last, still, 25)
    assert torch.equal(sharp, last[:, None].expand(-1, 25, -1, -1, -1))  # no velocity, no spread: held
    spread = filter_extrapolation(last, still, 25, spread_px=0.2)
    g = spread[0, :, 1].double()
    torch.testing.assert_close(g.sum((1, 2)), torch.full((25,), 0.8, dtype=torch.float64), atol=1e-5, rtol=0)
    rows = torch.arange(41, dtype=torch.float64) - 20
    var = (g.sum(2) * rows**2).sum(1) / g.sum((1, 2))
    sigma = 0.2 * torch.arange(1, 26, dtype=torch.float64)
    torch.testing.assert_close(var[4:], sigma[4:] ** 2, atol=0, rtol=0.03)  # the kernel ends at 3 sigma
    assert torch.all(var[:4] <= sigma[:4] ** 2 + 1e-9) and torch.all(var.diff() > 0)
    assert torch.equal(spread[:, :, [0, 2]], sharp[:, :, [0, 2]])  # static and unknown held as before


@pytest.mark.parametrize("name", NETS)
def test_untrained_network_is_the_spread_extrapolation(name):
    x, v = _toy(3, seed=4)
    net = _net(name, base_spread_px=0.3).eval()
    want = filter_extrapolation(x[:, 2], v[:, 2], 3, spread_px=0.3)
    with torch.no_grad():
        got = net(x[:, :3], v[:, 2])
    torch.testing.assert_close(got, want, atol=1e-6, rtol=0)
    assert (want - filter_extrapolation(x[:, 2], v[:, 2], 3)).abs().max() > 0.05  # and it is not the sharp one


@pytest.mark.parametrize("bad", [{"residual_base": "fed", "base_spread_px": 0.1}, {"base_spread_px": -0.1},
                                 {"base_spread_px": float("nan")}])
def test_a_spread_without_an_extrapolation_base_is_refused(bad):
    config = {"residual_base": "extrapolation", **bad}
    with pytest.raises(ValueError, match="base_spread_px"):
        registry.create("predrnn", frames_in=3, frames_out=3, residual=True, **TINY_CONFIGS["predrnn"], **config)


@pytest.mark.parametrize("name", NETS)
def test_training_entry_points_use_the_extrapolation_at_the_output_steps(name):
    x, v = _toy(2, seed=5)
    net = _net(name)
    want = filter_extrapolation(x[:, 2], v[:, 2], 3)
    if name == "predrnn":
        pred, _ = net(x, v[:, 2], entry="rollout", mask=torch.zeros(2, 4))
        got = pred[:, 2:]  # step t predicts frame t + 1: frames 3..5 are the outputs
    elif name == "prednet":
        got = net(x, v[:, 2], entry="rollout", extrap_start=3)[:, 3:]
    else:
        got = net(x[:, :3], v[:, 2], entry="predict", context_clip=x, out_len=3, phase=1)
    torch.testing.assert_close(got.detach(), want, atol=1e-6, rtol=0)


@pytest.mark.parametrize("name", NETS)
def test_missing_velocity_is_refused(name):
    x, _ = _toy(1, seed=6)
    with pytest.raises(ValueError, match="velocity"):
        _net(name)(x[:, :3])
    assert not _net(name, "fed").needs_velocity and _net(name).needs_velocity


def test_extrapolation_base_needs_the_residual_head():
    with pytest.raises(ValueError, match="needs residual: true"):
        registry.create("predrnn", frames_in=3, frames_out=3, residual=False, residual_base="extrapolation")
    with pytest.raises(ValueError, match="residual_base must be one of"):
        registry.create("lmc", frames_in=3, frames_out=3, residual=True, residual_base="last")


@pytest.mark.parametrize("name", NETS)
def test_training_keeps_the_prior_and_corrects_it(name):
    """Trained on moving boxes with their velocities, a network starting from the
    extrapolation stays far below persistence on held-out windows (the prior is not unlearnt)."""
    train, train_v = _toy(32, seed=1)
    held, held_v = _toy(8, seed=2)
    net = _net(name)
    keys = {"predrnn": {"rss": False}, "prednet": {"loss": "l2"}, "lmc": {"l1_weight": 0.1}}[name]
    method = create_method(name, net, 3, 3, 60, alpha=0.2, beta=0.8, **keys)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    gen = torch.Generator().manual_seed(0)
    before = method.evaluate(held, held_v[:, 2])
    for step in range(60):
        rows = torch.randint(0, len(train), (4,), generator=gen)
        method.train_step(train[rows], step, opt, gen, train_v[rows, 2])
    after = method.evaluate(held, held_v[:, 2])
    assert before["mse"] < 0.5 * before["mse_persistence"], before  # the prior itself
    assert after["mse"] < 1.02 * before["mse"], (before, after)  # measured: 0.49 -> 0.47-0.49 of persistence


def test_train_command_reads_the_velocity_file(tmp_path):
    params = tiny_params(yaml.safe_load((REPO / "params.yaml").read_text()))
    params["models"]["head"]["residual_base"] = "extrapolation"
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    seq = tmp_path / "seq" / "allo"
    write_toy_sequences(seq, 8, 7, 16, seed=3)
    x, v = np.load(seq / "train_16.npy"), np.load(seq / VELOCITY).astype(np.float32)
    (seq / VELOCITY).rename(tmp_path / "velocity.npy")
    env = {**os.environ, "ALLOGRID_NO_PROGRESS": "1", "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "allogrid.cli", "train", "--params", str(tmp_path / "params.yaml"), "--net",
           "predrnn", "--frame", "allo", "--sequences", str(seq), "--out", str(tmp_path / "m"), "--device", "cpu"]

    missing = subprocess.run(cmd, env=env, capture_output=True, text=True)
    assert missing.returncode == 2 and VELOCITY in missing.stderr, missing.stderr
    assert "Traceback" not in missing.stderr

    # a damaged velocity file is refused by name before any training
    good = (tmp_path / "velocity.npy").read_bytes()
    (seq / VELOCITY).write_bytes(good[: len(good) // 2])
    cut = subprocess.run(cmd, env=env, capture_output=True, text=True)
    assert cut.returncode == 2 and VELOCITY in cut.stderr and "Traceback" not in cut.stderr, cut.stderr
    bad = v.astype(np.float16)
    bad[5, 0, 3, 3] = np.nan
    np.save(seq / VELOCITY, bad)
    nan = subprocess.run(cmd, env=env, capture_output=True, text=True)
    assert nan.returncode == 2 and "windows [5]" in nan.stderr and "not finite" in nan.stderr, nan.stderr
    assert not (tmp_path / "m").exists()  # refused before the output folder was made
    (tmp_path / "velocity.npy").rename(seq / VELOCITY)
    subprocess.run(cmd, env=env, check=True, capture_output=True)
    summary = json.loads((tmp_path / "m" / "train.json").read_text())
    assert summary["config"]["net_config"]["residual_base"] == "extrapolation"
    # the hybrid's base is the extrapolation_spread baseline: its spread is that baseline's, not a second number
    assert summary["config"]["net_config"]["base_spread_px"] == params["evaluate"]["extrapolation_spread_px"]
    assert len(summary["config"]["velocity_sha256"]) == 64
    p = load_predictor("predrnn", "allo", model_path=tmp_path / "m" / "model.pt")
    assert p.needs_velocity and p.net_config["residual_base"] == "extrapolation"
    y = p.predict(x[:2, :3], velocity=v[:2])
    assert y.shape == (2, 4, 3, 16, 16)
    with pytest.raises(AllogridError, match="velocity"):
        p.predict(x[:2, :3])


def test_one_head_for_every_network_and_both_frames(tmp_path):
    """models.head reaches every network in both frames alike; the allo and ego models of a
    network get the same net_config, and a head key in a network's own block is refused."""
    from allogrid.training.trainer import Job, network_block

    params = tiny_params(yaml.safe_load((REPO / "params.yaml").read_text()))
    params["models"]["head"].update(residual_base="extrapolation", hold_static=True)
    params["evaluate"]["extrapolation_spread_px"] = 0.08
    for net in ("prednet", "predrnn", "lmc"):
        allo = network_block(Job(net, "allo", params, tmp_path, tmp_path / "allo"))[1]
        ego = network_block(Job(net, "ego", params, tmp_path, tmp_path / "ego"))[1]
        assert allo == ego
        assert (allo["residual_base"], allo["hold_static"], allo["base_spread_px"]) == ("extrapolation", True, 0.08)
    params["models"]["head"]["residual_base"] = "fed"
    assert network_block(Job("lmc", "allo", params, tmp_path, tmp_path / "allo"))[1]["base_spread_px"] == 0.0
    params["models"]["lmc"]["residual_base"] = "fed"
    with pytest.raises(AllogridError, match=r"models.lmc: \['residual_base'\] belong to models.head"):
        network_block(Job("lmc", "ego", params, tmp_path, tmp_path / "ego"))


def test_train_command_names_a_head_key_in_a_network_block(tmp_path, capsys):
    """A second head for one network is refused by `allogrid train` (exit 2, the block and the
    key named) before any output is written."""
    from allogrid import cli

    params = tiny_params(yaml.safe_load((REPO / "params.yaml").read_text()))
    params["models"]["predrnn"]["hold_static"] = True
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    seq = tmp_path / "seq" / "ego"
    write_toy_sequences(seq, 8, 7, 16, seed=3)
    rc = cli.main(["train", "--params", str(tmp_path / "params.yaml"), "--net", "predrnn", "--frame", "ego",
                   "--sequences", str(seq), "--out", str(tmp_path / "m"), "--device", "cpu"])
    err = capsys.readouterr().err
    assert rc == 2 and "models.predrnn" in err and "hold_static" in err, err
    assert not (tmp_path / "m").exists()
