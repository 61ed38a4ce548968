"""How far a trained network has moved from its residual base on the windows it trained on,
against the held-out test windows: is it failing to fit, or fitting what does not carry over?

For each model, the MSE of the G and B channels relative to its base's, where the base is
what the residual head adds its change to (the filter's extrapolation with the model's own
``base_spread_px``, or persistence for ``residual_base: fed`` and for a network without a
residual head):

- on the training windows the trainer used (``allogrid.training.trainer.split_rows`` with
  the ``train`` keys of the run that wrote the model, from the ``train.json`` beside it, else
  the params file's), over every cell, since training windows carry no common-region mask;
- on the validation windows, likewise;
- on the test windows, inside the common region, with a 95 % paired bootstrap interval.

A ratio well below 1 on the training windows and near 1 on the test windows is a network
that memorises its few training windows; near 1 on both, one that has not learnt yet.
"""

from __future__ import annotations

from pathlib import Path

from allogrid.analysis.run_files import (
    SequencesFolder,
    baseline,
    paired_ratio_ci,
    predictor_terms,
    trained,
)


def training_split(model_path: Path, n: int, params_train: dict):
    """The rows of the training and validation windows the model's run used."""
    from allogrid.jsonfile import read_json
    from allogrid.training.trainer import split_rows

    record = model_path.with_name("train.json")
    keys = (read_json(record, "the record of `allogrid train`")["config"]["train"] if record.is_file()
            else params_train)
    return split_rows(n, keys["val_fraction"], keys["max_train_sequences"])


def base_of(predictor, folder: SequencesFolder):
    """The training-free prediction the model's residual head starts from."""
    config = predictor.net_config
    if config.get("residual") and config.get("residual_base") == "extrapolation":
        return baseline("extrapolation_spread", folder, {"spread_px": config.get("base_spread_px", 0.0)})
    return baseline("persistence", folder)


def fit_row(label: str, net: str, model_path: Path, folder: SequencesFolder, params_train: dict) -> str:
    predictor = trained(net, folder, model_path=model_path)
    base, size = base_of(predictor, folder), predictor.input_size
    train_rows, val_rows = training_split(model_path, len(folder.windows("train", size)), params_train)
    ratios = []
    for rows in (train_rows, val_rows):
        ours, theirs = (predictor_terms(p, folder, "train", size, rows)["mse"] for p in (predictor, base))
        ratios.append((ours[0].sum() / ours[1].sum()) / (theirs[0].sum() / theirs[1].sum()) if len(rows) else float("nan"))
    rel, lo, hi = paired_ratio_ci(*predictor_terms(predictor, folder, "test", size)["mse"],
                                  *predictor_terms(base, folder, "test", size)["mse"])
    return (f"| {label} ({net}, {len(train_rows)} training windows) | {ratios[0]:.4f} | {ratios[1]:.4f} | "
            f"{rel:.4f} [{lo:.4f}, {hi:.4f}] |")


def train_fit(folder: SequencesFolder, models: list[tuple[str, str, Path]], params_train: dict) -> list[str]:
    """``models``: (label, network name, model.pt path) each."""
    lines = [f"{folder.frame}: MSE of G and B relative to the model's own residual base (< 1: better than the base)",
             "| model | training windows | validation windows | test windows [95% CI] |", "|---|---:|---:|---|"]
    return lines + [fit_row(label, net, path, folder, params_train) for label, net, path in models]
