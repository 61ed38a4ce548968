"""benchmarks/bench_grids.py --scene runs each profile's own grid job: its grids section and
the windows its sequence section makes (the paper's 5 disjoint windows of a 20 s scene, not
the default's 15 overlapping ones)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def _bench():
    spec = importlib.util.spec_from_file_location("bench_grids", ROOT / "benchmarks" / "bench_grids.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_scene_job_takes_the_profiles_grids_and_windows():
    bench = _bench()
    base = yaml.safe_load((ROOT / "params.yaml").read_text())
    paper = yaml.safe_load((ROOT / "params" / "paper.yaml").read_text())
    job = bench.scene_job_params(base, "paper (0.1 m)")
    assert job["grids"]["resolution_m"] == paper["grids"]["resolution_m"] == 0.1
    assert job["sequence"]["window_stride"] == paper["sequence"]["window_stride"] == 35
    assert job["sequence"]["window_stride"] != base["sequence"]["window_stride"]
    # the rest of the sections stays the defaults' (a profile names only what it changes)
    assert job["sequence"]["frames_in"] == base["sequence"]["frames_in"]
    assert job["dataset"] == base["dataset"]
    default = bench.scene_job_params(base, "default (0.5 m)")
    assert default["grids"] == base["grids"] and default["sequence"] == base["sequence"]
