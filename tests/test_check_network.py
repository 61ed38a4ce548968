"""`allogrid check-network NAME`: the registry's checks on a network outside the package,
in a project folder of its own, as the README's "Extending it" writes one."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]

NETWORK = '''"""A two-layer convolution over the stacked input frames."""

import torch
from torch import nn

from allogrid.models.base import Network
from allogrid.models.registry import register_model


@register_model("{name}")
class TinyNet(Network):
    tiny_config = {{"hidden": 4}}
    display_name = "Tiny net"

    def __init__(self, {signature}, hidden: int = 8):
        super().__init__()
        self.frames_in, self.frames_out = {frames}
        self.layers = nn.Sequential(nn.Conv2d(3 * self.frames_in, hidden, 3, padding=1), nn.ReLU(),
                                    nn.Conv2d(hidden, 3 * {out}, 3, padding=1))

    def infer(self, inputs, velocity=None):
        b, _, c, h, w = inputs.shape
        x = inputs[:, -self.frames_in:].reshape(b, -1, h, w)
        return torch.sigmoid(self.layers(x)).reshape(b, {out}, c, h, w)
'''
GOOD = {"signature": "frames_in: int, frames_out: int", "frames": "frames_in, frames_out", "out": "self.frames_out"}


def _project(tmp_path: Path, name: str, **network) -> Path:
    (tmp_path / "extnets").mkdir(exist_ok=True)
    (tmp_path / "extnets" / f"{name}.py").write_text(NETWORK.format(name=name, **{**GOOD, **network}))
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    params["models"][name] = {"module": f"extnets.{name}", "input_size": 32, "lr": 1e-3, "batch_size": 4, "hidden": 4}
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    return tmp_path


def _check(project: Path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    return subprocess.run([sys.executable, "-m", "allogrid.cli", "check-network", *args], cwd=project,
                          capture_output=True, text=True, env=env, timeout=300)


def test_a_network_outside_the_package_passes(tmp_path):
    out = _check(_project(tmp_path, "tinynet"), "tinynet")
    assert out.returncode == 0, out.stderr
    assert "ok  one training step of its method" in out.stdout
    assert "network 'tinynet' passes every check" in out.stdout


def test_a_network_named_by_module_only_is_checked(tmp_path):
    project = _project(tmp_path, "tinynet")
    (project / "params.yaml").write_text((ROOT / "params.yaml").read_text())  # no models.tinynet block
    out = _check(project, "tinynet", "--module", "extnets.tinynet")
    assert out.returncode == 0, out.stderr


@pytest.mark.parametrize("network, message", [
    # the constructor that the README's first version let through: the trainer's TypeError
    ({"signature": "hidden_in: int = 3", "frames": "3, 4"},
     r"fails the check 'constructor': TinyNet.__init__ takes no frames_in or frames_out: every network's "
     r"constructor must accept the keyword arguments frames_in and frames_out"),
    ({"out": "self.frames_in"}, r"fails the check 'forward shapes': inputs \(2, 3, 3, 16, 16\) \(B, T, 3, H, W\) "
     r"gave \(2, 3, 3, 16, 16\), expected \(2, 4, 3, 16, 16\)"),
], ids=["no frames_in", "wrong shape"])
def test_a_broken_network_fails_with_the_check_named(tmp_path, network, message):
    import re

    out = _check(_project(tmp_path, "brokennet", **network), "brokennet")
    assert out.returncode == 2, out.stdout + out.stderr
    assert re.search(message, out.stderr), out.stderr
    assert "Traceback" not in out.stderr


def test_a_module_that_cannot_be_imported_is_named(tmp_path):
    out = _check(tmp_path, "tinynet", "--params", str(ROOT / "params.yaml"), "--module", "extnets.missing")
    assert out.returncode == 2
    assert "--module: cannot import 'extnets.missing' (ModuleNotFoundError: No module named 'extnets')" in out.stderr


def test_a_network_names_itself_in_table_1(tmp_path, monkeypatch):
    """Its class's `display_name` is what the report writes, read without importing it; the
    paper's networks keep the report's names."""
    from allogrid.models.registry import display_name_in_source
    from allogrid.report import paper

    project = _project(tmp_path, "tinynet")
    monkeypatch.chdir(project)
    assert display_name_in_source("extnets/tinynet.py", "tinynet") == "Tiny net"
    assert display_name_in_source("extnets/tinynet.py", "othernet") is None
    params = yaml.safe_load((project / "params.yaml").read_text())
    params["train"]["nets"] = ["predrnn", "tinynet"]
    try:
        paper.use_network_names(params)
        assert (paper.display_name("tinynet"), paper.display_name("predrnn")) == ("Tiny net", "PredRNN")
    finally:
        paper.use_network_names({"train": {"nets": []}})
    assert paper.display_name("tinynet") == "tinynet"
    (project / "extnets" / "tinynet.py").write_text(
        (project / "extnets" / "tinynet.py").read_text().replace('display_name = "Tiny net"', "display_name = NAME"))
    from allogrid.errors import AllogridError

    with pytest.raises(AllogridError, match="TinyNet.display_name must be a string literal"):
        display_name_in_source("extnets/tinynet.py", "tinynet")


@pytest.mark.parametrize("module, why", [
    ("extnets.nosuch", r"no file extnets/nosuch.py under .* or an installed package"),
    ("nopackage.tinynet", r"ModuleNotFoundError: No module named 'nopackage'"),
])
def test_scenes_names_a_module_it_cannot_import(tmp_path, module, why):
    import re

    project = _project(tmp_path, "tinynet")
    params = yaml.safe_load((project / "params.yaml").read_text())
    params["models"]["tinynet"]["module"] = module
    params["train"]["nets"].append("tinynet")
    (project / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    out = subprocess.run([sys.executable, "-m", "allogrid.cli", "scenes"], cwd=project, capture_output=True,
                         text=True, env=env, timeout=120)
    assert out.returncode == 2
    assert re.search(rf"train.nets names 'tinynet', whose module models.tinynet.module = '{module}' cannot be "
                     rf"imported \({why}\)", out.stderr), out.stderr
