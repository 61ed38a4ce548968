"""The world-aligned filter grid: which cell a point falls in, where a cell's centre is.

Positions inside the filter are metres in the *local* frame: the global frame shifted by
the scene's reference point (the first ego position, snapped to the cell lattice), so that
float32 keeps millimetres hundreds of metres from it. The grid is an ``n x n`` window of
the infinite lattice of ``resolution_m`` cells; ``origin_cells`` is the lattice index of its
cell [0, 0]. Arrays are indexed ``[row, col]`` = ``[y index, x index]`` (row grows north).
Following the ego means changing ``origin_cells`` by whole cells; nothing is resampled, and
the ego's sub-cell remainder stays in its (continuous) position.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch


@dataclass
class GridGeometry:
    n: int
    resolution_m: float
    origin_cells: tuple[int, int] = (0, 0)  # (x index, y index) of cell [0, 0] in the lattice

    @property
    def origin_m(self) -> tuple[float, float]:
        return (self.origin_cells[0] * self.resolution_m, self.origin_cells[1] * self.resolution_m)

    def origin_for(self, centre_xy_m) -> tuple[int, int]:
        """Lattice index of cell [0, 0] for a grid whose centre cell holds ``centre_xy_m``."""
        half = self.n // 2
        return (math.floor(float(centre_xy_m[0]) / self.resolution_m) - half,
                math.floor(float(centre_xy_m[1]) / self.resolution_m) - half)

    def cell_of(self, xy_m: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(flat cell index, inside mask) of local points ``xy_m`` (N, 2)."""
        return cell_index(xy_m, self.origin_m, self.n, self.resolution_m)

    def centres(self, device, dtype=torch.float32) -> tuple[torch.Tensor, torch.Tensor]:
        """(x, y) of every cell centre, each (n, n), local metres."""
        ox, oy = self.origin_m
        idx = torch.arange(self.n, device=device, dtype=torch.float64) + 0.5
        xs = (ox + idx * self.resolution_m).to(dtype)
        ys = (oy + idx * self.resolution_m).to(dtype)
        return xs.view(1, -1).expand(self.n, -1), ys.view(-1, 1).expand(-1, self.n)

    def normalised(self, xy_m: torch.Tensor) -> torch.Tensor:
        """Local points (..., 2) as ``grid_sample`` coordinates (align_corners=False)."""
        ox, oy = self.origin_m
        span = self.n * self.resolution_m
        gx = (xy_m[..., 0] - ox) * (2.0 / span) - 1.0
        gy = (xy_m[..., 1] - oy) * (2.0 / span) - 1.0
        return torch.stack([gx, gy], dim=-1)


def cell_index(xy_m: torch.Tensor, origin_m, n: int, resolution_m: float) -> tuple[torch.Tensor, torch.Tensor]:
    """(flat cell index, inside mask) of local points ``xy_m`` (N, 2) in an ``n x n`` grid
    whose corner is ``origin_m`` (two floats, or a (2,) tensor on the points' device: a
    compiled step takes the corner as data, so that following the ego recompiles nothing)."""
    col = torch.floor((xy_m[:, 0] - origin_m[0]) / resolution_m).long()
    row = torch.floor((xy_m[:, 1] - origin_m[1]) / resolution_m).long()
    inside = (col >= 0) & (col < n) & (row >= 0) & (row < n)
    flat = torch.where(inside, row * n + col, torch.zeros_like(col))
    return flat, inside
