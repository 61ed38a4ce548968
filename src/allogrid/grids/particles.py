"""Weighted particles that carry the dynamic occupancy (Nuss et al. 2018, Section III).

A particle is a hypothesis "something moving is here, with this velocity"; its weight is
a share of the occupied-dynamic mass of the cell it lies in. The set is a struct of
tensors so that every step is a handful of whole-array operations:

- prediction: constant velocity with white acceleration noise (position noise
  ``position_noise_m``, velocity noise ``velocity_noise_mps`` per step), speeds clipped at
  ``max_speed_mps``, weights times the survival probability;
- per-cell sums with ``index_add`` on unsorted particles (the issue measured sorting by
  cell to cost more than it saves);
- systematic resampling (one uniform draw, ``searchsorted`` on the cumulative weights;
  the issue measured ``torch.multinomial`` 6x slower);
- birth: new particles drawn over cells in proportion to the birth mass, uniformly inside
  their cell, with a velocity drawn uniformly from the disc of radius ``birth_speed_mps``;
  where the cells around hold a confirmed velocity (``allogrid.grids.neighbourhood``), a
  share ``birth_velocity_share`` of them is drawn around it instead (a normal spread of
  ``birth_velocity_noise_mps``), so that the new occupancy at a moving agent's front
  starts with the agent's motion rather than a guess.

Each particle also carries a flag: whether its hypothesis has met evidence of motion
(occupancy appearing in space known to be free). Only flagged particles may claim newly
seen occupancy or take over static mass (``allogrid.grids.dogm``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from allogrid.grids.config import FilterConfig
from allogrid.grids.geometry import GridGeometry


@dataclass
class Particles:
    xy_m: torch.Tensor  # (N, 2) local frame
    v_mps: torch.Tensor  # (N, 2) local (= global) axes
    weight: torch.Tensor  # (N,) dynamic mass
    age: torch.Tensor  # (N,) consecutive steps its cell held a return (newborns: 0)
    evidence: torch.Tensor  # (N,) bool: the hypothesis has met evidence of motion

    def __len__(self) -> int:
        return self.weight.shape[0]

    @classmethod
    def empty(cls, n: int, device) -> Particles:
        return cls(torch.zeros((n, 2), device=device), torch.zeros((n, 2), device=device),
                   torch.zeros((n,), device=device), torch.zeros((n,), device=device),
                   torch.zeros((n,), dtype=torch.bool, device=device))

    def take(self, index: torch.Tensor) -> Particles:
        return Particles(self.xy_m[index], self.v_mps[index], self.weight[index], self.age[index],
                         self.evidence[index])

    @staticmethod
    def cat(a: Particles, b: Particles) -> Particles:
        return Particles(torch.cat([a.xy_m, b.xy_m]), torch.cat([a.v_mps, b.v_mps]),
                         torch.cat([a.weight, b.weight]), torch.cat([a.age, b.age]),
                         torch.cat([a.evidence, b.evidence]))


def _clip_speed(v: torch.Tensor, max_speed: float) -> torch.Tensor:
    speed = torch.linalg.vector_norm(v, dim=1, keepdim=True)
    return v * torch.clamp(max_speed / speed.clamp_min(1e-6), max=1.0)


def predict(p: Particles, dt_s: float, cfg: FilterConfig, gen: torch.Generator,
            noise_scale: torch.Tensor | None = None) -> None:
    """Move every particle one step in place (constant velocity + noise); ``noise_scale``
    (N,) multiplies each particle's noise."""
    noise = torch.randn((len(p), 4), generator=gen, device=p.weight.device)
    if noise_scale is not None:
        noise = noise * noise_scale[:, None]
    p.xy_m += p.v_mps * dt_s + noise[:, :2] * cfg.position_noise_m
    p.v_mps += noise[:, 2:] * cfg.velocity_noise_mps
    p.v_mps = _clip_speed(p.v_mps, cfg.max_speed_mps)
    p.weight *= cfg.survival


def cell_sum(flat: torch.Tensor, values: torch.Tensor, n_cells: int) -> torch.Tensor:
    """Sum of ``values`` per flat cell index (unsorted scatter-add)."""
    out = torch.zeros(n_cells, device=values.device, dtype=values.dtype)
    out.index_add_(0, flat, values)
    return out


def systematic_indices(weight: torch.Tensor, count: int, gen: torch.Generator) -> torch.Tensor:
    """``count`` indices drawn in proportion to ``weight`` with one uniform offset."""
    cum = torch.cumsum(weight.double(), dim=0)
    total = cum[-1]
    u = (torch.rand((), generator=gen, device=weight.device, dtype=torch.float64)
         + torch.arange(count, device=weight.device, dtype=torch.float64)) * (total / count)
    return torch.searchsorted(cum, u, right=True).clamp_(max=weight.shape[0] - 1)


def birth(
    birth_mass: torch.Tensor,  # (n, n) dynamic mass to give to newborn particles
    evidence: torch.Tensor,  # (n, n) bool: cells where the new occupancy is evidence of motion
    count: int,
    geom: GridGeometry,
    cfg: FilterConfig,
    gen: torch.Generator,
    prior: tuple[torch.Tensor, torch.Tensor] | None = None,
) -> Particles:
    """``count`` newborn particles spread over cells in proportion to ``birth_mass``.

    ``prior``: ((2, n, n) velocity, (n, n) mask) of a confirmed velocity around each cell;
    where the mask holds, ``cfg.birth_velocity_share`` of the newborns start near it.
    """
    device = birth_mass.device
    flat_mass = birth_mass.reshape(-1)
    total = flat_mass.sum()
    if count <= 0:
        return Particles.empty(0, device)
    # drawn even when there is no birth mass (they then weigh nothing): testing the total
    # on the host would synchronise a GPU every step
    cell = systematic_indices(flat_mass, count, gen)
    row = torch.div(cell, geom.n, rounding_mode="floor")
    col = cell - row * geom.n
    ox, oy = geom.origin_m
    jitter = torch.rand((count, 2), generator=gen, device=device)
    xy = torch.stack([ox + (col.float() + jitter[:, 0]) * geom.resolution_m,
                      oy + (row.float() + jitter[:, 1]) * geom.resolution_m], dim=1)
    # uniform over the disc of radius birth_speed_mps: a prior peaked at zero (a Gaussian)
    # biases every estimate on an extended object towards standing still
    u = torch.rand((count, 2), generator=gen, device=device)
    speed = cfg.birth_speed_mps * torch.sqrt(u[:, 0])
    angle = u[:, 1] * (2 * torch.pi)
    v = torch.stack([speed * torch.cos(angle), speed * torch.sin(angle)], dim=1)
    if prior is not None:
        prior_v, has = prior
        near = prior_v.reshape(2, -1)[:, cell].T
        near = near + cfg.birth_velocity_noise_mps * torch.randn((count, 2), generator=gen, device=device)
        # the rest stay uniform: a second agent next to the first, or a wrong prior, must
        # still be found
        informed = has.reshape(-1)[cell] & (torch.rand((count,), generator=gen, device=device)
                                            < cfg.birth_velocity_share)
        v = torch.where(informed[:, None], _clip_speed(near, cfg.max_speed_mps), v)
    w = (total / count).expand(count).clone()
    return Particles(xy, v, w, torch.zeros((count,), device=device), evidence.reshape(-1)[cell])
