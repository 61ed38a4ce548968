"""A run's sequences folder as the analyses read it, and the scoring they share.

The horizon (``frames_in``, ``frames_out``) and the input sizes come from the folder's
``meta.json`` (written by ``allogrid sequences``), not from the analysis' arguments, so an
analysis of a run with another horizon scores the frames that run predicts.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from allogrid.errors import AllogridError


@dataclass
class SequencesFolder:
    path: Path
    frame: str
    frames_in: int
    frames_out: int
    sizes: list[int]

    @classmethod
    def open(cls, sequences_dir: str | Path, frame: str) -> SequencesFolder:
        from allogrid.sequences.files import read_meta

        path = Path(sequences_dir) / frame
        meta = read_meta(path, frame)
        grids = meta.get("grids") if isinstance(meta.get("grids"), dict) else {}
        try:
            fin, fout = int(grids["frames_in"]), int(grids["frames_out"])
            sizes = sorted(int(s) for s in meta["sizes"])
        except (KeyError, TypeError, ValueError) as exc:
            raise AllogridError(f"{path / 'meta.json'}: needs `sizes` and the grids' frames_in and frames_out "
                                "(written by `allogrid sequences`)") from exc
        return cls(path, frame, fin, fout, sizes)

    def size(self, requested: int | None) -> int:
        """``requested``, which the folder must hold, or its largest size."""
        if requested is None:
            return self.sizes[-1]
        if requested not in self.sizes:
            raise AllogridError(f"{self.path} holds sizes {self.sizes}, not {requested}")
        return requested

    def windows(self, split: str, size: int) -> np.ndarray:
        from allogrid.npy import open_npy

        return open_npy(self.path / f"{split}_{size}.npy", f"uint8 (N, T, 3, {size}, {size}), written by `allogrid sequences`")

    def masks(self, split: str, size: int) -> np.ndarray:
        """The common region of the test windows; every cell of the training windows, which have none."""
        from allogrid.npy import open_npy

        if split == "test":
            return open_npy(self.path / f"test_mask_{size}.npy", "bool (N, T, size, size), written by `allogrid sequences`")
        shape = self.windows(split, size).shape
        return np.ones(shape[:2] + shape[3:], bool)

    def velocity(self, split: str, size: int) -> np.ndarray:
        from allogrid.sequences.files import load_last_input_velocity

        return load_last_input_velocity(self.path, split, size, self.frames_in, self.windows(split, size).shape,
                                        frame=self.frame)


def score_terms(predict, folder: SequencesFolder, split: str, size: int, needs_velocity: bool,
                rows: np.ndarray | None = None, metrics=("mse",)) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per-window numerators and denominators of the evaluation's ``metrics`` (MSE: G and B,
    in the common region of test windows, every cell of training windows) of
    ``predict(x, velocity)``; no LPIPS."""
    from allogrid.metrics.evaluate import evaluate_sequences

    frames, masks = folder.windows(split, size), folder.masks(split, size)
    velocity = folder.velocity(split, size) if needs_velocity else None
    if rows is not None:
        frames, masks = frames[rows], masks[rows]
        velocity = None if velocity is None else velocity[rows]
    terms = evaluate_sequences(predict, frames, masks, folder.frames_in, folder.frames_out, lpips_net=None,
                               batch_size=8, velocity=velocity)
    return {m: (terms.num[m].sum(1), terms.den[m].sum(1)) for m in metrics}


def predictor_terms(predictor, folder: SequencesFolder, split: str, size: int, rows=None, metrics=("mse",)):
    """:func:`score_terms` of an ``allogrid.models.predict.Predictor``."""
    def predict(x, velocity=None):
        return predictor.predict(x, velocity=velocity)

    return score_terms(predict, folder, split, size, predictor.needs_velocity, rows, metrics)


def paired_ratio_ci(num_a, den_a, num_b, den_b, samples: int = 1000, seed: int = 0) -> tuple[float, float, float]:
    """The ratio of pooled means (a / b) and its 95 % paired bootstrap interval over windows
    (the report's own, ``allogrid.metrics.bootstrap.paired_ratio``)."""
    from allogrid.metrics.bootstrap import paired_ratio

    return paired_ratio(np.asarray(num_a), np.asarray(den_a), np.asarray(num_b), np.asarray(den_b), samples, seed)


def baseline(name: str, folder: SequencesFolder, config: dict | None = None):
    from allogrid.models.predict import load_predictor

    return load_predictor(name, folder.frame, frames_in=folder.frames_in, frames_out=folder.frames_out, config=config)


def trained(net: str, folder: SequencesFolder, models_dir: str | Path | None = None, model_path: str | Path | None = None):
    from allogrid.models.predict import load_predictor

    return load_predictor(net, folder.frame, models_dir=models_dir or "results/models", model_path=model_path,
                          frames_in=folder.frames_in, frames_out=folder.frames_out)
