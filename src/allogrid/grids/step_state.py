"""What one step of the grid filter carries from the last and hands to the next: the cells'
state and the step's random numbers. Both implementations of the step after the measurement
(``allogrid.grids.dogm.advance`` in torch, ``allogrid.grids.ordered.advance`` in numba) take
and return these, and the filter (``allogrid.grids.dogm.DynamicGridFilter``) holds them, so
they live apart from either.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from allogrid.grids import particles


@dataclass
class Cells:
    """The per-cell state a step carries forward: (n, n) masses and the (2, n, n) velocity."""

    static: torch.Tensor
    dynamic: torch.Tensor
    free: torch.Tensor
    velocity: torch.Tensor
    velocity_mass: torch.Tensor  # mass of the particles that voted on ``velocity``
    silent: torch.Tensor  # (n, n) bool: the last measurement said nothing there (a shadow)


@dataclass
class Draws:
    """A step's random numbers, drawn before its arithmetic (which then holds no generator)."""

    motion: torch.Tensor  # (N, 4) standard normal: prediction noise (position, velocity)
    birth: particles.BirthDraws
    resample: torch.Tensor  # (1,) float64 uniform: the systematic resampling's offset
