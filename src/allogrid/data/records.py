"""The per-scene record store: written once by the data stage, read by each grid job.

``allogrid data`` reads the dataroot's tables once (``allogrid.data.tables``) and writes one
record per planned scene into the folder ``scenes/`` beside its manifest
(``resources/dataset.json``), whose ``scene_records`` lists each record's sha256. A grid job
given the manifest opens its scene's record and checks the digest, so it reads exactly what
the data stage checked, without the tables. Without a manifest (a grid job run by hand) the
scene's record is built from the tables, with the same checks.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from allogrid.data import scene_record, tables
from allogrid.data import splits as splits_mod
from allogrid.errors import AllogridError
from allogrid.jsonfile import read_json
from allogrid.progress import progress

log = logging.getLogger(__name__)

FOLDER = "scenes"


def folder_of(manifest: str | Path) -> Path:
    """The records folder that belongs to a data-stage manifest."""
    return Path(manifest).with_name(FOLDER)


def write_all(dataset: dict[str, Any], planned: dict[str, list[str]], folder: Path) -> dict[str, str]:
    """Check and write the record of every planned scene into ``folder``; their sha256 by name.

    Version folders are read one after the other, so that only one version's tables are
    held at a time. Under the official split each version holds the splits
    ``tables.versions_of`` gives it; under ``dataset.split: location`` a scene of either
    version may be in either split, so each version writes the planned scenes it holds."""
    root = Path(dataset["root"])
    synth_splits = splits_mod.read_synth_splits(root) if splits_mod.is_synthetic(root) else None
    by_location = dataset.get("split", "official") == "location"
    digests: dict[str, str] = {}
    for version, param, splits in tables.versions_of(dataset["version"], dataset.get("test_version")):
        version_tables = tables.VersionTables(root, version, param)
        present, before = set(version_tables.scene_names()), len(digests)
        for split in (planned if by_location else splits):
            allowed = present & set(synth_splits[split]) if synth_splits is not None else present
            names = [name for name in planned[split] if name in allowed] if by_location else planned[split]
            _refuse_missing(root, split, [name for name in names if name not in allowed])
            for name in progress(names, desc=f"data {version} {split}", unit="scene"):
                digests[name] = scene_record.write(folder / f"{name}.json", version_tables.record(name))
        log.info("%s: %d scene records written", version, len(digests) - before)
        del version_tables
    for split in planned:
        _refuse_missing(root, split, [name for name in planned[split] if name not in digests])
    return digests


def _refuse_missing(root: Path, split: str, missing: list[str]) -> None:
    if missing:
        raise AllogridError(
            f"{len(missing)} {split} scene(s) the run plans with are not in {root}: "
            f"{missing[:5]}{' ...' if len(missing) > 5 else ''}")


def from_manifest(manifest: str | Path, dataset: dict[str, Any], scene: str) -> dict[str, Any]:
    """The scene's record, as the data stage that wrote ``manifest`` checked it."""
    content = read_json(Path(manifest), "the dataset manifest `allogrid data` writes")
    if not isinstance(content, dict) or not isinstance(content.get("scene_records"), dict):
        raise AllogridError(f"{manifest}: no 'scene_records' (written by an older `allogrid data`?): "
                            "rerun `allogrid data`")
    made_for = {key: content.get(key) for key in ("root", "version", "test_version")}
    wanted = {key: dataset.get(key) for key in ("root", "version", "test_version")}
    if made_for != wanted:
        raise AllogridError(f"{manifest} describes the dataset {made_for}, but the params name {wanted}: "
                            "rerun `allogrid data`")
    digests = content["scene_records"].get("sha256")
    if not isinstance(digests, dict) or scene not in digests:
        raise AllogridError(f"scene {scene!r} not found in {manifest} (the scenes this run plans with; "
                            f"{len(digests) if isinstance(digests, dict) else 0} listed)")
    return scene_record.read(folder_of(manifest) / f"{scene}.json", expect_sha256=digests[scene])


def open_scene(dataset: dict[str, Any], scene: str, manifest: str | Path | None = None) -> scene_record.IndexedScene:
    """A grid job's scene: from the data stage's records when ``manifest`` is given, else
    built from the tables."""
    if manifest is not None:
        record = from_manifest(manifest, dataset, scene)
    else:
        root = Path(dataset["root"])
        if not root.is_dir():
            raise AllogridError(f"dataroot not found: {root} (dataset.root)")
        record = tables.find_scene(root, dataset["version"], dataset.get("test_version"), scene)
    return scene_record.IndexedScene(record, dataset["root"])
