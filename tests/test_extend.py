"""A new network is one file, outside the package: the README's "Extending it", step by step,
on a copy of the micro reference run. Adding it runs only its own jobs in both tools, and
editing one network's file reruns only that network's trainings."""

from __future__ import annotations

import os

import pytest
import yaml

from micro_project import copy_of_reference, dvc_changed, run, snakemake_planned

pytestmark = pytest.mark.slow

NETWORK = '''"""A two-layer convolution over the stacked input frames: the smallest network there is."""

import torch
from torch import nn

from allogrid.models.base import Network
from allogrid.models.registry import register_model


@register_model("tinynet")
class TinyNet(Network):
    tiny_config = {"hidden": 4}

    def __init__(self, frames_in: int, frames_out: int, hidden: int = 8):
        super().__init__()
        self.frames_in, self.frames_out = frames_in, frames_out
        self.layers = nn.Sequential(nn.Conv2d(3 * frames_in, hidden, 3, padding=1), nn.ReLU(),
                                    nn.Conv2d(hidden, 3 * frames_out, 3, padding=1))

    def infer(self, inputs, velocity=None):
        b, _, c, h, w = inputs.shape
        x = inputs[:, -self.frames_in:].reshape(b, -1, h, w)
        return torch.sigmoid(self.layers(x)).reshape(b, self.frames_out, c, h, w)
'''


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    project = copy_of_reference(tmp_path_factory, "extend")
    # 1. the network's file, outside the package
    (project / "extnets").mkdir()
    (project / "extnets" / "tinynet.py").write_text(NETWORK)
    # 2. its block in params.yaml, and its name in train.nets
    params = yaml.safe_load((project / "params.yaml").read_text())
    params["models"]["tinynet"] = {"module": "extnets.tinynet", "input_size": 32, "lr": 1e-3, "batch_size": 4,
                                   "hidden": 4}
    params["train"]["nets"].append("tinynet")
    (project / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    # 3. nothing to regenerate: the Snakefile (and DVC's `scenes` stage) keeps DVC's lists in step
    return project


# and the `scenes` check of DVC's lists, whose parameters (train.nets, models) changed
NEW_JOBS = ["evaluate:net=tinynet, frame=allo", "evaluate:net=tinynet, frame=ego", "report", "scenes",
            "train:net=tinynet, frame=allo", "train:net=tinynet, frame=ego"]


def test_adding_a_network_plans_only_its_own_jobs(project):
    assert snakemake_planned(project) == NEW_JOBS  # and, parsing, it wrote DVC's lists
    assert dvc_changed(project) == ["evaluate@tinynet-allo", "evaluate@tinynet-ego", "report", "scenes",
                                    "train@tinynet-allo", "train@tinynet-ego"]


def test_editing_one_network_file_retrains_and_reevaluates_that_network_only(project):
    source = project / "src/allogrid/models/predrnn.py"
    text, stat = source.read_text(), source.stat()
    source.write_text(text + "\n# an edit\n")
    try:
        # the file is a dep of its trainings and of its evaluations, which build the network from it
        assert [s for s in dvc_changed(project) if "tinynet" not in s and s not in ("report", "scenes")] == [
            "evaluate@predrnn-allo", "evaluate@predrnn-ego", "train@predrnn-allo", "train@predrnn-ego"]
        planned = [job for job in snakemake_planned(project) if job not in NEW_JOBS]
        assert planned == ["evaluate:net=predrnn, frame=allo", "evaluate:net=predrnn, frame=ego",
                           "train:net=predrnn, frame=allo", "train:net=predrnn, frame=ego"]
    finally:
        source.write_text(text)
        os.utime(source, ns=(stat.st_atime_ns, stat.st_mtime_ns))


def test_the_new_network_trains_with_the_default_method_and_reaches_table_1(project):
    run(["snakemake", "--cores", "2"], project)
    for frame in ("allo", "ego"):
        assert (project / f"results/metrics/tinynet_{frame}.json").is_file()
    assert "tinynet" in (project / "results/table.md").read_text()
    assert snakemake_planned(project) == []
