"""Generate the synthetic nuScenes-format dataroot (or draw one scene with --preview).

Writes ``dataset.root`` (version folder ``dataset.version``: the 13 tables, 20 Hz LIDAR_TOP
sweeps with 2 Hz keyframes, annotations) plus ``synth_truth/`` (static structure per scene,
the split), atomically, ``<root>/<version>/.complete`` last. Reads params sections
``dataset`` and ``synth``. ``--preview OUT.png`` draws a scene from above instead (road
network, static structure, ego path, agents, one lidar sweep) without writing the dataroot.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from allogrid.commands.arguments import positive_int


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--jobs", type=positive_int, default=1, help="scenes generated in parallel (processes)")
    parser.add_argument("--preview", type=Path, metavar="OUT.png", help="draw a scene instead of generating")
    parser.add_argument("--scene", help="scene to preview (default: the first training scene)")
    parser.add_argument("--sweep", type=float, default=None, help="preview: time [s] of the sweep drawn (default: mid-scene)")


def run(args: argparse.Namespace) -> int:
    from allogrid import params as P
    from allogrid.errors import AllogridError
    from allogrid.writable import check_outputs

    params = P.load(args.params)
    if params["dataset"]["source"] != "synth":
        raise AllogridError(
            f"{args.params}: dataset.source is {params['dataset']['source']!r}; `allogrid synth` "
            "generates the synthetic dataset only (dataset.source: synth)"
        )
    if args.jobs < 1:
        raise AllogridError(f"--jobs must be at least 1, got {args.jobs}")
    if args.preview is not None:
        from allogrid.data.synth.preview import draw_preview

        check_outputs(files=[args.preview])
        draw_preview(params["synth"], args.preview, args.scene, args.sweep)
        return 0
    if args.scene is not None:
        raise AllogridError("--scene only applies with --preview")
    from allogrid.data.synth.dataroot import generate_dataroot

    check_outputs(folders=[params["dataset"]["root"]])
    generate_dataroot(params, jobs=args.jobs)
    return 0
