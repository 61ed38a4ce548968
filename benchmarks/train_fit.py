"""How far a trained network has moved from its residual base on the windows it trained on,
against the held-out test windows: is it failing to fit, or fitting what does not carry over?

    python benchmarks/train_fit.py --data resources/sequences --frame allo \\
        --model predrnn=results/models/predrnn_allo/model.pt --model e30=/tmp/abl/e30/predrnn_allo/model.pt

For each model (``label=path``; the network's name is read from the file), the MSE of the G
and B channels relative to its base's, where the base is what the residual head adds its change
to (the filter's extrapolation, with the model's own ``base_spread_px``, or persistence for
``residual_base: fed``):

- on the training windows the trainer used (``allogrid.training.trainer.split_rows`` with the
  ``train`` keys of the run that wrote the model, read from the ``train.json`` beside it, or
  ``--params``' where there is none: validation windows excluded), over every cell, since
  training windows carry no common-region mask;
- on the validation windows, likewise;
- on the test windows, inside the common region, with a 95 % paired bootstrap interval
  over test windows (``ablate_models.score``).

A ratio well below 1 on the training windows and near 1 on the test windows is a network
that memorises its few training windows; near 1 on both, one that has not learnt yet.
Prints; asserts nothing.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ablate_models import paired_ratio_ci, score  # noqa: E402


def squared_error(predict, frames: np.ndarray, velocity: np.ndarray | None, fin: int, fout: int,
                  batch: int = 8) -> float:
    """Mean squared error of G and B over every cell of the output frames."""
    import torch

    total, count = 0.0, 0
    for start in range(0, len(frames), batch):
        x = torch.from_numpy(np.array(frames[start:start + batch], dtype=np.float32)) / 255
        v = None if velocity is None else torch.from_numpy(np.array(velocity[start:start + batch]))
        pred = predict(x[:, :fin], v).clamp(0, 1)
        err = (pred - x[:, fin:fin + fout])[:, :, 1:] ** 2
        total += float(err.sum())
        count += err.numel()
    return total / count


def training_split(model_path: Path, n: int, params_train: dict):
    """The rows of the training and validation windows the model's run used: its own ``train``
    keys, from the ``train.json`` that ``allogrid train`` writes beside ``model.pt`` (an
    ablation variant's differ from params.yaml's), else ``params_train``."""
    from allogrid.jsonfile import read_json
    from allogrid.training.trainer import split_rows

    record = model_path.with_name("train.json")
    keys = (read_json(record, "the record of `allogrid train`")["config"]["train"] if record.is_file()
            else params_train)
    return split_rows(n, keys["val_fraction"], keys["max_train_sequences"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default="resources/sequences")
    ap.add_argument("--frame", default="allo", choices=["allo", "ego"])
    ap.add_argument("--params", default="params.yaml",
                    help="the run's params (its sequence keys; its train split for a model without train.json)")
    ap.add_argument("--model", action="append", required=True, metavar="LABEL=PATH", help="a model.pt to score")
    args = ap.parse_args()

    import torch

    from allogrid.models.predict import load_predictor
    from allogrid.npy import open_npy
    from allogrid.params import load
    from allogrid.sequence_files import load_last_input_velocity

    params = load(args.params)
    fin, fout = params["sequence"]["frames_in"], params["sequence"]["frames_out"]
    folder = Path(args.data) / args.frame
    print(f"{args.frame}: MSE of G and B relative to the model's own residual base (< 1: better than the base)")
    print("| model | training windows | validation windows | test windows [95% CI] |")
    print("|---|---:|---:|---|")
    for item in args.model:
        label, _, path = item.partition("=")
        # (the network's name first: load_predictor checks the file against it)
        net = torch.load(path, map_location="cpu", weights_only=False)["net"]
        predictor = load_predictor(net, args.frame, model_path=path, frames_in=fin, frames_out=fout)
        config, size = predictor.net_config, predictor.input_size
        base_name = "extrapolation_spread" if config.get("residual_base") == "extrapolation" else "persistence"
        base_config = {"spread_px": config.get("base_spread_px", 0.0)} if base_name != "persistence" else None
        base = load_predictor(base_name, args.frame, frames_in=fin, frames_out=fout, config=base_config)
        windows = open_npy(folder / f"train_{size}.npy", "the sequences stage's training windows")
        velocity = (load_last_input_velocity(folder, "train", size, fin, windows.shape, frame=args.frame)
                    if predictor.needs_velocity or base.needs_velocity else None)
        train_rows, val_rows = training_split(Path(path), len(windows), params["train"])
        ratios = []
        for rows in (train_rows, val_rows):
            frames = windows[rows]
            v = None if velocity is None else velocity[rows]
            errs = [squared_error(lambda x, vb, p=p: p.predict(x, velocity=vb if p.needs_velocity else None),
                                  frames, v, fin, fout) for p in (predictor, base)]
            ratios.append(errs[0] / errs[1])
        held = score(predictor, folder, size, fin, fout)["mse"]
        held_base = score(base, folder, size, fin, fout)["mse"]
        rel, lo, hi = paired_ratio_ci(*held, *held_base)
        print(f"| {label} ({net}, {len(train_rows)} training windows) | {ratios[0]:.4f} | {ratios[1]:.4f} | "
              f"{rel:.4f} [{lo:.4f}, {hi:.4f}] |")


if __name__ == "__main__":
    main()
