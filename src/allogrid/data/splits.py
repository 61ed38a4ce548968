"""Which scenes of a dataroot belong to the train and the test split.

The names a run *plans* with come from the parameters alone (``allogrid.scenes``); this
module answers the same question for a dataroot that exists: a synthetic dataroot carries
its generator's split in ``synth_truth/splits.json``; a nuScenes dataroot uses the devkit's
official lists (mini: mini_train / mini_val; trainval + test: the paper's 850 / 150).
"""

from __future__ import annotations

import json
from pathlib import Path

from allogrid.errors import AllogridError

SPLITS_FILE = "synth_truth/splits.json"


def is_synthetic(dataroot: str | Path) -> bool:
    return (Path(dataroot) / SPLITS_FILE).is_file()


def write_synth_splits(dataroot: str | Path, splits: dict[str, list[str]]) -> None:
    path = Path(dataroot) / SPLITS_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(splits, indent=1))


def read_synth_splits(dataroot: str | Path) -> dict[str, list[str]]:
    path = Path(dataroot) / SPLITS_FILE
    try:
        splits = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise AllogridError(f"cannot read the synthetic split file {path}: {exc}") from exc
    if not isinstance(splits, dict) or not all(isinstance(splits.get(s), list) for s in ("train", "test")):
        raise AllogridError(f"{path}: expected {{'train': [names], 'test': [names]}}")
    return splits


def nuscenes_split(version: str, test_version: str | None, split: str) -> list[str]:
    from allogrid.scenes import scene_names

    dataset = {"source": "nuscenes", "version": version, "test_version": test_version}
    return scene_names({"dataset": dataset}, split)
