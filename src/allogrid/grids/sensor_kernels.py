"""The inverse sensor model (``allogrid.grids.sensor_model``) as one compiled pass over
the cells, for the CPU filter (``grids.backend: numba``).

The torch version builds a dozen whole-grid arrays (centres, ranges, bearings, polar
lookups, a dilation by shifted ORs); here each cell computes its range and bearing and
writes its two masses, and the guard around each obstacle return is marked from the
returns themselves (a few thousand small squares instead of a pass over the grid).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from allogrid.grids.jit import Parallel, numba

F0 = np.float32(0.0)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _polar_free_range(xy, is_obstacle, is_ground, sx, sy, n_az, scale, guard_m, max_range):
    """(n_az,) range to which each azimuth bin is free: short of its nearest obstacle
    return by the guard, else its farthest ground return."""
    hit = np.full(n_az, np.inf, np.float32)
    ground = np.zeros(n_az, np.float32)
    for p in range(xy.shape[0]):
        dx, dy = xy[p, 0] - sx, xy[p, 1] - sy
        r = math.hypot(dx, dy)
        a = min(max(int((math.atan2(dy, dx) + np.float32(math.pi)) * scale), 0), n_az - 1)
        if is_obstacle[p]:
            hit[a] = min(hit[a], r)
        if is_ground[p]:
            ground[a] = max(ground[a], r)
    out = np.empty(n_az, np.float32)
    for a in range(n_az):
        out[a] = min(hit[a] - guard_m if np.isfinite(hit[a]) else ground[a], max_range)
    return out


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _hits(xy, is_obstacle, ox, oy, res, n, guard, hits, near):
    """Obstacle returns per cell, and the cells within ``guard`` cells of one."""
    hits[:] = 0.0
    near[:] = False
    for p in range(xy.shape[0]):
        if not is_obstacle[p]:
            continue
        col = math.floor((xy[p, 0] - ox) / res)
        row = math.floor((xy[p, 1] - oy) / res)
        if col < 0 or col >= n or row < 0 or row >= n:
            continue
        hits[row, col] += np.float32(1.0)
        near[max(row - guard, 0):min(row + guard + 1, n), max(col - guard, 0):min(col + guard + 1, n)] = True


@Parallel
def _masses(free_range, max_range, sx, sy, scale, ox, oy, res, near, hits, occ_mass, free_mass, m_occ, m_free):
    """Each cell's two masses. Only cells nearer than the farthest free range need their
    range and bearing (an ``atan2`` and a ``hypot``, most of the pass's time): each row
    tests just the columns within that reach, plus a margin of two cells that float
    rounding cannot cross; the rest of the row cannot be free."""
    n = hits.shape[0]
    n_az = free_range.shape[0]
    reach = F0
    for a in range(n_az):
        reach = max(reach, free_range[a])
    for row in numba.prange(n):
        for col in range(n):
            m_occ[row, col] = occ_mass if hits[row, col] > F0 else F0
            m_free[row, col] = F0
        cy = np.float32((row + 0.5) * np.float64(res)) + oy
        dy = cy - sy
        if abs(dy) >= reach + 2 * res:
            continue
        half = math.sqrt(max(np.float64(reach) * reach - np.float64(dy) * dy, 0.0)) + 2 * np.float64(res)
        c0 = max(int(math.floor((sx - half - ox) / res)), 0)
        c1 = min(int(math.ceil((sx + half - ox) / res)) + 1, n)
        for col in range(c0, c1):
            dx = (np.float32((col + 0.5) * np.float64(res)) + ox) - sx
            r = math.hypot(dx, dy)
            if r < max_range and not near[row, col]:  # no bin is free beyond the range: no bearing needed
                a = min(max(int((math.atan2(dy, dx) + np.float32(math.pi)) * scale), 0), n_az - 1)
                if r < free_range[a]:
                    m_free[row, col] = free_mass


def measurement_masses(xy_m, is_obstacle, is_ground, sensor_xy_m, geom, cfg):
    """``sensor_model.measurement_masses`` for CPU tensors: (m_occ, m_free, hits), (n, n) each."""
    from allogrid.grids import jit

    jit.match_torch_threads()
    f32 = np.float32
    n, res = geom.n, geom.resolution_m
    sx, sy = (f32(v) for v in sensor_xy_m)
    ox, oy = (f32(v) for v in geom.origin_m)
    scale = f32(cfg.azimuth_bins / (2 * math.pi))
    xy = xy_m.contiguous().numpy()
    obstacle, ground = is_obstacle.numpy(), is_ground.numpy()
    free_range = _polar_free_range(xy, obstacle, ground, sx, sy, cfg.azimuth_bins, scale,
                                   f32(cfg.hit_guard_cells * res), f32(cfg.max_range_m))
    hits = np.empty((n, n), np.float32)
    near = np.empty((n, n), np.bool_)
    _hits(xy, obstacle, ox, oy, f32(res), n, cfg.hit_guard_cells, hits, near)
    m_occ, m_free = np.empty((n, n), np.float32), np.empty((n, n), np.float32)
    _masses(free_range, f32(cfg.max_range_m), sx, sy, scale, ox, oy, f32(res), near, hits, f32(cfg.occ_mass), f32(cfg.free_mass),
            m_occ, m_free)
    return torch.from_numpy(m_occ), torch.from_numpy(m_free), torch.from_numpy(hits)
