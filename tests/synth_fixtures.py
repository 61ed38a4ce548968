"""A tiny synthetic nuScenes dataroot for tests of any stage (real-data-shaped: 13 tables,
20 Hz LIDAR_TOP sweeps, 2 Hz keyframes, annotations, static truth).

    from synth_fixtures import tiny_params, make_tiny_dataroot
    params = make_tiny_dataroot(tmp_path)          # 1 train + 1 test scene of 3 s
    reader = SceneReader(params["dataset"]["root"], params["dataset"]["version"])

Takes about a second per scene-second on one core (hundreds of sweeps per scene).
"""

from __future__ import annotations

import copy
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]


def tiny_params(root: str | Path, **synth_overrides) -> dict:
    """The repository's params.yaml with a small synthetic dataset at ``root``."""
    params = copy.deepcopy(yaml.safe_load((REPO / "params.yaml").read_text()))
    params["dataset"].update(source="synth", version="v1.0-synth", root=str(root))
    params["dataset"]["test_version"] = None
    params["synth"].update(
        scenes_train=1, scenes_test=1, duration_s=3.0, world_size_m=200.0,
        lidar_azimuths=500, truth_resolution_m=0.2,
    )
    params["synth"].update(synth_overrides)
    return params


def make_tiny_dataroot(tmp_path: str | Path, jobs: int = 1, **synth_overrides) -> dict:
    """Generate the tiny dataroot under ``tmp_path/synth``; returns the params used."""
    from allogrid.data.synth.dataroot import generate_dataroot
    from allogrid.params import validate

    params = validate(tiny_params(Path(tmp_path) / "synth", **synth_overrides))
    generate_dataroot(params, jobs=jobs)
    return params
