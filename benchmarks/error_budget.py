"""Where the test error of each predictor lies: per channel, against persistence, and what is left.

    python benchmarks/error_budget.py --data resources/sequences --models results/models --frame allo

Scores the trained networks in ``--models`` (``<net>_<frame>/model.pt``) and the four
baselines (the spread extrapolation's sigma from ``--params``, ``evaluate.extrapolation_spread_px``)
on the test windows of one frame kind, inside the common region, and prints:

- MSE of the dynamic (G) and static (B) channel (pooled over cell-frames), the evaluation's
  MSE relative to persistence's with a 95 % paired bootstrap interval over test windows
  (the ablation's scoring, ``benchmarks/ablate_models.py``), static IoU (B > 0.5), and the
  cell-frames a predictor calls static that are not, split by whether
  the last input already called them static;
- for the filter's extrapolation: the share of its G error where the target holds dynamic
  mass (> 0.1) and the prediction none, the share of the target's dynamic mass in cells
  unknown (R > 0.5) at the last input, and the share of the G error in the three worst windows;
- for persistence: the share of its B error where static evidence grows, and in cells
  unknown at the last input; and the B error of a per-cell trend of P(static) (each cell's
  slope over the last input frames, damped), which says whether the growth is a trend the
  inputs already show;
- for the sharp extrapolation and each network, against the spread extrapolation (the
  base of a hybrid head): MSE ratio with its interval, and how much it changes that
  base per channel.

Reads the sequences stage's ``test_<size>.npy``, ``test_mask_<size>.npy`` and
``test_velocity_<size>.npy``; asserts nothing.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ablate_models import paired_ratio_ci, score  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default="resources/sequences")
    ap.add_argument("--models", default="results/models")
    ap.add_argument("--frame", default="allo", choices=["allo", "ego"])
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--nets", nargs="+", default=["prednet", "predrnn", "lmc"])
    ap.add_argument("--params", default="params.yaml", help="for the spread baseline's sigma")
    args = ap.parse_args()

    from allogrid.models.baselines import baseline_config
    from allogrid.models.predict import load_predictor
    from allogrid.params import load
    from allogrid.sequences import load_last_input_velocity

    fin, fout = 10, 25
    folder = Path(args.data) / args.frame
    frames = np.load(folder / f"test_{args.size}.npy")
    mask = np.load(folder / f"test_mask_{args.size}.npy")[:, fin:fin + fout] > 0  # (N, Tout, H, W)
    velocity = load_last_input_velocity(folder, "test", args.size, fin, frames.shape, frame=args.frame)
    target = frames[:, fin:fin + fout].astype(np.float32) / 255
    last = frames[:, fin - 1].astype(np.float32) / 255
    cells = mask.sum(axis=(1, 2, 3)).astype(np.float64)  # per window

    def sq_err(pred, c):  # (N,) summed squared error of channel c inside the mask
        return (((pred[:, :, c] - target[:, :, c]) ** 2) * mask).sum(axis=(1, 2, 3))

    evaluate = load(args.params)["evaluate"]
    predictions, terms = {}, {}
    for name in ("persistence", "cv", "extrapolation", "extrapolation_spread", *args.nets):
        if name in args.nets:
            predictor = load_predictor(name, args.frame, models_dir=args.models)
        else:
            predictor = load_predictor(name, args.frame, frames_in=fin, frames_out=fout,
                                       config=baseline_config(name, evaluate))
        v = velocity if predictor.needs_velocity else None
        predictions[name] = predictor.predict(frames[:, :fin], velocity=v).numpy()
        terms[name] = score(predictor, folder, args.size, fin, fout)

    pers = predictions["persistence"]
    truth_static = (target[:, :, 2] > 0.5) & mask
    was_static = np.broadcast_to(last[:, None, 2] > 0.5, truth_static.shape)
    print(f"{args.frame}: {len(frames)} test windows of {folder}, MSE inside the common region")
    print("| predictor | MSE G | MSE B | (G+B) / persistence [95% CI] | static IoU | false static (last static / not) |")
    print("|---|---:|---:|---|---:|---|")
    for name, pred in predictions.items():
        g, b = sq_err(pred, 1), sq_err(pred, 2)
        rel, lo, hi = paired_ratio_ci(*terms[name]["mse"], *terms["persistence"]["mse"])
        static = (pred[:, :, 2] > 0.5) & mask
        iou = (static & truth_static).sum() / max((static | truth_static).sum(), 1)
        false = static & ~truth_static
        print(f"| {name} | {g.sum() / cells.sum():.5f} | {b.sum() / cells.sum():.5f} | {rel:.3f} [{lo:.3f}, {hi:.3f}] "
              f"| {iou:.3f} | {(false & was_static).sum()} / {(false & ~was_static).sum()} |")

    # what a network adds to the base its residual head starts from (the spread extrapolation
    # on the default's allo grid): its MSE relative to the base's, and how much it changes it
    base = predictions["extrapolation_spread"]
    print("against the spread extrapolation, on the same windows: MSE ratio [95% CI]; mean |prediction - it| "
          f"per channel (R, G, B) over every cell; mean |target - it| of G {np.abs(target[:, :, 1] - base[:, :, 1]).mean():.2e}")
    for name in ("extrapolation", *args.nets):
        rel, lo, hi = paired_ratio_ci(*terms[name]["mse"], *terms["extrapolation_spread"]["mse"])
        change = [np.abs(predictions[name][:, :, c] - base[:, :, c]).mean() for c in range(3)]
        print(f"  {name}: {rel:.5f} [{lo:.5f}, {hi:.5f}]; |change| R {change[0]:.2e}, G {change[1]:.2e} "
              f"(at most {np.abs(predictions[name][:, :, 1] - base[:, :, 1]).max():.3f}), B {change[2]:.2e}")

    ex = predictions["extrapolation"][:, :, 1]
    err = ((ex - target[:, :, 1]) ** 2) * mask
    missed = (target[:, :, 1] > 0.1) & (ex < 0.1)
    unknown = np.broadcast_to(last[:, None, 0] > 0.5, mask.shape)
    mass = target[:, :, 1] * mask
    worst = np.sort(err.sum(axis=(1, 2, 3)))[::-1][:3].sum()
    print(f"extrapolation: {err[missed].sum() / err.sum():.0%} of its G error where the target has dynamic mass "
          f"and it has none; {mass[unknown].sum() / mass.sum():.0%} of the target's dynamic mass in cells unknown at "
          f"the last input; {worst / err.sum():.0%} of its G error in the 3 worst windows")
    b_err = ((pers[:, :, 2] - target[:, :, 2]) ** 2) * mask
    grows = target[:, :, 2] > pers[:, :, 2]
    print(f"persistence: {b_err[grows].sum() / b_err.sum():.0%} of its B error where static evidence grows; "
          f"{b_err[unknown].sum() / b_err.sum():.0%} in cells unknown at the last input "
          f"({(mask & unknown).sum() / mask.sum():.0%} of the scored cell-frames)")
    # is the growth a trend each cell already shows? Extrapolate every cell's P(static) along
    # its own slope over the last `lag` input frames, damped by `damp` a step (the sum of
    # damp^j for j = 1..k at output step k), clipped to [0, 1]
    k = np.arange(1, fout + 1, dtype=np.float32)[None, :, None, None]
    b_in = frames[:, :fin, 2].astype(np.float32) / 255
    trends = []
    for lag in (1, 3, 9):
        slope = (b_in[:, -1:] - b_in[:, -1 - lag:-lag]) / lag
        for damp in (0.6, 0.8):
            steps = (damp * (1 - damp ** k)) / (1 - damp)
            trend = np.clip(b_in[:, -1:] + slope * steps, 0, 1)
            trends.append(f"lag {lag}, damp {damp}: {((((trend - target[:, :, 2]) ** 2) * mask).sum() / mask.sum()):.5f}")
    print(f"per-cell trend of P(static), MSE B against persistence's {b_err.sum() / mask.sum():.5f}: " + "; ".join(trends))


if __name__ == "__main__":
    main()
