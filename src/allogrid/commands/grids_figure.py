"""Draw the paper's Fig. 2 from a grid file: allo and ego views of one window, side by side.

Writes ``--out`` (PNG: four instants of window ``--window``, common region outlined) and,
with ``--gif``, an animation of the whole window. Reads only the grid file.
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--grids", required=True, help="grid file (resources/grids/NAME.npz)")
    parser.add_argument("--out", required=True, help="PNG to write")
    parser.add_argument("--gif", default=None, help="also write this animated GIF")
    parser.add_argument("--window", type=int, default=0, help="window (sequence) index, default 0")


def run(args: argparse.Namespace) -> int:
    from allogrid.errors import AllogridError
    from allogrid.grids import figure, storage
    from allogrid.writable import check_outputs

    check_outputs(files=[args.out, args.gif])
    arrays, meta = storage.read(args.grids)
    # the file's contract (the one the sequences stage checks too), and the meta the figure reads
    storage.check_contract(args.grids, arrays, meta, needs=figure.META_NEEDS)
    n = arrays["ego"].shape[0]
    if not 0 <= args.window < n:
        raise AllogridError(f"--window {args.window} is out of range: {args.grids} holds {n} window(s)")
    figure.draw(arrays, meta, args.out, window=args.window, gif=args.gif)
    return 0
