"""Aggregate the grid filter's scores against ground truth over scenes (a DVC metrics file).

Reads the ``<stem>.accuracy.json`` that ``allogrid grids`` wrote next to each ``--grids``
file (or, with ``--grids-dir``, next to the grid file of each scene of ``--split``: the
run's test scenes by default, which is what the workflow scores; ``--split train`` scores
the training scenes the same way, as data the filter was not tuned on or was), and
writes ``--out``: the issue's figures over all scored scenes (share of visible
moving-agent cells classified dynamic, share of static-structure cells classified dynamic,
median velocity error, persistence behind occluders) and the same per scene.
"""

from __future__ import annotations

import argparse
import json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("--grids", nargs="+",
                       help="grid files (resources/grids/NAME.npz); their .accuracy.json is read")
    which.add_argument("--grids-dir",
                       help="folder of grid files: scores the run's scenes of --split found there")
    parser.add_argument("--split", default="test", choices=["train", "test", "all"],
                        help="with --grids-dir: which scenes of the run to score (default: test)")
    parser.add_argument("--out", required=True, help="metrics file, e.g. results/grid_accuracy.json")


def run(args: argparse.Namespace) -> int:
    from allogrid.atomic import write_text_atomic
    from allogrid.commands.grids import accuracy_path
    from allogrid.errors import AllogridError
    from allogrid.grids.accuracy import summary
    from allogrid.jsonfile import read_json
    from allogrid.writable import check_outputs

    check_outputs(files=[args.out])

    grids = args.grids
    if args.grids_dir:
        from pathlib import Path

        from allogrid.params import load
        from allogrid.scenes import scene_names

        grids = [Path(args.grids_dir) / f"{name}.npz" for name in scene_names(load(args.params), args.split)]
    parts, per_scene = [], {}
    for grid in grids:
        path = accuracy_path(grid)
        if not path.is_file():
            raise AllogridError(f"{path} is missing: run `allogrid grids --out {grid}` first")
        report = read_json(path, f"the accuracy record `allogrid grids --out {grid}` writes")
        if not isinstance(report, dict) or "scene" not in report or (report.get("scored") and
                                                                     not isinstance(report.get("accuracy"), dict)):
            raise AllogridError(f"{path}: expected the scores `allogrid grids` writes (scene, scored, accuracy)")
        if not report.get("scored"):
            continue
        try:
            scene_summary = summary([report["accuracy"]])
        except (KeyError, TypeError, ValueError) as err:
            raise AllogridError(f"{path}: not the scores this `allogrid grids` writes ({err})") from None
        parts.append(report["accuracy"])
        scene_summary.pop("goals")
        # (the scene's timing stays in its own file: in this DVC metric it would change on
        # every run)
        per_scene[report["scene"]] = scene_summary
    if not parts:
        # real nuScenes has no rasterised static truth: the metrics file says so instead of
        # failing, so the same DAG runs on both kinds of data
        out = {"scored": False, "scenes": 0,
               "reason": "no scene carried ground truth for scoring (only synthetic scenes do)"}
        write_text_atomic(args.out, json.dumps(out, indent=1) + "\n")
        return 0
    out = summary(parts)
    out["scored"] = True
    out["scenes"] = len(parts)
    out["per_scene"] = per_scene
    write_text_atomic(args.out, json.dumps(out, indent=1) + "\n")
    return 0
