"""95% bootstrap confidence intervals over test sequences (percentile method).

Frames of one sequence are strongly correlated, so the resampling unit is the sequence:
each replicate draws N sequences with replacement and recomputes the statistic from
them. Every statistic here is a ratio of sums over sequences (a mean is the ratio of the
sum of values to the count of valid frames), which covers MSE, SSIM and LPIPS as well as
the occupancy ratios of ``occupancy.py`` with one code path.
"""

from __future__ import annotations

import warnings

import numpy as np


def ratio(num: np.ndarray, den: np.ndarray, axis=0) -> np.ndarray:
    n = num.sum(axis=axis)
    d = den.sum(axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(d > 0, n / np.where(d > 0, d, 1), np.nan)


def bootstrap_ratio(num: np.ndarray, den: np.ndarray, samples: int, seed: int,
                    level: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of sum(num) / sum(den) over sequences (axis 0).

    num, den: (N, ...) per-sequence terms. Returns two arrays shaped like ``num[0]``.
    The same replicate indices serve every trailing position, so the bounds of all
    horizons come from one consistent set of resamples.
    """
    n = num.shape[0]
    if n == 0:
        nan = np.full(num.shape[1:], np.nan)
        return nan, nan.copy()
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, size=(samples, n))  # (samples, N)
    # sums of resampled sequences through counts: (samples, N) @ (N, k) avoids materialising
    # (samples, N, k) arrays
    counts = np.zeros((samples, n))
    np.add.at(counts, (np.repeat(np.arange(samples), n), idx.ravel()), 1.0)
    flat_num = num.reshape(n, -1)
    flat_den = den.reshape(n, -1)
    rep_num = counts @ flat_num
    rep_den = counts @ flat_den
    with np.errstate(invalid="ignore", divide="ignore"):
        rep = np.where(rep_den > 0, rep_num / np.where(rep_den > 0, rep_den, 1), np.nan)
    alpha = (1 - level) / 2
    with warnings.catch_warnings():
        # a position with no valid replicate (no frame ever scored) is NaN, not an error
        warnings.simplefilter("ignore", RuntimeWarning)
        lo, hi = np.nanquantile(rep, [alpha, 1 - alpha], axis=0)
    return lo.reshape(num.shape[1:]), hi.reshape(num.shape[1:])


def paired_difference(num_a: np.ndarray, den_a: np.ndarray, num_b: np.ndarray, den_b: np.ndarray,
                      samples: int, seed: int, level: float = 0.95) -> tuple[float, float, float]:
    """ratio(a) - ratio(b) and its interval, resampling the same sequences for both.

    a and b are two scorings of the same test sequences (row i of each is one sequence, for
    example its allo- and its ego-centric grids), so one replicate draws one set of rows for
    both: what the two have in common (a hard sequence is hard in both frames) cancels.
    """
    return paired_contrast([(num_a, den_a), (num_b, den_b)], [1.0, -1.0], samples, seed, level)


def paired_ratio(num_a: np.ndarray, den_a: np.ndarray, num_b: np.ndarray, den_b: np.ndarray,
                 samples: int, seed: int, level: float = 0.95) -> tuple[float, float, float]:
    """ratio(a) / ratio(b) and its interval, resampling the same sequences for both.

    As :func:`paired_difference`, for "a relative to b" (a model's MSE relative to its base's):
    a replicate draws one set of rows for both, so a window that is hard for both cancels.
    1 is "no better than b"; an interval wholly below 1 is a gain the test windows support.
    """
    if num_a.shape != num_b.shape:
        raise ValueError(f"paired terms must have one row per sequence in both, got {num_a.shape} and {num_b.shape}")
    with np.errstate(invalid="ignore", divide="ignore"):
        point = float(ratio(num_a, den_a) / ratio(num_b, den_b))
    n = num_a.shape[0]
    if n == 0:
        return point, float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, size=(samples, n))
    with np.errstate(invalid="ignore", divide="ignore"):
        rep = (num_a[idx].sum(1) / den_a[idx].sum(1)) / (num_b[idx].sum(1) / den_b[idx].sum(1))
    alpha = (1 - level) / 2
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        lo, hi = np.nanquantile(rep, [alpha, 1 - alpha])
    return point, float(lo), float(hi)


def paired_contrast(terms: list[tuple[np.ndarray, np.ndarray]], weights: list[float], samples: int, seed: int,
                    level: float = 0.95) -> tuple[float, float, float]:
    """sum_i weights[i] * ratio(terms[i]) and its interval, one set of resampled rows for all.

    The general form of :func:`paired_difference` (weights 1, -1): for example a network's
    allo - ego gap less its base's, (a_allo - a_ego) - (b_allo - b_ego), over test windows that
    all four scorings share.
    """
    n = terms[0][0].shape[0]
    if any(num.shape != (n,) or den.shape != (n,) for num, den in terms) or len(weights) != len(terms):
        raise ValueError("paired terms must be one value per sequence each, as many as weights")
    point = float(sum(w * ratio(num, den) for (num, den), w in zip(terms, weights, strict=True)))
    if n == 0:
        return point, float("nan"), float("nan")
    idx = np.random.default_rng(seed).integers(0, n, size=(samples, n))
    with np.errstate(invalid="ignore", divide="ignore"):
        rep = sum(w * num[idx].sum(1) / den[idx].sum(1) for (num, den), w in zip(terms, weights, strict=True))
    alpha = (1 - level) / 2
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        lo, hi = np.nanquantile(rep, [alpha, 1 - alpha])
    return point, float(lo), float(hi)
