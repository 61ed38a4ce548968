"""Where the test error of each predictor lies: per channel, against persistence, and what is left.

Scores the trained networks and the four baselines (the spread extrapolation's sigma from
``evaluate.extrapolation_spread_px``) on the test windows of one frame kind, inside the common
region:

- MSE of the dynamic (G) and static (B) channel, the evaluation's MSE relative to
  persistence's with a 95 % paired bootstrap interval, static IoU (B > 0.5), and the
  cell-frames a predictor calls static that are not, split by whether the last input
  already called them static;
- for the sharp extrapolation and each network, against the spread extrapolation (the
  default allo networks' base): MSE ratio with its interval, and how much it changes that
  base per channel;
- for the filter's extrapolation: the share of its G error where the target holds dynamic
  mass (> 0.1) and the prediction none, the share of the target's dynamic mass in cells
  unknown (R > 0.5) at the last input, and the share of the G error in the three worst windows;
- for persistence: the share of its B error where static evidence grows, and in cells
  unknown at the last input; and the B error of a per-cell trend of P(static) (each cell's
  slope over the last input frames, damped), which says whether the growth is a trend the
  inputs already show.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from allogrid.analysis.run_files import (
    SequencesFolder,
    baseline,
    paired_ratio_ci,
    predictor_terms,
    trained,
)

BASELINES = ("persistence", "cv", "extrapolation", "extrapolation_spread")


@dataclass
class TestSet:
    """The test windows of one size as float arrays: targets, last input, common region."""

    frames: np.ndarray   # (N, T, 3, S, S) uint8
    target: np.ndarray   # (N, Tout, 3, S, S) float32 in [0, 1]
    last: np.ndarray     # (N, 3, S, S)
    mask: np.ndarray     # (N, Tout, S, S) bool

    @classmethod
    def of(cls, folder: SequencesFolder, size: int) -> TestSet:
        fin, fout = folder.frames_in, folder.frames_out
        frames = np.asarray(folder.windows("test", size))
        mask = np.asarray(folder.masks("test", size))[:, fin:fin + fout] > 0
        return cls(frames, frames[:, fin:fin + fout].astype(np.float32) / 255,
                   frames[:, fin - 1].astype(np.float32) / 255, mask)

    def sq_err(self, pred: np.ndarray, channel: int) -> np.ndarray:
        """(N,) summed squared error of ``channel`` inside the common region."""
        return (((pred[:, :, channel] - self.target[:, :, channel]) ** 2) * self.mask).sum(axis=(1, 2, 3))


def predictions(folder: SequencesFolder, size: int, nets, models_dir, evaluate: dict):
    """Every predictor's test predictions (N, Tout, 3, S, S) and its MSE terms."""
    from allogrid.models.baselines import baseline_config

    test = TestSet.of(folder, size)
    preds, terms = {}, {}
    velocity = folder.velocity("test", size)
    for name in (*BASELINES, *nets):
        predictor = (trained(name, folder, models_dir) if name in nets
                     else baseline(name, folder, baseline_config(name, evaluate)))
        v = velocity if predictor.needs_velocity else None
        preds[name] = predictor.predict(test.frames[:, :folder.frames_in], velocity=v).numpy()
        terms[name] = predictor_terms(predictor, folder, "test", size)["mse"]
    return test, preds, terms


def channel_table(test: TestSet, preds: dict, terms: dict) -> list[str]:
    cells = test.mask.sum()
    truth_static = (test.target[:, :, 2] > 0.5) & test.mask
    was_static = np.broadcast_to(test.last[:, None, 2] > 0.5, truth_static.shape)
    lines = ["| predictor | MSE G | MSE B | (G+B) / persistence [95% CI] | static IoU | false static (last static / not) |",
             "|---|---:|---:|---|---:|---|"]
    for name, pred in preds.items():
        rel, lo, hi = paired_ratio_ci(*terms[name], *terms["persistence"])
        static = (pred[:, :, 2] > 0.5) & test.mask
        iou = (static & truth_static).sum() / max((static | truth_static).sum(), 1)
        false = static & ~truth_static
        lines.append(f"| {name} | {test.sq_err(pred, 1).sum() / cells:.5f} | {test.sq_err(pred, 2).sum() / cells:.5f} "
                     f"| {rel:.3f} [{lo:.3f}, {hi:.3f}] | {iou:.3f} | {(false & was_static).sum()} / "
                     f"{(false & ~was_static).sum()} |")
    return lines


def against_base(test: TestSet, preds: dict, terms: dict, nets) -> list[str]:
    """What the sharp extrapolation and each network add to the spread extrapolation."""
    base = preds["extrapolation_spread"]
    lines = ["against the spread extrapolation, on the same windows: MSE ratio [95% CI]; mean |prediction - it| per "
             f"channel (R, G, B); mean |target - it| of G {np.abs(test.target[:, :, 1] - base[:, :, 1]).mean():.2e}"]
    for name in ("extrapolation", *nets):
        rel, lo, hi = paired_ratio_ci(*terms[name], *terms["extrapolation_spread"])
        change = [np.abs(preds[name][:, :, c] - base[:, :, c]).mean() for c in range(3)]
        lines.append(f"  {name}: {rel:.5f} [{lo:.5f}, {hi:.5f}]; |change| R {change[0]:.2e}, G {change[1]:.2e} "
                     f"(at most {np.abs(preds[name][:, :, 1] - base[:, :, 1]).max():.3f}), B {change[2]:.2e}")
    return lines


def what_is_left(test: TestSet, preds: dict, frames_in: int) -> list[str]:
    """The extrapolation's G error and persistence's B error: where they lie."""
    ex, pers = preds["extrapolation"][:, :, 1], preds["persistence"]
    err = ((ex - test.target[:, :, 1]) ** 2) * test.mask
    missed = (test.target[:, :, 1] > 0.1) & (ex < 0.1)
    unknown = np.broadcast_to(test.last[:, None, 0] > 0.5, test.mask.shape)
    mass = test.target[:, :, 1] * test.mask
    worst = np.sort(err.sum(axis=(1, 2, 3)))[::-1][:3].sum()
    b_err = ((pers[:, :, 2] - test.target[:, :, 2]) ** 2) * test.mask
    grows = test.target[:, :, 2] > pers[:, :, 2]
    share = lambda part, whole: part / whole if whole else float("nan")  # noqa: E731
    return [f"extrapolation: {share(err[missed].sum(), err.sum()):.0%} of its G error where the target has dynamic "
            f"mass and it has none; {share(mass[unknown].sum(), mass.sum()):.0%} of the target's dynamic mass in cells "
            f"unknown at the last input; {share(worst, err.sum()):.0%} of its G error in the 3 worst windows",
            f"persistence: {share(b_err[grows].sum(), b_err.sum()):.0%} of its B error where static evidence grows; "
            f"{share(b_err[unknown].sum(), b_err.sum()):.0%} in cells unknown at the last input "
            f"({(test.mask & unknown).sum() / test.mask.sum():.0%} of the scored cell-frames)",
            static_trends(test, b_err, frames_in)]


def static_trends(test: TestSet, b_err: np.ndarray, frames_in: int) -> str:
    """Is the growth of static evidence a trend each cell already shows? Every cell's P(static)
    extrapolated along its own slope over the last ``lag`` input frames, damped by ``damp`` a
    step (the sum of damp^j for j = 1..k at output step k), clipped to [0, 1]."""
    fout = test.target.shape[1]
    k = np.arange(1, fout + 1, dtype=np.float32)[None, :, None, None]
    b_in = test.frames[:, :frames_in, 2].astype(np.float32) / 255
    trends = []
    for lag in (lag for lag in (1, 3, 9) if lag < frames_in):
        slope = (b_in[:, -1:] - b_in[:, -1 - lag:-lag]) / lag
        for damp in (0.6, 0.8):
            steps = (damp * (1 - damp ** k)) / (1 - damp)
            trend = np.clip(b_in[:, -1:] + slope * steps, 0, 1)
            trends.append(f"lag {lag}, damp {damp}: "
                          f"{((((trend - test.target[:, :, 2]) ** 2) * test.mask).sum() / test.mask.sum()):.5f}")
    return (f"per-cell trend of P(static), MSE B against persistence's {b_err.sum() / test.mask.sum():.5f}: "
            + "; ".join(trends))


def error_budget(folder: SequencesFolder, size: int, nets, models_dir, evaluate: dict) -> list[str]:
    test, preds, terms = predictions(folder, size, nets, models_dir, evaluate)
    return ([f"{folder.frame}: {len(test.frames)} test windows of {folder.path}, MSE inside the common region"]
            + channel_table(test, preds, terms) + against_base(test, preds, terms, nets)
            + what_is_left(test, preds, folder.frames_in))
