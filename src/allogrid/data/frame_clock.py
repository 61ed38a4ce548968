"""Where a scene's frames are: on a ``dt_s`` clock from its first sweep, within half a sweep period.

nuScenes' LIDAR_TOP sweeps at 20 Hz, a sweep every 50 ms; the grids take a frame every
``dt_s`` (0.1 s: every other sweep). A tick of the clock gets the sweep nearest it when that
sweep is within ``TOLERANCE_S`` = half a sweep period (25 ms) of the tick, and no frame
otherwise. Why half a sweep period: along an unbroken 20 Hz chain every tick has a sweep
that close (so the tolerance removes nothing there, and a sweep's timestamp jitter, far
below a sweep period, stays inside); a tick that has none lies in a gap of the chain (a
missing sweep at a tick leaves its neighbours 50 ms away). A frame is thus never more than
25 ms from its tick, and a run of consecutive ticks is a run of frames ``dt_s`` apart
within that tolerance: what a window must be (``allogrid.grids.scene`` makes none across a
skipped tick).
"""

from __future__ import annotations

import numpy as np

SWEEP_HZ = 20.0  # nuScenes' LIDAR_TOP rate
TOLERANCE_S = 0.5 / SWEEP_HZ


def frame_sweeps(times_us: np.ndarray, dt_s: float) -> np.ndarray:
    """Indices of the sweeps (``times_us`` increasing) that are the scene's frames: for each
    tick of a ``dt_s`` clock from the first sweep, the nearest sweep, if within ``TOLERANCE_S``."""
    times_us = np.asarray(times_us, dtype=np.int64)
    if len(times_us) == 1:
        return np.array([0])
    period_us = dt_s * 1e6
    ticks = times_us[0] + np.arange(0, times_us[-1] - times_us[0] + period_us / 2, period_us)
    pos = np.clip(np.searchsorted(times_us, ticks), 1, len(times_us) - 1)
    nearer_left = (ticks - times_us[pos - 1]) <= (times_us[pos] - ticks)
    nearest = np.where(nearer_left, pos - 1, pos)
    on_clock = np.abs(times_us[nearest] - ticks) <= TOLERANCE_S * 1e6
    return np.unique(nearest[on_clock])


def tick_of(timestamp_us: int, first_us: int, dt_s: float) -> tuple[int, float]:
    """The clock tick a frame belongs to, and how far from it the frame is [s]."""
    elapsed_s = (int(timestamp_us) - int(first_us)) * 1e-6
    tick = int(round(elapsed_s / dt_s))
    return tick, elapsed_s - tick * dt_s
