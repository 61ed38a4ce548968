"""Beam-based inverse sensor model: per-cell measurement masses (occupied, free).

Each lidar beam says three things: the space between the sensor and its first obstacle
return is free, the cell of the return is occupied, and everything behind it (its shadow)
is unknown. The measurement is built in polar form around the lidar, one free range per
azimuth bin (``azimuth_bins`` over 360 degrees):

- an azimuth with an obstacle return is free up to ``hit_guard_cells`` short of its
  nearest return;
- an azimuth with only ground returns is free up to the farthest of them (the road was
  seen there; beyond it nothing came back, which says nothing);
- an azimuth with no return is unknown.

Each filter cell then reads the polar grid at its own range and bearing from the lidar,
a lookup rather than tracing rays through cells (measured: 17.5 ms against 185 ms for
600 x 600 cells). Occupancy is counted directly in the Cartesian cells the
obstacle returns fall in, so a wall is occupied exactly where it was hit; cells next to a
return are never marked free, which keeps beams that graze a wall from clearing it (the
main source of static cells flickering to dynamic). Masses follow the Dempster-Shafer
convention of Nuss et al. 2018: ``m_occ`` on hits, ``m_free`` on free cells, the rest of
each cell's mass on "unknown".
"""

from __future__ import annotations

import math

import torch

from allogrid.grids.config import SensorConfig
from allogrid.grids.geometry import GridGeometry


def measurement_masses(
    xy_m: torch.Tensor,  # (N, 2) every lidar return, local frame
    is_obstacle: torch.Tensor,  # (N,) bool: an obstacle return
    is_ground: torch.Tensor,  # (N,) bool: a ground return (evidence of free space)
    sensor_xy_m: tuple[float, float],  # local frame
    geom: GridGeometry,
    cfg: SensorConfig,
    cell_xy: tuple[torch.Tensor, torch.Tensor] | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Return (m_occ, m_free, hits): two (n, n) float mass grids and the (n, n) count of
    obstacle returns per cell.

    The point classes come as masks rather than as selected subsets: selecting with a mask
    needs the count of selected points on the host, a device synchronisation on a GPU.
    """
    device = xy_m.device
    sx, sy = (float(v) for v in sensor_xy_m)
    n_az = cfg.azimuth_bins
    n = geom.n
    scale = n_az / (2 * math.pi)

    dx, dy = xy_m[:, 0] - sx, xy_m[:, 1] - sy
    r = torch.hypot(dx, dy)
    a = ((torch.atan2(dy, dx) + math.pi) * scale).long().clamp_(0, n_az - 1)
    hit_range = torch.full((n_az,), float("inf"), device=device)
    hit_range.scatter_reduce_(0, a, torch.where(is_obstacle, r, float("inf")), reduce="amin",
                              include_self=True)
    ground_range = torch.zeros((n_az,), device=device)
    ground_range.scatter_reduce_(0, a, torch.where(is_ground, r, 0.0), reduce="amax", include_self=True)
    guard = cfg.hit_guard_cells * geom.resolution_m
    free_range = torch.where(torch.isfinite(hit_range), hit_range - guard, ground_range)
    free_range = free_range.clamp_(max=cfg.max_range_m)

    if cell_xy is None:
        cell_xy = geom.centres(device)
    cx, cy = cell_xy
    dx = cx - sx
    dy = cy - sy
    r_cell = torch.hypot(dx, dy)
    a_cell = ((torch.atan2(dy, dx) + math.pi) * scale).long().clamp_(0, n_az - 1)
    free = r_cell < free_range[a_cell]

    flat, inside = geom.cell_of(xy_m)
    hits = torch.zeros(n * n, device=device)
    hits.index_add_(0, flat, (inside & is_obstacle).to(hits.dtype))
    hits = hits.view(n, n)
    occupied = hits > 0
    if cfg.hit_guard_cells > 0:
        free &= ~_dilate(occupied, cfg.hit_guard_cells)
    free &= ~occupied

    m_occ = occupied.float() * cfg.occ_mass
    m_free = free.float() * cfg.free_mass
    return m_occ, m_free, hits


def _dilate(mask: torch.Tensor, radius: int) -> torch.Tensor:
    """Cells within ``radius`` cells (Chebyshev) of a set cell: separable shifted ORs,
    exact, and ~10x faster on the CPU than a float ``max_pool2d`` of the same window."""
    k = 2 * radius + 1
    padded = torch.zeros((mask.shape[0] + 2 * radius, mask.shape[1] + 2 * radius),
                         dtype=torch.bool, device=mask.device)
    padded[radius:-radius, radius:-radius] = mask
    rows = padded[:, 0:padded.shape[1] - k + 1].clone()
    for j in range(1, k):
        rows |= padded[:, j:padded.shape[1] - k + 1 + j]
    out = rows[0:rows.shape[0] - k + 1].clone()
    for i in range(1, k):
        out |= rows[i:rows.shape[0] - k + 1 + i]
    return out
