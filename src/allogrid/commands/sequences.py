"""Gather the scenes' grid windows into train and test sets of one frame kind.

Reads the `sequence` and `models` sections (input sizes) and the scene split; writes
train/test arrays at every network input size, the test set blacked out outside the
common region (see the package allogrid.sequences).
"""

from __future__ import annotations

from pathlib import Path


def add_arguments(parser) -> None:
    parser.add_argument("--frame", required=True, choices=["allo", "ego"], help="which view of the grids to cut into windows")
    parser.add_argument("--grids-dir", default="resources/grids", type=Path, help="the grids stage's folder of per-scene files")
    parser.add_argument("--out", required=True, type=Path, help="output folder, e.g. resources/sequences/allo")


def run(args) -> int:
    from allogrid import params as P
    from allogrid.params import input_sizes
    from allogrid.scenes import scene_names
    from allogrid.sequences.build import build_sequences
    from allogrid.writable import check_outputs

    params = P.load(args.params)
    check_outputs(folders=[args.out])
    seq = params["sequence"]
    paths = {
        split: [args.grids_dir / f"{name}.npz" for name in scene_names(params, split)]
        for split in ("train", "test")
    }
    build_sequences(
        paths["train"],
        paths["test"],
        frame=args.frame,
        sizes=input_sizes(params),
        window_len=seq["frames_in"] + seq["frames_out"],
        test_per_scene=seq["per_scene"],
        out_dir=args.out,
        # the grids' own record of the quantities this stage's parameters also fix
        expect={key: (f"sequence.{key}", seq[key]) for key in ("frames_in", "frames_out", "dt_s")},
    )
    return 0
