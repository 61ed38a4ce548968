"""Where the test error of each predictor lies, per channel, against persistence and against the spread extrapolation.

Reads a finished run's test windows of one frame kind (horizon and sizes from the sequences
folder's meta.json) and its trained networks, and prints the tables of
allogrid.analysis.error_budget. Writes nothing.
"""

from __future__ import annotations

from pathlib import Path


def add_arguments(parser) -> None:
    parser.add_argument("--sequences", type=Path, default=Path("resources/sequences"), help="the sequences stage's folder")
    parser.add_argument("--models", type=Path, default=Path("results/models"), help="<net>_<frame>/model.pt of each network")
    parser.add_argument("--frame", default="allo", choices=["allo", "ego"], help="the frame kind to analyse")
    parser.add_argument("--size", type=int, help="input size to score at (default: the folder's largest)")
    parser.add_argument("--nets", nargs="*", help="networks to score (default: train.nets)")


def run(args) -> int:
    from allogrid.analysis.error_budget import error_budget
    from allogrid.analysis.run_files import SequencesFolder
    from allogrid.params import load

    params = load(args.params)
    folder = SequencesFolder.open(args.sequences, args.frame)
    nets = params["train"]["nets"] if args.nets is None else args.nets
    print("\n".join(error_budget(folder, folder.size(args.size), nets, args.models, params["evaluate"])))
    return 0
