"""Ground removal that follows slopes: a slope-limited lower envelope per polar sector.

A fixed height threshold fails on real roads (crowned lanes, ramps, a car pitching). Here
the ground height is estimated per azimuth sector and range bin around the lidar: the
lowest return of each bin, limited so that the ground cannot climb faster than
``max_slope`` from the ego outwards. That limit is a running minimum along range,

    g_k = min(z_ego, min_{j <= k} (m_j - s r_j)) + s r_k,

(``m_j`` the lowest return of bin j, ``r_j`` its range, ``s`` the slope), i.e. one
``cummin`` over all sectors at once. A bin that holds only an obstacle (a wall face with
no ground in front of it) therefore gets the ground carried from nearer bins instead of
the obstacle's own bottom. Points higher than ``obstacle_min_m`` above that estimate
(and lower than ``obstacle_max_m``, which drops overhanging foliage and bridges) are
obstacles; points within it are ground returns, which count as evidence of free space.
"""

from __future__ import annotations

import math

import torch

from allogrid.grids.config import GroundConfig


def classify_points(
    points_ego: torch.Tensor,  # (N, >=3) x, y, z in the ego frame [m]
    sensor_xyz_ego_m,  # (3,) floats or a tensor
    cfg: GroundConfig,
    max_range_m: float,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Return (obstacle, ground, ground_z) for every point: two (N,) bool masks and the
    estimated ground height under each point [m, ego frame]."""
    xyz = points_ego[:, :3]
    dx = xyz[:, 0] - sensor_xyz_ego_m[0]
    dy = xyz[:, 1] - sensor_xyz_ego_m[1]
    rng = torch.hypot(dx, dy)
    x0, x1, y0, y1 = cfg.ego_box_m
    on_ego = (xyz[:, 0] > x0) & (xyz[:, 0] < x1) & (xyz[:, 1] > y0) & (xyz[:, 1] < y1)
    usable = (rng < max_range_m) & ~on_ego

    n_sec = max(1, int(round(360.0 / cfg.sector_deg)))
    n_bin = max(1, int(math.ceil(max_range_m / cfg.bin_m)))
    sec = ((torch.atan2(dy, dx) + math.pi) * (n_sec / (2 * math.pi))).long().clamp_(0, n_sec - 1)
    rbin = (rng / cfg.bin_m).long().clamp_(0, n_bin - 1)
    flat = sec * n_bin + rbin

    lowest = torch.full((n_sec * n_bin,), float("inf"), dtype=xyz.dtype, device=xyz.device)
    z_use = torch.where(usable, xyz[:, 2], float("inf"))
    lowest.scatter_reduce_(0, flat, z_use, reduce="amin", include_self=True)
    lowest = lowest.view(n_sec, n_bin)

    r_centre = (torch.arange(n_bin, dtype=xyz.dtype, device=xyz.device) + 0.5) * cfg.bin_m
    # the ego stands on the ground: seed the envelope with z_ego at range 0
    h = torch.cat([torch.full((n_sec, 1), cfg.ego_ground_z_m, dtype=xyz.dtype, device=xyz.device),
                   lowest - cfg.max_slope * r_centre], dim=1)
    envelope = torch.cummin(h, dim=1).values[:, 1:] + cfg.max_slope * r_centre
    ground_z = envelope.reshape(-1).index_select(0, flat)

    height = xyz[:, 2] - ground_z
    obstacle = usable & (height > cfg.obstacle_min_m) & (height < cfg.obstacle_max_m)
    ground = usable & (height <= cfg.obstacle_min_m)
    return obstacle, ground, ground_z
