"""What a step's motion noise costs: torch's generator against counter-based normals
computed inside a compiled loop, as a fused prediction would compute them.

The grid filter draws 4 standard normals a particle a step (1e6 particles at 0.1 m) with
torch's CPU generator (one core, on a thread of its own ahead of the step). A counter-based
generator (a hash of key and particle index: any thread count gives the same numbers) would
let the prediction kernel make each particle's noise where it uses it, with no 16 MB array
written and read. Whether that is a lever depends on what a normal costs in numba's scalar
code, timed here on the same (N, 4) output:

- ``torch.randn``: the filter's draw today (torch's generator, vectorised transform);
- ``hash only``: the splitmix64 finaliser of (key, counter), two 32-bit uniforms a hash:
  the floor of any counter-based scheme;
- ``Box-Muller float32`` / ``float64``: two normals a hash, from a log, a square root, a
  cosine and a sine;
- ``inverse CDF (Acklam)``: one normal a uniform, a rational approximation of the normal
  quantile (relative error about 1e-9; a log and a square root only in its tails, 2.425 %
  of the draws on each side).

    python benchmarks/bench_normal_draws.py                 # 1e6 particles, 2 threads
    python benchmarks/bench_normal_draws.py --threads 1 --particles 200000

Prints each one's median over ``--repeats`` calls after a warm-up (compilation apart), and
the output's mean and standard deviation as a check that it is a standard normal.
"""

from __future__ import annotations

import argparse
import math
import platform

import numba
import numpy as np
import torch
from bench_grid_kernels import median_ms  # the same timing: a warm-up call, then the median

U64 = np.uint64
GOLDEN = U64(0x9E3779B97F4A7C15)  # the counter's stride (splitmix64)
MIX1, MIX2 = U64(0xBF58476D1CE4E5B9), U64(0x94D049BB133111EB)
LOW32 = U64(0xFFFFFFFF)
S27, S30, S31, S32 = U64(27), U64(30), U64(31), U64(32)
TWO_PI32 = np.float32(2.0 * math.pi)
INV_2_32_32 = np.float32(2.0**-32)

# Acklam's rational approximation of the standard normal quantile (central region |p - 1/2|
# <= 0.47575, tails beyond)
CENTRAL_NUM = np.array([-3.969683028665376e01, 2.209460984245205e02, -2.759285104469687e02,
                        1.383577518672690e02, -3.066479806614716e01, 2.506628277459239e00])
CENTRAL_DEN = np.array([-5.447609879822406e01, 1.615858368580409e02, -1.556989798598866e02,
                        6.680131188771972e01, -1.328068155288572e01])
TAIL_NUM = np.array([-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e00,
                     -2.549732539343734e00, 4.374664141464968e00, 2.938163982698783e00])
TAIL_DEN = np.array([7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e00,
                     3.754408661907416e00])
P_LOW = 0.02425


@numba.njit(inline="always")
def _mix(z):
    z = (z ^ (z >> S30)) * MIX1
    z = (z ^ (z >> S27)) * MIX2
    return z ^ (z >> S31)


@numba.njit(inline="always")
def _hash(key, counter):
    return _mix(key + U64(counter) * GOLDEN)


@numba.njit(parallel=True, error_model="numpy")
def hash_only(key, out):
    for i in numba.prange(out.shape[0]):
        for pair in range(2):
            z = _hash(key, 2 * i + pair + 1)
            out[i, 2 * pair] = np.float32(z >> S32)
            out[i, 2 * pair + 1] = np.float32(z & LOW32)


@numba.njit(parallel=True, error_model="numpy")
def box_muller_32(key, out):
    for i in numba.prange(out.shape[0]):
        for pair in range(2):
            z = _hash(key, 2 * i + pair + 1)
            u1 = (np.float32(z >> S32) + np.float32(0.5)) * INV_2_32_32
            angle = TWO_PI32 * (np.float32(z & LOW32) * INV_2_32_32)
            r = math.sqrt(np.float32(-2.0) * math.log(u1))
            out[i, 2 * pair] = r * math.cos(angle)
            out[i, 2 * pair + 1] = r * math.sin(angle)


@numba.njit(parallel=True, error_model="numpy")
def box_muller_64(key, out):
    for i in numba.prange(out.shape[0]):
        for pair in range(2):
            z = _hash(key, 2 * i + pair + 1)
            u1 = (float(z >> S32) + 0.5) * 2.0**-32
            angle = 2.0 * math.pi * float(z & LOW32) * 2.0**-32
            r = math.sqrt(-2.0 * math.log(u1))
            out[i, 2 * pair] = r * math.cos(angle)
            out[i, 2 * pair + 1] = r * math.sin(angle)


@numba.njit(inline="always")
def _quantile(p):
    if p < P_LOW or p > 1.0 - P_LOW:
        q = math.sqrt(-2.0 * math.log(min(p, 1.0 - p)))
        a, b = TAIL_NUM, TAIL_DEN
        x = (((((a[0] * q + a[1]) * q + a[2]) * q + a[3]) * q + a[4]) * q + a[5]) / (
            (((b[0] * q + b[1]) * q + b[2]) * q + b[3]) * q + 1.0)
        return x if p < P_LOW else -x
    q = p - 0.5
    r = q * q
    a, b = CENTRAL_NUM, CENTRAL_DEN
    return (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q / (
        ((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1.0)


@numba.njit(parallel=True, error_model="numpy")
def inverse_cdf(key, out):
    for i in numba.prange(out.shape[0]):
        for pair in range(2):
            z = _hash(key, 2 * i + pair + 1)
            out[i, 2 * pair] = _quantile((float(z >> S32) + 0.5) * 2.0**-32)
            out[i, 2 * pair + 1] = _quantile((float(z & LOW32) + 0.5) * 2.0**-32)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--particles", type=int, default=1_000_000, help="rows of 4 normals (default 1e6)")
    parser.add_argument("--threads", type=int, default=2, help="numba and torch threads (default 2)")
    parser.add_argument("--repeats", type=int, default=15, help="timed calls of each (default 15)")
    args = parser.parse_args()
    if args.particles < 1 or args.threads < 1 or args.repeats < 1:
        parser.error("--particles, --threads and --repeats must be at least 1")
    torch.set_num_threads(args.threads)
    numba.set_num_threads(args.threads)
    out = np.empty((args.particles, 4), np.float32)
    key = U64(0x5EED)
    gen = torch.Generator().manual_seed(0)
    candidates = {
        "torch.randn (the filter's draw)": lambda: torch.randn((args.particles, 4), generator=gen),
        "hash only (no normal)": lambda: hash_only(key, out),
        "Box-Muller float32": lambda: box_muller_32(key, out),
        "Box-Muller float64": lambda: box_muller_64(key, out),
        "inverse CDF (Acklam), float64": lambda: inverse_cdf(key, out),
    }
    print(f"{platform.processor() or platform.machine()}; torch {torch.__version__}, numba {numba.__version__}; "
          f"{args.threads} thread(s); {args.particles:,} x 4 normals; median of {args.repeats}")
    for name, fn in candidates.items():
        ms = median_ms(fn, args.repeats)  # its first call (numba: compiling) untimed
        check = ""
        if not name.startswith("hash"):
            drawn = fn()  # torch returns its draw; a numba loop fills ``out``
            values = out if drawn is None else drawn.numpy()
            check = f"  (mean {values.mean():+.4f}, sd {values.std():.4f})"
        print(f"  {name:32s} {ms:8.1f} ms{check}")


if __name__ == "__main__":
    main()
