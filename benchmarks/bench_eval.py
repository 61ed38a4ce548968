"""Frames per second of the whole evaluation (MSE + SSIM + LPIPS + occupancy measures).

    python benchmarks/bench_eval.py [--repeats 3] [--sizes 64 192]

Scores persistence (so the model costs nothing and the metrics are what is timed) on
synthetic grid-like sequences of 35 frames, on the CPU and, when there is one, on CUDA.
LPIPS uses resources/lpips/alex_lpips_v0.1.pt when present (random weights otherwise:
the same cost). Prints the median of the repeats; nothing is asserted.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from allogrid.metrics.evaluate import evaluate_sequences
from allogrid.metrics.lpips import LPIPS, load_lpips

FRAMES_IN, FRAMES_OUT = 10, 25
WEIGHTS = Path(__file__).resolve().parents[1] / "resources" / "lpips" / "alex_lpips_v0.1.pt"


def sequences(n: int, size: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    t = FRAMES_IN + FRAMES_OUT
    frames = (rng.random((n, t, 3, size, size)) > 0.8).astype(np.uint8) * rng.integers(0, 256, (n, t, 3, size, size), dtype=np.uint8)
    mask = np.ones((n, t, size, size), bool)
    mask[..., : size // 5, :] = False
    return frames * mask[:, :, None], mask


def persistence(x: torch.Tensor) -> torch.Tensor:
    return x[:, -1:].expand(-1, FRAMES_OUT, -1, -1, -1)


def bench(device: str, size: int, n: int, batch: int, repeats: int) -> float:
    net = load_lpips(WEIGHTS, device) if WEIGHTS.is_file() else LPIPS().to(device)
    frames, mask = sequences(n, size)
    evaluate_sequences(persistence, frames[:batch], mask[:batch], FRAMES_IN, FRAMES_OUT, lpips_net=net,
                       batch_size=batch, device=device)  # warm-up (cuDNN autotune, allocations)
    times = []
    for _ in range(repeats):
        if device == "cuda":
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        evaluate_sequences(persistence, frames, mask, FRAMES_IN, FRAMES_OUT, lpips_net=net,
                           batch_size=batch, device=device)
        if device == "cuda":
            torch.cuda.synchronize()
        times.append(time.perf_counter() - t0)
    return n * FRAMES_OUT / statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sizes", type=int, nargs="+", default=[64, 192])
    ap.add_argument("--batch", type=int, default=8)
    args = ap.parse_args()
    os.environ.setdefault("ALLOGRID_NO_PROGRESS", "1")
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads" + (f", {torch.cuda.get_device_name()}" if "cuda" in devices else ""))
    print(f"# LPIPS weights: {'converted' if WEIGHTS.is_file() else 'random (same cost)'}; "
          f"median of {args.repeats}; batch {args.batch} sequences x {FRAMES_OUT} frames")
    print("device  size  sequences  frames/s")
    for device in devices:
        for size in args.sizes:
            n = max(args.batch, (16 if device == "cuda" else 2) * 4096 // size)
            n = min(n, 512 if device == "cuda" else 64)
            fps = bench(device, size, n, args.batch, args.repeats)
            print(f"{device:6s}  {size:4d}  {n:9d}  {fps:8.1f}")


if __name__ == "__main__":
    main()
