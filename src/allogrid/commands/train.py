"""Train one network on one frame kind (ego- or allo-centric grids).

Reads models.<net>, train and sequence from the params file and
<sequences>/train_<input_size>.npy (``--sequences``, default <data>/<frame>); writes
<out>/model.pt (atomically, at the end), <out>/checkpoint.pt (every epoch, for resume),
<out>/train.json and <out>/dvclive/.
Rerunning a killed run resumes from its checkpoint. Under ``torchrun --nproc-per-node N``
it trains data-parallel.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--net", required=True, help="registered network (prednet, predrnn, lmc)")
    parser.add_argument("--frame", required=True, choices=["ego", "allo"], help="grid frame kind")
    parser.add_argument("--data", default="resources/sequences",
                        help="sequences stage output folder, read at <data>/<frame> (default: %(default)s)")
    parser.add_argument("--sequences", default=None,
                        help="this frame's sequences folder (overrides --data; the workflow passes its input)")
    parser.add_argument("--out", default=None, help="output folder (default: results/models/NET_FRAME)")
    parser.add_argument("--device", default=None, choices=["auto", "cpu", "cuda", "mps"],
                        help="overrides train.device")


def run(args: argparse.Namespace) -> int:
    from allogrid import params as params_mod
    from allogrid.training.trainer import Job
    from allogrid.training.trainer import run as train_run
    from allogrid.writable import check_outputs

    params = params_mod.load(args.params)
    out = Path(args.out) if args.out else Path("results/models") / f"{args.net}_{args.frame}"
    # the model folder takes checkpoints from the first epoch on and model.pt at the end
    check_outputs(folders=[out])
    sequences = Path(args.sequences) if args.sequences else Path(args.data) / args.frame
    train_run(Job(net=args.net, frame=args.frame, params=params, sequences_dir=sequences, out_dir=out,
                  device=args.device))
    return 0
