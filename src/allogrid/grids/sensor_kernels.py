"""The inverse sensor model (``allogrid.grids.sensor_model``) as one compiled pass over
the cells, for the CPU filter (``grids.backend: numba``).

The torch version builds a dozen whole-grid arrays (centres, ranges, bearings, polar
lookups, a dilation by shifted ORs); here each cell computes its range and bearing and
writes its two masses (only in squares of cells that the free ranges can reach), and the
guard around each obstacle return is marked from the returns themselves (a few thousand
small squares instead of a pass over the grid).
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


TILE = 16  # cells a side of the squares whose bearings are bounded together


@Parallel
def _masses(free_range, max_range, sx, sy, scale, ox, oy, res, near, hits, occ_mass, free_mass, m_occ, m_free):
    """Each cell's two masses. A cell's bearing (an ``atan2`` and a ``hypot``, most of the
    pass's time) is needed only where it could be free: square by square of ``TILE``
    cells, the squares nearer than the farthest free range of the bins they span
    (:func:`_may_be_free`) test their cells one by one; the rest cannot be free."""
    n = hits.shape[0]
    n_az = free_range.shape[0]
    tiles = (n + TILE - 1) // TILE
    for tile_row in numba.prange(tiles):
        for row in range(tile_row * TILE, min(n, tile_row * TILE + TILE)):
            for col in range(n):
                m_occ[row, col] = occ_mass if hits[row, col] > F0 else F0
                m_free[row, col] = F0
        for tile_col in range(tiles):
            r0, c0 = tile_row * TILE, tile_col * TILE
            r1, c1 = min(n, r0 + TILE), min(n, c0 + TILE)
            if not _may_be_free(free_range, sx, sy, scale, ox, oy, res, r0, r1, c0, c1):
                continue
            for row in range(r0, r1):
                dy = (np.float32((row + 0.5) * np.float64(res)) + oy) - sy
                for col in range(c0, c1):
                    dx = (np.float32((col + 0.5) * np.float64(res)) + ox) - sx
                    r = math.hypot(dx, dy)
                    if r < max_range and not near[row, col]:  # no bin is free beyond the range
                        a = min(max(int((math.atan2(dy, dx) + np.float32(math.pi)) * scale), 0), n_az - 1)
                        if r < free_range[a]:
                            m_free[row, col] = free_mass


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _may_be_free(free_range, sx, sy, scale, ox, oy, res, r0, r1, c0, c1):
    """Whether a cell of rows r0..r1, columns c0..c1 could be free: the square's nearest
    point against the largest free range of the bins between its corners' bearings (one
    bin more each side, a millimetre less: far beyond float rounding). A square that
    holds the sensor or crosses the bearing's wrap (behind it, at +-pi) is tested cell by
    cell."""
    n_az = free_range.shape[0]
    x0, x1 = ox + c0 * np.float64(res) - sx, ox + c1 * np.float64(res) - sx
    y0, y1 = oy + r0 * np.float64(res) - sy, oy + r1 * np.float64(res) - sy
    if x0 <= 0.0 and y0 <= 0.0 and y1 >= 0.0:
        return True
    near_x = x0 if x0 > 0.0 else (x1 if x1 < 0.0 else 0.0)
    near_y = y0 if y0 > 0.0 else (y1 if y1 < 0.0 else 0.0)
    nearest = math.sqrt(near_x * near_x + near_y * near_y)
    lo, hi = math.inf, -math.inf
    for x, y in ((x0, y0), (x0, y1), (x1, y0), (x1, y1)):
        angle = math.atan2(y, x)
        lo, hi = min(lo, angle), max(hi, angle)
    b0 = max(int((lo + math.pi) * scale) - 1, 0)
    b1 = min(int((hi + math.pi) * scale) + 1, n_az - 1)
    farthest = 0.0
    for k in range(b0, b1 + 1):
        farthest = max(farthest, np.float64(free_range[k]))
    return nearest - 1e-3 < farthest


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
