"""Run the dynamic occupancy grid filter over one scene; write its ego and allo windows.

Reads the dataroot at ``dataset.root`` (versions ``dataset.version`` and, when set,
``dataset.test_version``), runs the four-state filter over the scene's 10 Hz lidar frames
and writes ``--out`` (a compressed .npz: ego/allo views, common-region masks, poses; see
docs/grids.md) and, next to it, ``<out stem>.accuracy.json``: the filter scored against
the ground truth on synthetic scenes (``{"scored": false}`` on real ones), plus timings.
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

from allogrid.commands.arguments import positive_int

log = logging.getLogger(__name__)


def accuracy_path(grid_path: str | Path) -> Path:
    """Where ``allogrid grids`` puts the per-scene scores of a grid file."""
    grid_path = Path(grid_path)
    return grid_path.with_name(grid_path.name.removesuffix(".npz") + ".accuracy.json")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scene", required=True, help="scene name (nuScenes scene.name)")
    parser.add_argument("--out", required=True, help="grid file to write, e.g. resources/grids/NAME.npz")
    parser.add_argument("--dataset", default=None, type=Path,
                        help="the data stage's manifest (resources/dataset.json): read the scene's record it "
                             "lists instead of the dataroot's tables")
    parser.add_argument("--device", default=None, choices=["auto", "cpu", "cuda"],
                        help="overrides grids.device")
    parser.add_argument("--threads", type=positive_int, default=1,
                        help="torch CPU threads (default 1: scenes run as parallel jobs)")


def run(args: argparse.Namespace) -> int:
    import itertools

    from allogrid import startup
    from allogrid.atomic import write_text_atomic
    from allogrid.data import records
    from allogrid.data import splits as splits_mod
    from allogrid.data.synth import truth as synth_truth
    from allogrid.errors import AllogridError
    from allogrid.grids import storage
    from allogrid.grids.config import grids_config, window_config
    from allogrid.params import load
    from allogrid.writable import check_outputs

    params = load(args.params)
    cfg = grids_config(params)
    wcfg = window_config(params)
    # grids.allo_ahead_m = size_m - allo_behind_m is checked by load, with every other command
    if not str(args.out).endswith(".npz"):
        raise AllogridError(f"--out must name a .npz file, got {args.out}")
    check_outputs(files=[args.out, accuracy_path(args.out)])
    ds = params["dataset"]
    # the scene's own records and its first sweep before torch is imported: an unknown or
    # broken scene is reported at once, and as such, not as a scene without ground truth
    scene = records.open_scene(ds, args.scene, args.dataset)
    frames = scene.frames(rate_hz=1.0 / wcfg.dt_s)
    first = next(frames)
    log.info("scene %s: " + startup.STARTUP_MESSAGE, args.scene, startup.seconds_since_process_start(),
             startup.peak_memory_gb())
    boxes_at = static_lookup = None
    if splits_mod.is_synthetic(ds["root"]):
        static_map = synth_truth.load_static_map(ds["root"], args.scene)
        static_lookup = static_map.lookup
        boxes_at = scene.boxes

    n_hint = scene.n_frames(rate_hz=1.0 / wcfg.dt_s)
    n_windows = len(wcfg.starts(n_hint))
    storage.check_free_space(args.out, storage.expected_bytes(n_windows, wcfg.frames, cfg.view_cells))

    import torch

    from allogrid.devices import resolve_device
    from allogrid.grids.scene import run_scene

    torch.set_num_threads(args.threads)
    # the filter's float64 tensors have no MPS form
    device = resolve_device(args.device or cfg.device, "grids.device (or --device)", supports=("cuda", "cpu"))
    log.info("scene %s: filter %d x %d cells at %.2f m on %s", args.scene, cfg.filter_cells,
             cfg.filter_cells, cfg.resolution_m, device)
    result = run_scene(itertools.chain([first], frames), cfg, wcfg, device, boxes_at, static_lookup,
                       n_frames_hint=n_hint)
    meta = {**grid_meta(args.scene, ds, cfg, wcfg, result.frames), **result.extra}
    storage.write(args.out, result.arrays, meta)
    fps = result.frames / result.filter_s if result.filter_s > 0 else None
    report = {
        "scene": args.scene,
        "scored": result.accuracy is not None,
        "accuracy": result.accuracy,
        "timing": {"frames": result.frames, "filter_s": round(result.filter_s, 3),
                   "total_s": round(result.total_s, 3), "filter_fps": round(fps, 2) if fps else None,
                   "device": str(device), "threads": torch.get_num_threads()},
    }
    write_text_atomic(accuracy_path(args.out), json.dumps(report, indent=1) + "\n")
    dropped = result.extra["windows_dropped"]
    log.info("scene %s: %d frames, %d windows (%d dropped across %d gap(s) in the sweep chain, %d at the "
             "scene's end), filter %.1f frames/s, total %.1f s", args.scene, result.frames,
             len(result.arrays["window_start"]), dropped["at_gap"], len(result.extra["frame_gaps"]),
             dropped["at_scene_end"], fps or 0.0, result.total_s)
    return 0


def grid_meta(scene: str, ds: dict, cfg, wcfg, scene_frames: int) -> dict:
    """The ``meta`` record of a grid file: what it holds and how it was made."""
    import dataclasses

    return {
        "scene": scene,
        "dataset_version": ds["version"],
        "resolution_m": cfg.resolution_m,
        "size_m": cfg.size_m,
        "allo_behind_m": cfg.allo_behind_m,
        "allo_ahead_m": cfg.allo_ahead_m,
        "dt_s": wcfg.dt_s,
        "frames_in": wcfg.frames_in,
        "frames_out": wcfg.frames_out,
        "window_stride": wcfg.window_stride,
        "scene_frames": scene_frames,
        "channels": ["unknown", "dynamic", "static"],
        "quantisation": "uint8 = round(255 * p)",
        "velocity": {"channels": ["v_col", "v_row"], "dtype": "float16", "unit": "m/s",
                     "axes": "image axes of each view: v_col along increasing column (right), "
                             "v_row along increasing row (down); over the ground; 0 where no particle voted or G is 0"},
        "rows": "row 0 = far edge ahead; column 0 = left edge",
        "grids_params": dataclasses.asdict(cfg),
    }
