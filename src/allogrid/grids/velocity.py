"""The filter's per-cell velocity, rendered into a view's image axes and stored compactly.

The filter keeps, per cell, the mean velocity of its confirmed particles (``velocity``,
world axes: x east, y north, m/s) and the mass of those particles (``velocity_mass``,
zero where none voted; ``allogrid.grids.dogm``). A view samples it at its pixel centres
and rotates it into the image's own axes:

- channel 0, ``v_col``: along increasing column (to the right of the image), m/s;
- channel 1, ``v_row``: along increasing row (down the image, i.e. backwards), m/s.

That is the optical-flow convention, so a cell's displacement over ``dt`` seconds is
``(v_col, v_row) * dt / resolution`` pixels. The velocity is over the ground (world
frame), also in the ego view: a parked car has zero velocity there even though the ego's
own motion moves it across the image.

Sampling is weighted by ``velocity_mass``: a bilinear sample of the mean velocity itself
would average a moving cell with its neighbours that have no estimate (stored as zero)
and shrink the speed at every agent's edge; ``sample(v m) / sample(m)`` is the mean over
the voting mass instead, and zero where no mass voted.

Stored as float16 (``DTYPE``): 2 bytes per component, a relative precision of 2^-11
(under 0.01 m/s below 20 m/s, the filter's speed cap), no scale factor to carry and no
clipping at any speed; see docs/grids.md for the sizes measured against int8.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from allogrid.grids import views
from allogrid.grids.views import ViewSpec

DTYPE = np.float16
CHANNELS = ("v_col", "v_row")
EPS = 1e-6


def world_to_image(vx: torch.Tensor, vy: torch.Tensor, yaw_rad: float) -> torch.Tensor:
    """(2, ...) image-axes velocity (v_col, v_row) of world velocities in a view heading ``yaw_rad``.

    The view's forward axis is (cos yaw, sin yaw) and its left axis (-sin yaw, cos yaw);
    the image's columns run to the right (minus left) and its rows backwards (minus forward).
    """
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    forward = c * vx + s * vy
    left = -s * vx + c * vy
    return torch.stack([-left, -forward])


def velocity_layers(filt) -> tuple[torch.Tensor, ...]:
    """Three (n, n) layers a view samples for the velocity: ``v m`` (two components), ``m``."""
    m = filt.velocity_mass
    return filt.velocity[0] * m, filt.velocity[1] * m, m


def velocity_from_samples(out: torch.Tensor, yaw_rad: float) -> torch.Tensor:
    """(2, H, W) image-axes velocity from the (3, H, W) samples of :func:`velocity_layers`
    in a view heading ``yaw_rad``."""
    # no host test of where the mass is zero: a division by a floor keeps it zero there
    v = out[:2] / out[2].clamp_min(EPS)
    v = torch.where(out[2] > EPS, v, torch.zeros_like(v))
    return world_to_image(v[0], v[1], yaw_rad)


def render_velocity(filt, spec: ViewSpec, pose_xyyaw, mode: str = "bilinear") -> torch.Tensor:
    """(2, H, W) float32 velocity (v_col, v_row) [m/s] of a view of the filter's state."""
    (out,) = views.sample_views(filt, torch.stack(velocity_layers(filt)), [(spec, pose_xyyaw)], mode)
    return velocity_from_samples(out, float(pose_xyyaw[2]))


def encode(v: torch.Tensor, image_u8: np.ndarray) -> np.ndarray:
    """Velocity (2, H, W) as stored: float16 on the host, zero where the stored image
    ``image_u8`` (3, H, W) shows no dynamic occupancy.

    The voters' mass in a cell can exceed its dynamic mass by resampling noise, so without
    this a few pixels would carry a velocity and nothing for it to move.
    """
    out = v.to(torch.float16).cpu().numpy()
    out[:, image_u8[views.DYNAMIC] == 0] = 0
    return out
