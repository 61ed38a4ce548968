"""All scenes of both splits, written as one nuScenes dataroot, atomically.

Everything is generated into a temporary sibling of ``dataset.root`` and renamed into place
at the end, with ``<version>/.complete`` written last, so an interrupted run leaves nothing
that a later stage (or Snakemake) would take for a finished dataroot.
"""

from __future__ import annotations

import json
import logging
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from allogrid.atomic import atomic_path
from allogrid.data import splits as splits_mod
from allogrid.data.synth import truth as synth_truth
from allogrid.data.tables import TABLES
from allogrid.errors import AllogridError
from allogrid.progress import progress
from allogrid.scenes import synth_scene_name

log = logging.getLogger(__name__)

COMPLETE = ".complete"


def scene_list(cfg: dict) -> list[tuple[str, int, str]]:
    return [(split, i, synth_scene_name(split, i)) for split in ("train", "test")
            for i in range(cfg[f"scenes_{split}"])]


def build_scene(cfg: dict, split: str, index: int, dataroot: Path) -> dict[str, list[dict]]:
    """Simulate one scene, write its sweeps and static truth; return its table records."""
    from allogrid.data.synth.scene import simulate_scene
    from allogrid.data.synth.world import rasterise
    from allogrid.data.synth.writer import write_scene

    name = synth_scene_name(split, index)
    sim = simulate_scene(cfg, split, index)
    records = write_scene(sim, name, split, index, cfg, dataroot)
    static = synth_truth.StaticMap(np.zeros(2), float(cfg["truth_resolution_m"]),
                                   rasterise(sim.world, cfg["truth_resolution_m"]))
    (dataroot / synth_truth.TRUTH_DIR).mkdir(parents=True, exist_ok=True)
    synth_truth.save_static_map(synth_truth.truth_path(dataroot, name), static)
    return records


def _write_map_png(path: Path) -> None:
    from PIL import Image

    path.parent.mkdir(parents=True, exist_ok=True)
    # the devkit only needs the file to exist (it loads map masks lazily); 8 x 8 black
    Image.fromarray(np.zeros((8, 8), dtype=np.uint8)).save(path)


def generate_dataroot(params: dict, jobs: int = 1) -> Path:
    """Generate ``dataset.root`` from the ``synth`` section; returns the dataroot."""
    from allogrid.data.synth.scene import check_params
    from allogrid.data.synth.writer import MAP_FILE, shared_tables

    cfg = params["synth"]
    check_params(cfg)
    root = Path(params["dataset"]["root"])
    version = params["dataset"]["version"]
    scenes = scene_list(cfg)
    if root.exists() and any(root.iterdir()) and not splits_mod.is_synthetic(root):
        # replacing the folder wholesale must never delete a real (downloaded) dataroot
        raise AllogridError(
            f"dataset.root {root} exists and is not a synthetic dataroot (no {splits_mod.SPLITS_FILE}); "
            "refusing to replace it: point dataset.root at a new folder for dataset.source: synth"
        )
    with atomic_path(root, directory=True) as tmp:
        per_scene: dict[str, dict] = {}
        bar = progress(total=len(scenes), desc="synth scenes", unit="scene")
        if jobs > 1:
            with ProcessPoolExecutor(max_workers=jobs) as pool:
                futures = {pool.submit(build_scene, cfg, split, i, tmp): name for split, i, name in scenes}
                for fut in as_completed(futures):
                    per_scene[futures[fut]] = fut.result()
                    bar.update()
        else:
            for split, i, name in scenes:
                per_scene[name] = build_scene(cfg, split, i, tmp)
                bar.update()
        bar.close()
        tables = {t: [] for t in TABLES}
        for _, _, name in scenes:  # a fixed order, whatever order the workers finished in
            for table, records in per_scene[name].items():
                tables[table].extend(records)
        tables.update(shared_tables([rec["token"] for rec in tables["log"]]))
        table_dir = tmp / version
        table_dir.mkdir(parents=True, exist_ok=True)
        for table in TABLES:
            (table_dir / f"{table}.json").write_text(json.dumps(tables[table]))
        _write_map_png(tmp / MAP_FILE)
        splits_mod.write_synth_splits(tmp, {s: [n for sp, _, n in scenes if sp == s] for s in ("train", "test")})
        (table_dir / COMPLETE).write_text(json.dumps({"scenes": len(scenes), "seed": cfg["seed"]}) + "\n")
    log.info("wrote %d synthetic scenes to %s (version %s)", len(scenes), root, version)
    return root
