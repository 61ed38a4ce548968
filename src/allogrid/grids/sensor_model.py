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
a lookup rather than tracing rays through cells (the issue measured 17.5 ms against
185 ms for 600 x 600 cells). Occupancy is counted directly in the Cartesian cells the
obstacle returns fall in, so a wall is occupied exactly where it was hit; cells next to a
return are never marked free, which keeps beams that graze a wall from clearing it (the
main source of static cells flickering to dynamic). Masses follow the Dempster-Shafer
convention of Nuss et al. 2018: ``m_occ`` on hits, ``m_free`` on free cells, the rest of
each cell's mass on "unknown".
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from allogrid.grids.config import SensorConfig
from allogrid.grids.geometry import GridGeometry


def measurement_masses(
    obstacle_xy_m: torch.Tensor,  # (No, 2) local frame
    ground_xy_m: torch.Tensor,  # (Ng, 2) local frame
    sensor_xy_m: torch.Tensor,  # (2,) local frame
    geom: GridGeometry,
    cfg: SensorConfig,
    cell_xy: tuple[torch.Tensor, torch.Tensor] | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Return (m_occ, m_free, hits): two (n, n) float mass grids and the (n, n) count of
    obstacle returns per cell."""
    device = sensor_xy_m.device
    n_az = cfg.azimuth_bins
    n = geom.n
    scale = n_az / (2 * math.pi)

    def polar(xy):
        d = xy - sensor_xy_m
        r = torch.hypot(d[:, 0], d[:, 1])
        a = ((torch.atan2(d[:, 1], d[:, 0]) + math.pi) * scale).long().clamp_(0, n_az - 1)
        return r, a

    r_obs, a_obs = polar(obstacle_xy_m)
    r_gnd, a_gnd = polar(ground_xy_m)
    hit_range = torch.full((n_az,), float("inf"), device=device)
    hit_range.scatter_reduce_(0, a_obs, r_obs, reduce="amin", include_self=True)
    ground_range = torch.zeros((n_az,), device=device)
    ground_range.scatter_reduce_(0, a_gnd, r_gnd, reduce="amax", include_self=True)
    guard = cfg.hit_guard_cells * geom.resolution_m
    free_range = torch.where(torch.isfinite(hit_range), hit_range - guard, ground_range)
    free_range = free_range.clamp_(max=cfg.max_range_m)

    if cell_xy is None:
        cell_xy = geom.centres(device)
    cx, cy = cell_xy
    dx = cx - sensor_xy_m[0]
    dy = cy - sensor_xy_m[1]
    r_cell = torch.hypot(dx, dy)
    a_cell = ((torch.atan2(dy, dx) + math.pi) * scale).long().clamp_(0, n_az - 1)
    free = r_cell < free_range[a_cell]

    flat, inside = geom.cell_of(obstacle_xy_m)
    hits = torch.zeros(n * n, device=device)
    hits.index_add_(0, flat[inside], torch.ones_like(flat[inside], dtype=hits.dtype))
    hits = hits.view(n, n)
    occupied = hits > 0
    if cfg.hit_guard_cells > 0:
        k = 2 * cfg.hit_guard_cells + 1
        near_hit = F.max_pool2d(occupied[None, None].float(), k, stride=1,
                                padding=cfg.hit_guard_cells)[0, 0] > 0
        free &= ~near_hit
    free &= ~occupied

    m_occ = occupied.float() * cfg.occ_mass
    m_free = free.float() * cfg.free_mass
    return m_occ, m_free, hits
