"""Make the dataroot of this run: generate it (dataset.source: synth) or fetch nuScenes.

The one data stage both workflow front ends call, so that dvc.yaml and the Snakefile need no
condition on the source. It runs `allogrid synth` or `allogrid download`, checks that every
scene the run plans with (allogrid.scenes) is in the dataroot, and writes, last, a small
manifest (`resources/dataset.json`) that later stages depend on.
"""

from __future__ import annotations

import logging
from pathlib import Path

from allogrid.commands.arguments import positive_int

log = logging.getLogger(__name__)


def add_arguments(parser) -> None:
    parser.add_argument("--jobs", type=positive_int, default=1, help="parallel processes for synth")
    parser.add_argument("--out", type=Path, default=Path("resources/dataset.json"),
                        help="the dataset manifest, written last; the scene records go into its folder's scenes/")


def _package_sha256(package: str) -> str:
    """One digest of a package's Python sources, in a stable order."""
    import hashlib
    from importlib import resources

    digest = hashlib.sha256()
    root = resources.files(package)
    for path in sorted(Path(str(root)).rglob("*.py")):
        digest.update(path.relative_to(Path(str(root))).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def run(args) -> int:
    import json

    from allogrid import params as P
    from allogrid.atomic import atomic_path, write_text_atomic
    from allogrid.cli import main as cli_main
    from allogrid.data import records
    from allogrid.data.nuscenes_dataroot import MANIFEST, read_manifest
    from allogrid.errors import AllogridError
    from allogrid.scenes import scene_names
    from allogrid.writable import check_outputs

    params = P.load(args.params)
    dataset = params["dataset"]
    folder = records.folder_of(args.out)
    check_outputs(files=[args.out], folders=[dataset["root"], folder])
    if dataset["source"] == "synth":
        argv = ["synth", *P.params_argv(args.params), "--jobs", str(args.jobs)]
    else:
        argv = ["download", *P.params_argv(args.params)]
    if cli_main(argv) != 0:
        raise AllogridError(f"`allogrid {' '.join(argv)}` failed (see its message above)")

    planned = {split: scene_names(params, split) for split in ("train", "test")}
    # every record the later stages will read, checked here once and written per scene, so
    # that a broken dataroot stops the run before any grid is computed and a grid job reads
    # its scene alone (the points are checked as each sweep is read)
    with atomic_path(folder, directory=True) as tmp:
        digests = records.write_all(dataset, planned, tmp)
    summary = {"source": dataset["source"], "root": dataset["root"], "version": dataset["version"],
               "test_version": dataset.get("test_version"), "scenes": planned,
               "scene_records": {"folder": records.FOLDER, "sha256": digests}}
    # Later stages depend on this file, not on the (possibly huge, untracked) dataroot, so
    # it must change whenever the dataroot could: it carries the parameters and the code
    # that made it (and, for nuScenes, the archives' sha256 from the download manifest).
    summary["made_with"] = {
        "params": {key: params[key] for key in ("dataset", dataset["source"] if dataset["source"] == "synth" else "download")},
        "code_sha256": _package_sha256("allogrid.data"),
    }
    manifest = Path(dataset["root"]) / MANIFEST
    if manifest.is_file():
        summary["download_manifest"] = read_manifest(manifest)
    write_text_atomic(args.out, json.dumps(summary, indent=1))
    log.info("dataroot %s ready: %d train and %d test scenes", dataset["root"],
             len(planned["train"]), len(planned["test"]))
    return 0
