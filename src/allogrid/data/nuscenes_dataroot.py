"""A real nuScenes dataroot: fetch its archives, unpack them, validate it, record a manifest.

Three ways to get one (``docs/data-nuscenes.md``): ``v1.0-mini`` from its public URL
(``download.mini_url``); ``v1.0-trainval`` / ``v1.0-test`` from the archives a user lists in
``download.archives`` (signed URLs or files already downloaded, after accepting nuScenes'
terms); or an extracted dataroot at ``dataset.root``, which is only validated.

The dataroot is complete for a version when ``<root>/<version>/.complete`` exists; it is
written last, after every archive was verified, unpacked and the tables and LIDAR_TOP files
checked, so later stages (which depend on that file) never see half a dataset.
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import os
import urllib.parse
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import orjson

from allogrid.atomic import write_text_atomic
from allogrid.data import download, unpack
from allogrid.data.tables import TABLES
from allogrid.errors import AllogridError

log = logging.getLogger(__name__)

VERSIONS = ("v1.0-mini", "v1.0-trainval", "v1.0-test")
MINI = "v1.0-mini"
LIDAR = "LIDAR_TOP"
COMPLETE = ".complete"
MANIFEST = "manifest.json"
DOWNLOADS = ".downloads"
GB = 1e9
# downloading needs room for the archive and, until it is deleted, its unpacked content
UNPACK_FACTOR = 2


def _now() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="seconds")


@dataclass(frozen=True)
class Archive:
    source: str            # URL or local path, as given
    sha256: str | None
    size: int | None

    @property
    def is_url(self) -> bool:
        return download.is_url(self.source) and not self.source.startswith("file:")

    @property
    def name(self) -> str:
        if download.is_url(self.source):
            return Path(urllib.parse.unquote(urllib.parse.urlsplit(self.source).path)).name
        return Path(self.source).name

    def local_path(self) -> Path:
        if self.source.startswith("file:"):
            return Path(urllib.parse.unquote(urllib.parse.urlsplit(self.source).path))
        return Path(self.source)

    def bytes_needed(self) -> int:
        if self.is_url:
            return UNPACK_FACTOR * (self.size or 0)
        path = self.local_path()
        return path.stat().st_size if path.is_file() else (self.size or 0)


def versions_of(dataset: dict[str, Any]) -> list[str]:
    """The versions a run needs: ``dataset.version`` and, if set, ``dataset.test_version``."""
    if dataset.get("source") != "nuscenes":
        raise AllogridError(
            f"dataset.source is {dataset.get('source')}: run allogrid synth"
            " (allogrid download is for dataset.source: nuscenes)"
        )
    wanted = [dataset["version"]]
    if dataset.get("test_version"):
        wanted.append(dataset["test_version"])
    for key, version in zip(("dataset.version", "dataset.test_version"), wanted, strict=False):
        if version not in VERSIONS:
            raise AllogridError(f"{key} is {version!r}: expected one of {', '.join(VERSIONS)}")
    return list(dict.fromkeys(wanted))


def archives_of(versions: list[str], params: dict[str, Any]) -> list[Archive]:
    out = []
    if MINI in versions:
        out.append(Archive(params["mini_url"], params.get("mini_sha256"), None))
    for i, entry in enumerate(params.get("archives") or []):
        source = entry.get("url") or entry.get("path")
        if not source or ("url" in entry and "path" in entry):
            raise AllogridError(f"download.archives[{i}]: give exactly one of url or path")
        out.append(Archive(str(source), entry.get("sha256"), entry.get("size")))
    names = [a.name for a in out]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise AllogridError(f"download.archives: two archives share the file name {dupes[0]}")
    return out


def validate_version(root: Path, version: str) -> dict[str, int]:
    """Check the 13 tables parse and every LIDAR_TOP file they name exists; return counts."""
    folder = root / version
    if not folder.is_dir():
        raise AllogridError(f"{folder}: version folder missing (expected {version}/ with the 13 tables)")
    missing = [t for t in TABLES if not (folder / f"{t}.json").is_file()]
    if missing:
        raise AllogridError(f"{folder}: missing tables {', '.join(missing)} (expected all 13)")
    counts: dict[str, int] = {}
    lidar_files: set[str] = set()
    for table in TABLES:
        path = folder / f"{table}.json"
        try:
            records = orjson.loads(path.read_bytes())
        except (OSError, orjson.JSONDecodeError) as exc:
            raise AllogridError(f"{path}: not a readable JSON table ({exc})") from exc
        if not isinstance(records, list) or not all(isinstance(r, dict) for r in records):
            raise AllogridError(f"{path}: expected a JSON list of records, got {type(records).__name__}")
        counts[table] = len(records)
        names = [r.get("filename") for r in records] if table in ("sample_data", "map") else []
        if not all(isinstance(n, str) for n in names):
            raise AllogridError(f"{path}: the 'filename' of some record is missing or not a string")
        if table == "sample_data":
            lidar_files = {n for n in names if f"/{LIDAR}/" in n}
        if table == "map":
            # the devkit opens every map's mask file when it loads the tables
            for name in names:
                if not (root / name).is_file():
                    raise AllogridError(f"{path}: map file {root / name} is missing")
        # before the next table is parsed: two of trainval's large tables at once would
        # double the peak
        del records, names
    present = set()
    for sub in ("samples", "sweeps"):
        d = root / sub / LIDAR
        if d.is_dir():
            present.update(f"{sub}/{LIDAR}/{e.name}" for e in os.scandir(d) if e.is_file())
    absent = sorted(lidar_files - present)
    if absent:
        raise AllogridError(
            f"{root}: {len(absent)} of {len(lidar_files)} {LIDAR} files named in"
            f" {folder / 'sample_data.json'} are missing (first: {root / absent[0]});"
            " give every archive of the version (the blobs hold the sweeps)"
        )
    if counts["scene"] == 0:
        raise AllogridError(f"{folder / 'scene.json'}: holds no scene")
    return {"scenes": counts["scene"], "samples": counts["sample"], "lidar_files": len(lidar_files)}


MANIFEST_SHAPE = ('an object {"archives": [{"name": str, "sha256": str, "unpacked_utc": str, ...}, ...], '
                  '"versions": {version: {...}}}')


def check_manifest(path: Path, manifest: Any) -> dict[str, Any]:
    """The parsed ``manifest.json`` at ``path``, checked to have the structure ``prepare``
    writes (``MANIFEST_SHAPE``); an AllogridError naming the file if it has not."""
    def refuse(what: str):
        raise AllogridError(f"{path}: {what}, expected {MANIFEST_SHAPE} (the record `allogrid download` "
                            "writes): delete the file to have it written anew")

    if not isinstance(manifest, dict):
        refuse(f"holds a JSON {type(manifest).__name__}")
    archives = manifest.get("archives", [])
    if not isinstance(archives, list):
        refuse(f"its `archives` is a {type(archives).__name__}")
    for i, entry in enumerate(archives):
        if not isinstance(entry, dict):
            refuse(f"archives[{i}] is {entry!r}")
        if not isinstance(entry.get("name"), str):
            refuse(f"archives[{i}] has no `name` string")
        for key in ("sha256", "expected_sha256", "unpacked_utc", "fetched_utc", "source"):
            if entry.get(key) is not None and not isinstance(entry[key], str):
                refuse(f"archives[{i}].{key} is {entry[key]!r}, not a string")
    if not isinstance(manifest.get("versions", {}), dict):
        refuse(f"its `versions` is a {type(manifest['versions']).__name__}")
    return manifest


def read_manifest(path: Path) -> dict[str, Any]:
    """``manifest.json`` at ``path``, parsed and checked (``check_manifest``)."""
    try:
        manifest = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise AllogridError(f"{path}: not a readable JSON manifest ({exc}); expected the record "
                            "`allogrid download` writes: delete the file to have it written anew") from exc
    return check_manifest(path, manifest)


def load_manifest(root: Path) -> dict[str, Any]:
    path = root / MANIFEST
    empty: dict[str, Any] = {"archives": [], "versions": {}}
    if not path.is_file():
        return empty
    try:
        manifest = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        log.warning("%s is unreadable; starting a new one", path)
        return empty
    # parsed but of another shape: counting archives as unpacked from it would be a guess
    check_manifest(path, manifest)
    manifest.setdefault("archives", [])
    manifest.setdefault("versions", {})
    return manifest


def _save_manifest(root: Path, manifest: dict[str, Any]) -> None:
    write_text_atomic(root / MANIFEST, json.dumps(manifest, indent=2) + "\n")


def _record(manifest: dict[str, Any], entry: dict[str, Any]) -> None:
    manifest["archives"] = [a for a in manifest["archives"] if a.get("name") != entry["name"]]
    manifest["archives"].append(entry)


def _already_unpacked(manifest: dict[str, Any], archive: Archive) -> bool:
    for entry in manifest["archives"]:
        if entry.get("name") == archive.name and entry.get("unpacked_utc"):
            return archive.sha256 is None or entry.get("sha256") == archive.sha256.lower()
    return False


def check_disk(root: Path, archives: list[Archive], min_free_gb: float) -> None:
    needed = max(min_free_gb * GB, sum(a.bytes_needed() for a in archives))
    free = download.disk_free_bytes(root)
    if free < needed:
        raise AllogridError(
            f"too little disk space at {root}: needed {needed / GB:.1f} GB, free {free / GB:.1f} GB"
            f" (download.min_free_gb is {min_free_gb}; each downloaded archive needs about"
            f" {UNPACK_FACTOR}x its size while it is unpacked)"
        )


def _fetch_and_unpack(root: Path, archive: Archive, manifest: dict[str, Any],
                      params: dict[str, Any], backoff_s: float) -> None:
    shown = download.redact(archive.source)
    if archive.is_url:
        path = root / DOWNLOADS / archive.name
        digest = download.fetch(archive.source, path, archive.sha256, archive.size,
                                retries=params["retries"], timeout_s=params["timeout_s"],
                                backoff_s=backoff_s)
    else:
        path = archive.local_path()
        digest = download.verify_file(path, archive.sha256, archive.size, source=str(path))
    entry = {
        "name": archive.name,
        "source": shown if archive.is_url else str(path.absolute()),
        "size": path.stat().st_size,
        "sha256": digest,
        "expected_sha256": archive.sha256,
        "fetched_utc": _now(),
    }
    _record(manifest, entry)
    _save_manifest(root, manifest)
    try:
        entry["members"] = unpack.unpack(path, root)
    except AllogridError:
        if archive.is_url:
            # the bytes verified (when a sha256 was given) yet do not unpack: refetching is the fix
            path.unlink(missing_ok=True)
        raise
    entry["unpacked_utc"] = _now()
    _save_manifest(root, manifest)
    if archive.is_url and not params["keep_archives"]:
        path.unlink(missing_ok=True)


def prepare(dataset: dict[str, Any], params: dict[str, Any], backoff_s: float = 1.0) -> dict[str, Any]:
    """Make ``dataset.root`` a complete dataroot for the wanted versions; return a summary.

    ``dataset`` and ``params`` are the ``dataset`` and ``download`` sections of params.yaml.
    """
    versions = versions_of(dataset)
    root = Path(dataset["root"])
    archives = archives_of(versions, params)

    def all_valid() -> dict[str, dict[str, int]] | None:
        try:
            return {v: validate_version(root, v) for v in versions}
        except AllogridError as exc:
            # a marker left from an earlier run must not outlive the data it vouched for
            for v in versions:
                (root / v / COMPLETE).unlink(missing_ok=True)
            if not archives:
                raise
            log.info("dataroot %s is not complete yet (%s); downloading", root, exc)
            return None

    tables_there = all((root / v / f"{t}.json").is_file() for v in versions for t in TABLES)
    if not archives and not tables_there:
        missing = [v for v in versions if not (root / v).is_dir()]
        raise AllogridError(
            f"dataset.root {root}: no nuScenes dataroot there (missing {', '.join(missing) or 'tables'})"
            " and download.archives is empty: list the archives (signed URLs or local paths),"
            " or point dataset.root at an extracted dataroot"
        )
    summary = all_valid() if tables_there else None
    downloaded: list[str] = []
    manifest = load_manifest(root)
    if summary is None:
        unpack.remove_stale(root)
        todo = [a for a in archives if not _already_unpacked(manifest, a)]
        check_disk(root, todo, float(params["min_free_gb"]))
        for archive in todo:
            log.info("archive %s", download.redact(archive.source))
            _fetch_and_unpack(root, archive, manifest, params, backoff_s)
            downloaded.append(archive.name)
        skipped = [a.name for a in archives if a not in todo]
        try:
            summary = {v: validate_version(root, v) for v in versions}
        except AllogridError as exc:
            if not skipped:
                raise
            raise AllogridError(
                f"{exc}; {', '.join(skipped)} counted as unpacked by {root / MANIFEST}:"
                " delete their entries there (or the whole file) to unpack them again"
            ) from exc
    else:
        log.info("dataroot %s is complete for %s: nothing to download", root, ", ".join(versions))
    for version, counts in summary.items():
        manifest["versions"][version] = {**counts, "validated_utc": _now()}
    try:
        _save_manifest(root, manifest)
        for version, counts in summary.items():
            write_text_atomic(root / version / COMPLETE, json.dumps(counts) + "\n")
    except PermissionError as exc:
        raise AllogridError(
            f"dataset.root {root} is not writable ({exc}): this stage records manifest.json and"
            f" <version>/{COMPLETE} there; use a writable copy or a folder of symlinks"
        ) from exc
    return {"root": str(root), "versions": summary, "downloaded": downloaded}
