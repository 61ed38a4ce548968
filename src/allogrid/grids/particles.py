"""Weighted particles that carry the dynamic occupancy (Nuss et al. 2018, Section III).

A particle is a hypothesis "something moving is here, with this velocity"; its weight is
a share of the occupied-dynamic mass of the cell it lies in. The set is a struct of
tensors so that every step is a handful of whole-array operations:

- prediction: constant velocity with white acceleration noise (position noise
  ``position_noise_m``, velocity noise ``velocity_noise_mps`` per step), speeds clipped at
  ``max_speed_mps``, weights times the survival probability;
- per-cell sums with ``scatter_add_``; the particles are kept in cell order (a stable sort
  by cell after the prediction, newborns merged into their cells: :func:`sort_by_cell`,
  :func:`merge_by_cell`), the order in which the CPU step of ``allogrid.grids.ordered``
  keeps them, so that both give each particle the same random numbers;
- systematic resampling (one uniform draw, a linear pass over the cumulative weights;
  ``torch.multinomial`` measured 6x slower);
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
        return Particles(*(a.index_select(0, index) for a in
                           (self.xy_m, self.v_mps, self.weight, self.age, self.evidence)))

    @staticmethod
    def cat(a: Particles, b: Particles) -> Particles:
        return Particles(torch.cat([a.xy_m, b.xy_m]), torch.cat([a.v_mps, b.v_mps]),
                         torch.cat([a.weight, b.weight]), torch.cat([a.age, b.age]),
                         torch.cat([a.evidence, b.evidence]))


def _clip_speed(v: torch.Tensor, max_speed: float) -> torch.Tensor:
    # the two components' squares summed by hand: a norm over a dimension of size 2 is a
    # reduction kernel, 3x slower on the CPU (and 10x on the newborns' transposed (B, 2))
    speed = torch.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1])[:, None]
    return v * torch.clamp(max_speed / speed.clamp_min(1e-6), max=1.0)


def predict(p: Particles, dt_s: float, cfg: FilterConfig, noise: torch.Tensor,
            noise_scale: torch.Tensor | None = None) -> None:
    """Move every particle one step in place (constant velocity + ``noise``, (N, 4)
    standard normal: position, then velocity); ``noise_scale`` (N,) multiplies each
    particle's noise."""
    if noise_scale is not None:
        noise = noise * noise_scale[:, None]
    p.xy_m += p.v_mps * dt_s + noise[:, :2] * cfg.position_noise_m
    p.v_mps += noise[:, 2:] * cfg.velocity_noise_mps
    p.v_mps = _clip_speed(p.v_mps, cfg.max_speed_mps)
    p.weight *= cfg.survival


def gather(cells: torch.Tensor, flat: torch.Tensor) -> torch.Tensor:
    """The value of a per-cell array (any shape, flattened) at each particle's flat cell index.

    ``index_select`` rather than ``cells.reshape(-1)[flat]``: the same values, but the
    advanced-indexing kernel is 3-4x slower on the CPU (1e6 indices into 1.44e6 cells:
    12 against 41 ms on one thread, ``benchmarks/bench_grid_kernels.py``).
    """
    return cells.reshape(-1).index_select(0, flat)


def cell_sum(flat: torch.Tensor, values: torch.Tensor, n_cells: int) -> torch.Tensor:
    """Sum of ``values`` per flat cell index (unsorted scatter-add).

    ``scatter_add_`` rather than ``index_add_``: on the CPU both add in index order (the
    same sums, bit for bit), the first 1.5-2.6x faster (1 M particles into 1.44 M cells:
    21 against 55 ms on one thread, ``benchmarks/bench_grid_kernels.py``)."""
    out = torch.zeros(n_cells, device=values.device, dtype=values.dtype)
    return out.scatter_add_(0, flat, values)


def sort_by_cell(p: Particles, flat: torch.Tensor, inside: torch.Tensor, n: int
                 ) -> tuple[Particles, torch.Tensor, torch.Tensor, torch.Tensor]:
    """The particles, their flat cells and inside mask in cell order (stable: a cell keeps its
    particles' order), and each one's key: its cell, ``n * n`` outside the grid (last)."""
    key = torch.where(inside, flat, torch.full_like(flat, n * n))
    order = torch.sort(key, stable=True).indices
    return p.take(order), flat.index_select(0, order), inside.index_select(0, order), key.index_select(0, order)


def merge_by_cell(a: Particles, a_key: torch.Tensor, b: Particles, b_key: torch.Tensor) -> Particles:
    """Two cell-ordered sets as one in cell order, ``a``'s particles of a cell before ``b``'s."""
    order = torch.sort(torch.cat([a_key, b_key]), stable=True).indices
    return Particles.cat(a, b).take(order)


def uniform_offset(gen: torch.Generator, device) -> torch.Tensor:
    """The one random number of a systematic draw: (1,) float64, uniform in [0, 1).

    One element rather than a 0-d tensor: a compiled step checks a 0-d input by reading
    its value (``torch.compile`` guards it against NaN), a read-back on a GPU."""
    return torch.rand((1,), generator=gen, device=device, dtype=torch.float64)


def systematic_indices(weight: torch.Tensor, count: int, offset: torch.Tensor) -> torch.Tensor:
    """``count`` indices drawn in proportion to ``weight`` with one uniform ``offset``
    (:func:`uniform_offset`): draw j falls at ``(offset + j) * total / count`` on the
    cumulative weights and picks the entry whose interval holds it.

    In one linear pass rather than a binary search per draw (``searchsorted``, 56 ms
    against 40 ms eager and 8 ms compiled on one thread for 1.1 M weights and 1 M draws,
    ``benchmarks/bench_grid_kernels.py``): entry i receives the draws from
    ``reached[i - 1]`` to ``reached[i]``, where ``reached[i]`` counts the draws below its
    cumulative weight; each entry writes its index at its first draw, and a running
    maximum fills the draws in between (an entry with no draw is overwritten by the next
    one, which starts at the same draw and has a larger index).
    """
    n = weight.shape[0]
    cum = torch.cumsum(weight.double(), dim=0)
    # an all-zero weight gives every draw to the last entry (as a binary search would)
    spacing = (cum[-1] / count).clamp_min(1e-300)
    reached = torch.ceil(cum / spacing - offset).clamp_(0, count).long()
    first = torch.cat([torch.zeros_like(reached[:1]), reached[:-1]])
    # entries whose first draw would be past the last one write into a spare slot
    marks = torch.zeros(count + 1, dtype=torch.long, device=weight.device)
    marks.scatter_reduce_(0, first, torch.arange(n, device=weight.device), reduce="amax")
    return torch.cummax(marks[:count], dim=0).values


@dataclass
class BirthDraws:
    """The random numbers of one birth, drawn (:meth:`draw`) before the step's arithmetic
    so that it holds no generator (a compiled step cannot take one)."""

    offset: torch.Tensor  # (1,) float64: the systematic draw over cells
    jitter: torch.Tensor  # (B, 2) uniform: the position inside the cell
    velocity: torch.Tensor  # (B, 2) uniform: speed (as its square) and heading
    # with a velocity prior only (``birth_velocity_share`` > 0), else None:
    prior_noise: torch.Tensor | None = None  # (B, 2) standard normal: spread around the prior
    informed: torch.Tensor | None = None  # (B,) uniform: which newborns take the prior

    def __len__(self) -> int:
        return self.jitter.shape[0]

    @classmethod
    def draw(cls, count: int, gen: torch.Generator, device, prior: bool = False) -> BirthDraws:
        if count <= 0:
            return cls(torch.zeros((1,), device=device, dtype=torch.float64),
                       torch.zeros((0, 2), device=device), torch.zeros((0, 2), device=device))
        # in the order the draws are used, so that the stream is that of drawing them in place
        offset = uniform_offset(gen, device)
        jitter = torch.rand((count, 2), generator=gen, device=device)
        velocity = torch.rand((count, 2), generator=gen, device=device)
        if not prior:
            return cls(offset, jitter, velocity)
        noise = torch.randn((count, 2), generator=gen, device=device)
        return cls(offset, jitter, velocity, noise, torch.rand((count,), generator=gen, device=device))


def birth(
    birth_mass: torch.Tensor,  # (n, n) dynamic mass to give to newborn particles
    evidence: torch.Tensor,  # (n, n) bool: cells where the new occupancy is evidence of motion
    n: int,
    resolution_m: float,
    origin_m: torch.Tensor,  # (2,) local x, y of the grid's corner (cell [0, 0]'s lower left)
    cfg: FilterConfig,
    draws: BirthDraws,
    prior: tuple[torch.Tensor, torch.Tensor] | None = None,
) -> tuple[Particles, torch.Tensor]:
    """``len(draws)`` newborn particles spread over cells in proportion to ``birth_mass``,
    in cell order, and the (B,) flat cell of each.

    ``prior``: ((2, n, n) velocity, (n, n) mask) of a confirmed velocity around each cell;
    where the mask holds, ``cfg.birth_velocity_share`` of the newborns start near it
    (``draws`` must then carry ``prior_noise`` and ``informed``).
    """
    device = birth_mass.device
    count = len(draws)
    flat_mass = birth_mass.reshape(-1)
    # summed in float64, as the CPU step sums it in order: the same newborn weight
    total = flat_mass.double().sum().float()
    if count <= 0:
        return Particles.empty(0, device), torch.zeros((0,), dtype=torch.long, device=device)
    # drawn even when there is no birth mass (they then weigh nothing): testing the total
    # on the host would synchronise a GPU every step
    cell = systematic_indices(flat_mass, count, draws.offset)
    row = torch.div(cell, n, rounding_mode="floor")
    col = cell - row * n
    jitter = draws.jitter
    xy = torch.stack([origin_m[0] + (col.float() + jitter[:, 0]) * resolution_m,
                      origin_m[1] + (row.float() + jitter[:, 1]) * resolution_m], dim=1)
    # uniform over the disc of radius birth_speed_mps: a prior peaked at zero (a Gaussian)
    # biases every estimate on an extended object towards standing still
    u = draws.velocity
    speed = cfg.birth_speed_mps * torch.sqrt(u[:, 0])
    angle = u[:, 1] * (2 * torch.pi)
    v = torch.stack([speed * torch.cos(angle), speed * torch.sin(angle)], dim=1)
    if prior is not None:
        prior_v, has = prior
        near = prior_v.reshape(2, -1).index_select(1, cell).T
        near = near + cfg.birth_velocity_noise_mps * draws.prior_noise
        # the rest stay uniform: a second agent next to the first, or a wrong prior, must
        # still be found
        informed = gather(has, cell) & (draws.informed < cfg.birth_velocity_share)
        v = torch.where(informed[:, None], _clip_speed(near, cfg.max_speed_mps), v)
    w = (total / count).expand(count).clone()
    return Particles(xy, v, w, torch.zeros((count,), device=device), gather(evidence, cell)), cell
