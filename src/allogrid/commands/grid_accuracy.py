"""Aggregate the grid filter's scores against ground truth over scenes (a DVC metrics file).

Reads the ``<stem>.accuracy.json`` that ``allogrid grids`` wrote next to each ``--grids``
file (or, with ``--grids-dir``, next to the grid file of each scene of ``--split``: the
run's test scenes by default, which is what the workflow scores; ``--split train`` scores
the training scenes the same way, as data the filter was not tuned on or was), and
writes ``--out``: the accuracy figures (docs/grids.md, "How good it is") over all scored scenes (share of visible
moving-agent cells classified dynamic, share of static-structure cells classified dynamic,
median velocity error, persistence behind occluders) and the same per scene.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from allogrid.errors import AllogridError
from allogrid.values import is_count, is_finite


def add_arguments(parser: argparse.ArgumentParser) -> None:
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("--grids", nargs="+",
                       help="grid files (resources/grids/NAME.npz); their .accuracy.json is read")
    which.add_argument("--grids-dir",
                       help="folder of grid files: scores the run's scenes of --split found there")
    parser.add_argument("--split", default="test", choices=["train", "test", "all"],
                        help="with --grids-dir: which scenes of the run to score (default: test)")
    parser.add_argument("--out", required=True, help="metrics file, e.g. results/grid_accuracy.json")


# the counts of one scene's record (`grids.accuracy.AccuracyScorer.result`): each part is
# a subset of its whole, so a share above 1 or below 0 can only come from a damaged record
COUNTS = ("frames", "moving_visible_cells", "moving_visible_dynamic", "static_cells", "static_dynamic")
PARTS = (("moving_visible_dynamic", "moving_visible_cells"), ("static_dynamic", "static_cells"))


def _duration(v) -> bool:
    # json reads NaN and Infinity: a NaN summed into the figures makes the metrics file invalid JSON
    return is_finite(v) and v >= 0


def check_record(report, path: Path, scene: str, grid) -> None:
    """Refuse, by file, a per-scene record that `allogrid grids` cannot have written: the
    summary sums its counts and pools its samples with every other scene's, so one bad
    value would move (or NaN) the run's figures without a word."""
    def fail(what: str) -> None:
        raise AllogridError(f"{path}: {what}; expected the scores `allogrid grids --out {grid}` writes: rerun it")

    if not isinstance(report, dict):
        fail("not an object with scene, scored and accuracy")
    if report.get("scene") != scene:
        fail(f"`scene` is {report.get('scene')!r}, not {scene!r} (the scene its file name says)")
    if not isinstance(report.get("scored"), bool):
        fail(f"`scored` is {report.get('scored')!r}, not true or false")
    if not report["scored"]:
        return
    acc = report.get("accuracy")
    if not isinstance(acc, dict):
        fail("`scored` is true but `accuracy` is not an object")
    for key in COUNTS:
        if not is_count(acc.get(key)):
            fail(f"`accuracy.{key}` is {acc.get(key)!r}, not a count (a non-negative integer)")
    for part, whole in PARTS:
        if acc[part] > acc[whole]:
            fail(f"`accuracy.{part}` = {acc[part]} exceeds `accuracy.{whole}` = {acc[whole]}, "
                 "the cells it is a share of")
    errors = acc.get("velocity_errors_mps")
    if not isinstance(errors, list):
        fail(f"`accuracy.velocity_errors_mps` is {str(errors)[:60]}, not a list of speeds")
    for i, e in enumerate(errors):
        if not _duration(e):
            fail(f"`accuracy.velocity_errors_mps[{i}]` is {e!r}, not a finite non-negative speed in m/s")
    events = acc.get("occlusions")
    if not isinstance(events, list):
        fail(f"`accuracy.occlusions` is {str(events)[:60]}, not a list of events")
    for i, ev in enumerate(events):
        where = f"accuracy.occlusions[{i}]"
        if not isinstance(ev, dict):
            fail(f"`{where}` is {str(ev)[:60]}, not an event object")
        if "detected" not in ev:
            fail(f"`{where}` has no `detected` flag (a record of an older `allogrid grids`, before events carried it)")
        for key in ("censored", "detected"):
            if not isinstance(ev.get(key), bool):
                fail(f"`{where}.{key}` is {ev.get(key)!r}, not true or false")
        for key in ("persistence_s", "occluded_s", "mass_at_last_hit"):
            if not _duration(ev.get(key)):
                fail(f"`{where}.{key}` is {ev.get(key)!r}, not a finite non-negative number")
        # the persistence ends within the occlusion (censored at its length at most)
        if ev["persistence_s"] > ev["occluded_s"] + 1e-9:
            fail(f"`{where}.persistence_s` = {ev['persistence_s']} exceeds its `occluded_s` = {ev['occluded_s']}")


def run(args: argparse.Namespace) -> int:
    from allogrid.atomic import write_text_atomic
    from allogrid.commands.grids import accuracy_path
    from allogrid.grids.accuracy import summary
    from allogrid.jsonfile import read_json
    from allogrid.sequences.windows import scene_of
    from allogrid.writable import check_outputs

    check_outputs(files=[args.out])

    grids = [Path(g) for g in args.grids] if args.grids else None
    if args.grids_dir:
        from allogrid.params import load
        from allogrid.scenes import scene_names

        grids = [Path(args.grids_dir) / f"{name}.npz" for name in scene_names(load(args.params), args.split)]
    parts, per_scene, seen = [], {}, set()
    for grid in grids:
        path = accuracy_path(grid)
        if not path.is_file():
            raise AllogridError(f"{path} is missing: run `allogrid grids --out {grid}` first")
        scene = scene_of(grid)
        if scene in seen:
            # summed twice, one scene would weigh double in every figure
            raise AllogridError(f"{grid}: scene {scene!r} is given twice; expected each scene's grid file once")
        seen.add(scene)
        report = read_json(path, f"the accuracy record `allogrid grids --out {grid}` writes")
        check_record(report, path, scene, grid)
        if not report["scored"]:
            continue
        # (check_record has refused every record that summary could not sum)
        scene_summary = summary([report["accuracy"]])
        parts.append(report["accuracy"])
        scene_summary.pop("goals")
        # (the scene's timing stays in its own file: in this DVC metric it would change on
        # every run)
        per_scene[scene] = scene_summary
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
    # every input was checked above; NaN here would still be a bug, and never invalid JSON
    write_text_atomic(args.out, json.dumps(out, indent=1, allow_nan=False) + "\n")
    return 0
