"""Which scenes a run uses, known from the parameters alone, before any data exists.

The workflow needs the scene names to plan one grids job per scene (Snakemake) and one
``grids@<scene>`` stage per scene (DVC, through ``workflow/scenes.yaml``). Synthetic scene
names follow from the generator's counts; nuScenes' from the devkit's official split lists,
or, with ``dataset.split: location``, from the locations in the dataroot's log table (the
one split that needs the data first).
"""

from __future__ import annotations

from allogrid.errors import AllogridError

SPLITS = ("train", "test")


def synth_scene_name(split: str, index: int) -> str:
    return f"synth-{split}-{index:04d}"


def _nuscenes_splits(params: dict) -> dict[str, list[str]]:
    if params["dataset"].get("split", "official") == "location":
        return _location_splits(params["dataset"])
    from allogrid.data.devkit import nuscenes_class

    nuscenes_class()  # the devkit package, imported with its scikit-learn deferred
    from nuscenes.utils.splits import create_splits_scenes

    official = create_splits_scenes()
    version = params["dataset"]["version"]
    test_version = params["dataset"].get("test_version")
    if version == "v1.0-mini":
        return {"train": official["mini_train"], "test": official["mini_val"]}
    if version == "v1.0-trainval" and test_version == "v1.0-test":
        # the paper: all 850 trainval scenes train, the 150 test scenes test
        return {"train": official["train"] + official["val"], "test": official["test"]}
    if version == "v1.0-trainval":
        return {"train": official["train"], "test": official["val"]}
    raise AllogridError(
        f"dataset.version {version!r} (test_version {test_version!r}) has no split: expected "
        "v1.0-mini, or v1.0-trainval with optional dataset.test_version v1.0-test"
    )


def _location_splits(dataset: dict) -> dict[str, list[str]]:
    """``dataset.split: location``: every scene of the dataroot's version (and test version),
    tested where its log's location is one of ``dataset.test_locations``, trained elsewhere.
    The locations are in the dataroot's log table, so it must exist first."""
    from pathlib import Path

    from allogrid.data.tables import scene_locations, versions_of

    wanted = list(dataset["test_locations"])  # not empty (allogrid.params.check_consistent)
    root = Path(dataset["root"])
    located: dict[str, str] = {}
    for version, param, _ in versions_of(dataset["version"], dataset.get("test_version")):
        if not (root / version).is_dir():
            raise AllogridError(f"dataset.split is 'location': the scenes' locations are read from "
                                f"{root / version / 'log.json'}, which does not exist yet: run `allogrid data` "
                                f"(or `allogrid download`) first, then the workflow")
        located.update(scene_locations(root, version, param))
    present = sorted(set(located.values()))
    missing = [loc for loc in wanted if loc not in present]
    if missing:
        raise AllogridError(f"dataset.test_locations names {missing}, but no scene of {root} was recorded there: "
                            f"its logs' locations are {present}")
    split = {"train": [n for n, loc in located.items() if loc not in wanted],
             "test": [n for n, loc in located.items() if loc in wanted]}
    if not split["train"]:
        raise AllogridError(f"dataset.test_locations {wanted} holds every location of {root} ({present}): leave at "
                            "least one for the training scenes")
    return split


def scene_names(params: dict, split: str) -> list[str]:
    """The names of the scenes of ``split`` ("train", "test" or "all")."""
    if split == "all":
        return [name for s in SPLITS for name in scene_names(params, s)]
    if split not in SPLITS:
        raise AllogridError(f"unknown split {split!r}: expected one of {SPLITS} or 'all'")
    if params["dataset"]["source"] == "synth":
        count = params["synth"][f"scenes_{split}"]
        return [synth_scene_name(split, i) for i in range(count)]
    # the first max_scenes of each split: a profile tried on part of nuScenes
    return list(_nuscenes_splits(params)[split])[: params["dataset"].get("max_scenes")]
