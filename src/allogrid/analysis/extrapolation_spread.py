"""How much of the filter extrapolation's error a spread that grows with the horizon removes.

The extrapolation (and the networks' residual base ``extrapolation``) moves the dynamic
channel of the last input frame along each cell's mean velocity, sharp; the filter's
particles in a cell disagree on the velocity, and the grid files keep only the mean. This
scores the extrapolation with its moved G blurred by a Gaussian of sigma ``s`` x k pixels at
step k (``allogrid.models.baselines.filter_extrapolation``'s ``spread_px``, the networks'
``base_spread_px``) and scaled by ``decay`` ** k, for each (s, decay), on the training windows
(every cell: where the choice is made) and the test windows (the common region), as MSE
relative to persistence's with a 95 % paired bootstrap interval.
"""

from __future__ import annotations

from allogrid.analysis.run_files import SequencesFolder, paired_ratio_ci, score_terms

DYNAMIC = 1  # G


def spread_extrapolation(spread_px: float, decay: float, frames_out: int):
    """The extrapolation with its moved mass spread and scaled by ``decay`` ** k at step k."""
    import torch

    from allogrid.models.baselines import filter_extrapolation

    scale = decay ** torch.arange(1, frames_out + 1, dtype=torch.float32)

    def predict(x, velocity=None):
        out = filter_extrapolation(x[:, -1], velocity, frames_out, spread_px=spread_px)
        out[:, :, DYNAMIC] = (out[:, :, DYNAMIC] * scale[None, :, None, None].to(out.dtype)).clamp(0, 1)
        return out
    return predict


def sweep(folder: SequencesFolder, size: int, spreads, decays) -> dict[str, dict[tuple[float, float], tuple]]:
    """(MSE / persistence's, lo, hi) of every (spread, decay) on the training and test windows."""
    fout = folder.frames_out

    def persistence(x, velocity=None):
        return x[:, -1:].expand(-1, fout, -1, -1, -1).clone()

    results: dict[str, dict] = {}
    for split in ("train", "test"):
        reference = score_terms(persistence, folder, split, size, False)["mse"]
        results[split] = {(s, d): paired_ratio_ci(*score_terms(spread_extrapolation(s, d, fout), folder, split, size,
                                                               True)["mse"], *reference)
                          for s in spreads for d in decays}
    return results


def report(folder: SequencesFolder, size: int, results: dict) -> list[str]:
    lines = []
    for split, rows in results.items():
        lines.append(f"{split}: {len(folder.windows(split, size))} windows ({folder.frame}, {size} px)")
        lines += [f"  spread {s:.2f} px a step, decay {d:.2f}: MSE / persistence's {r[0]:.4f} [{r[1]:.3f}, {r[2]:.3f}]"
                  for (s, d), r in rows.items()]
    best = min(results["train"], key=lambda key: results["train"][key][0])
    chosen, plain = results["test"][best], results["test"].get((0.0, 1.0))
    lines.append(f"chosen on the training windows: spread {best[0]:.2f} px a step, decay {best[1]:.2f}; on the test "
                 f"windows {chosen[0]:.4f} [{chosen[1]:.3f}, {chosen[2]:.3f}]"
                 + (f" against the sharp extrapolation's {plain[0]:.4f} [{plain[1]:.3f}, {plain[2]:.3f}]" if plain else ""))
    return lines
