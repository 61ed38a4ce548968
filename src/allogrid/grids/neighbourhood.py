"""The confirmed velocity around each cell: the prior of the particles born there.

A moving agent keeps creating new occupancy at its front (road it drives onto) and in its
own cells as they come into view. Particles born there with a velocity drawn uniformly
from the speed disc are mostly wrong; while the agent is seen, hits weed them out, but
once it is hidden nothing does, and their mass scatters off the agent in a few steps.
The agent's cells just behind the new occupancy usually already hold particles whose
velocity has been confirmed for several steps (the cell velocity, ``velocity_mass`` its
voters' mass), so that velocity, averaged over a square of cells around each cell and
weighted by the voters' mass, is the natural guess for a newborn there.

The square's sum is taken with running sums along each axis (two ``cumsum`` and a
difference per axis), so its cost does not grow with the radius (at 0.1 m a 1.5 m radius
is 31 x 31 cells).
"""

from __future__ import annotations

import torch

# round-off of the running sums: a pooled voter mass below this is no voter at all
MIN_MASS = 1e-3


def box_sum(a: torch.Tensor, radius: int) -> torch.Tensor:
    """Sum of ``a`` over the (2 radius + 1)^2 square around each cell of its last two axes
    (cells beyond the edge count as zero)."""
    if radius <= 0:
        return a
    for dim in (-1, -2):
        n = a.shape[dim]
        pad = [0, 0] * (-dim - 1) + [radius + 1, radius]
        c = torch.nn.functional.pad(a, pad).cumsum(dim)
        a = c.narrow(dim, 2 * radius + 1, n) - c.narrow(dim, 0, n)
    return a


def confirmed_velocity(velocity: torch.Tensor, velocity_mass: torch.Tensor,
                       radius: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(2, n, n) voter-weighted mean velocity of the square around each cell, and the
    (n, n) mask of cells where that square holds voters."""
    m = velocity_mass.clamp_min(0.0)
    summed = box_sum(torch.cat([velocity * m, m[None]]), radius)
    mass = summed[2]
    has = mass > MIN_MASS
    return summed[:2] / mass.clamp_min(MIN_MASS), has
