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


def save_lpips(state: dict, path: Path, source_sha256: str) -> None:
    """Weights in the form `allogrid lpips-weights` writes (untrained: the tests need their
    shapes, not the published values)."""
    import torch

    from allogrid.metrics.lpips import LPIPS_FORMAT

    torch.save({"state_dict": state, "format": LPIPS_FORMAT, "source": "tests", "source_sha256": source_sha256}, path)


def trained_allo_run(root: Path, params: dict, scenes: tuple[str, ...]) -> str:
    """``params`` written to ``root/params.yaml``, then through the real commands: the grids
    of ``scenes``, the allo sequences, a PredRNN trained on them (``root/models/predrnn_allo``)
    and untrained LPIPS weights (``root/lpips.pt``, seeded). Returns the params file's path."""
    import torch

    from allogrid import cli
    from allogrid.metrics.lpips import LPIPS

    (root / "params.yaml").write_text(yaml.safe_dump(params))
    p = str(root / "params.yaml")
    for scene in scenes:
        assert cli.main(["grids", "--params", p, "--scene", scene, "--out", str(root / "grids" / f"{scene}.npz"),
                         "--device", "cpu"]) == 0
    assert cli.main(["sequences", "--params", p, "--frame", "allo", "--grids-dir", str(root / "grids"),
                     "--out", str(root / "seq" / "allo")]) == 0
    assert cli.main(["train", "--params", p, "--net", "predrnn", "--frame", "allo", "--data", str(root / "seq"),
                     "--out", str(root / "models" / "predrnn_allo"), "--device", "cpu"]) == 0
    torch.manual_seed(0)
    save_lpips(LPIPS().state_dict(), root / "lpips.pt", params["evaluate"]["lpips_sha256"])
    return p
