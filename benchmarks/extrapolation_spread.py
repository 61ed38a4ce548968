"""How much of the filter extrapolation's error a spread that grows with the horizon removes.

    python benchmarks/extrapolation_spread.py --data resources/sequences --frame allo

The extrapolation baseline (and the networks' residual base ``extrapolation``) moves the
dynamic channel (G) of the last input frame along each cell's mean velocity, sharp: the
filter's particles in a cell disagree on the velocity, and what they predict spreads with
the horizon, but the grid files keep only the mean. This scores the extrapolation with its
moved G blurred by a Gaussian of sigma = ``s`` x k pixels at step k (mass kept;
``allogrid.models.baselines.spread``, the networks' ``base_spread_px``) and scaled by
``decay`` ** k, for each (s, decay), on the training windows (every cell, where the
choice is made) and the test windows (the common region, as ``allogrid evaluate``): MSE (G
and B) relative to persistence's with a 95 % paired bootstrap interval over windows
(``benchmarks/ablate_models.py``'s). It shows whether a correction that a convolution can
represent is left on the table by the networks, which start from the unblurred base.
Asserts nothing.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ablate_models import paired_ratio_ci  # noqa: E402

from allogrid.metrics.evaluate import evaluate_sequences  # noqa: E402
from allogrid.models.baselines import filter_extrapolation  # noqa: E402
from allogrid.sequence_files import load_last_input_velocity  # noqa: E402

DYNAMIC = 1  # G


def spread_extrapolation(spread_px: float, decay: float, frames_out: int):
    """The extrapolation with its moved mass spread (``filter_extrapolation``'s ``spread_px``,
    the networks' ``base_spread_px``) and scaled by ``decay`` ** k at step k."""
    scale = decay ** torch.arange(1, frames_out + 1, dtype=torch.float32)

    def predict(x, velocity=None):
        out = filter_extrapolation(x[:, -1], velocity, frames_out, spread_px=spread_px)
        out[:, :, DYNAMIC] = (out[:, :, DYNAMIC] * scale[None, :, None, None].to(out.dtype)).clamp(0, 1)
        return out
    return predict


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default="resources/sequences")
    ap.add_argument("--frame", default="allo", choices=["allo", "ego"])
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--frames-in", type=int, default=10)
    ap.add_argument("--frames-out", type=int, default=25)
    ap.add_argument("--spreads", type=float, nargs="+", default=[0.0, 0.04, 0.06, 0.08],
                    help="sigma per predicted step, pixels")
    ap.add_argument("--decays", type=float, nargs="+", default=[1.0, 0.99])
    args = ap.parse_args()
    d, fin, fout = Path(args.data) / args.frame, args.frames_in, args.frames_out

    def persistence(x, velocity=None):
        return x[:, -1:].expand(-1, fout, -1, -1, -1).clone()

    results: dict[str, dict] = {}
    for split in ("train", "test"):
        frames = np.load(d / f"{split}_{args.size}.npy", mmap_mode="r")
        masks = (np.load(d / f"test_mask_{args.size}.npy", mmap_mode="r") if split == "test"
                 else np.ones(frames.shape[:2] + frames.shape[3:], bool))
        velocity = load_last_input_velocity(d, split, args.size, fin, frames.shape, frame=args.frame)

        def terms(fn, frames=frames, masks=masks, velocity=velocity):
            t = evaluate_sequences(fn, frames, masks, fin, fout, lpips_net=None, batch_size=8, velocity=velocity)
            return t.num["mse"].sum(1), t.den["mse"].sum(1)

        reference = terms(persistence)
        print(f"{split}: {len(frames)} windows ({args.frame}, {args.size} px)", flush=True)
        results[split] = {}
        for s in args.spreads:
            for decay in args.decays:
                r = paired_ratio_ci(*terms(spread_extrapolation(s, decay, fout)), *reference)
                results[split][(s, decay)] = r
                print(f"  spread {s:.2f} px a step, decay {decay:.2f}: MSE / persistence's {r[0]:.4f} "
                      f"[{r[1]:.3f}, {r[2]:.3f}]", flush=True)
    best = min(results["train"], key=lambda key: results["train"][key][0])
    plain, chosen = results["test"][(0.0, 1.0)] if (0.0, 1.0) in results["test"] else None, results["test"][best]
    print(f"chosen on the training windows: spread {best[0]:.2f} px a step, decay {best[1]:.2f}; on the test windows "
          f"{chosen[0]:.4f} [{chosen[1]:.3f}, {chosen[2]:.3f}]"
          + (f" against the sharp extrapolation's {plain[0]:.4f} [{plain[1]:.3f}, {plain[2]:.3f}]" if plain else ""))


if __name__ == "__main__":
    main()
