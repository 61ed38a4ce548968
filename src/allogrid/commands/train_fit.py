"""How far each trained network moved from its residual base on its training windows, against the test windows.

Reads a finished run's sequences (horizon and sizes from meta.json) and models, and prints the
MSE of each model relative to its own base on the training, validation and test windows
(allogrid.analysis.train_fit).
"""

from __future__ import annotations

from pathlib import Path


def add_arguments(parser) -> None:
    parser.add_argument("--sequences", type=Path, default=Path("resources/sequences"), help="the sequences stage's folder")
    parser.add_argument("--models", type=Path, default=Path("results/models"), help="<net>_<frame>/model.pt of each network")
    parser.add_argument("--frame", default="allo", choices=["allo", "ego"], help="the frame kind to analyse")
    parser.add_argument("--model", action="append", metavar="LABEL=PATH",
                        help="a model.pt to score (default: every network of train.nets in --models)")


def models_to_score(args, nets: list[str]) -> list[tuple[str, str, Path]]:
    from allogrid import torch_files

    if not args.model:
        return [(net, net, args.models / f"{net}_{args.frame}" / "model.pt") for net in nets]
    out = []
    for item in args.model:
        label, _, path = item.partition("=")
        # the network's name first: load_predictor checks the file against it
        out.append((label, torch_files.load_dict(Path(path), "a model.pt of `allogrid train`").get("net"), Path(path)))
    return out


def run(args) -> int:
    from allogrid.analysis.run_files import SequencesFolder
    from allogrid.analysis.train_fit import train_fit
    from allogrid.params import load

    params = load(args.params)
    folder = SequencesFolder.open(args.sequences, args.frame)
    print("\n".join(train_fit(folder, models_to_score(args, params["train"]["nets"]), params["train"])))
    return 0
