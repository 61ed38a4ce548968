"""Training-free baselines, registered and evaluated like the networks.

* ``persistence``: the last input frame, repeated (the usual floor for grid prediction).
* ``cv``: constant velocity. Each channel of the last frame is translated, step after step,
  by the displacement that best aligns the last two input frames (phase correlation). In the
  allo-centric frame the static channel does not move, so this extrapolates the dominant
  motion of the dynamic channel; in the ego-centric frame it also carries the scene along the
  ego motion (translation only: rotation is not modelled).
* ``extrapolation``: the grid filter's own prediction (the way a CMCDOT-style grid is
  projected forward for collision-risk estimation). The dynamic channel of the last frame
  moves cell by cell along the filter's velocity estimate of that frame (the sequences
  stage's ``test_last_input_velocity_<size>.npy``), each agent on its own at constant velocity; static
  and unknown are held, as persistence holds them. Velocities are over the ground, so in
  the ego-centric frame the ego's own motion is not modelled (as persistence does not).
* ``extrapolation_spread``: the same projection, each step's moved mass blurred by a
  Gaussian whose sigma grows linearly with the horizon (``evaluate.extrapolation_spread_px``
  pixels a step): the uncertainty of the filter's own prediction, which the grid files
  keep only as a mean velocity per cell. It is the base the default networks' residual
  head adds its change to on the allo grid (``base_spread_px``), so Table I shows what the
  networks add to it.

* ``ego_persistence``: an oracle, given the future ego poses. On the ego grid the last input
  frame is moved to each future ego pose (the world held still, seen from where the ego will
  be), the cells coming into view unknown (R = 1, G = B = 0). It is how much of persistence's
  ego-grid error is the ego's own motion alone. On the allo grid the frame does not move, and
  it is persistence, value for value.

Baselines that read the velocity set ``needs_velocity``; ``forward`` then takes it as a
second argument, (B, 2, H, W) pixels per frame (v_col, v_row) at the last input frame.
Those that also predict a velocity field (the two extrapolations: each moved mass keeps its
velocity) set ``predicts_velocity`` and have ``velocity_field(inputs, velocity)``
(:func:`extrapolated_velocity`), which the velocity end-point error scores.
Baselines that read the ego motion set ``needs_poses``; ``forward`` then takes
``ego_motion``, (B, frames_out, 3): each future ego pose in the last input frame's view
(:func:`ego_motion_px`).
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from allogrid.models.registry import register_model


class _Baseline(nn.Module):
    needs_velocity = False
    needs_poses = False
    predicts_velocity = False

    def __init__(self, frames_in: int, frames_out: int):
        super().__init__()
        self.frames_in = frames_in
        self.frames_out = frames_out


@register_model("persistence", trainable=False)
class Persistence(_Baseline):
    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        last = inputs[:, -1:]  # (B, 1, C, H, W)
        return last.expand(-1, self.frames_out, -1, -1, -1).contiguous()


def phase_correlation_shift(prev: torch.Tensor, last: torch.Tensor, max_shift: int) -> torch.Tensor:
    """Integer (dy, dx) per image such that ``last(y, x) ~ prev(y - dy, x - dx)``.

    prev, last: (N, H, W) float. Returns (N, 2) long. Images with (almost) nothing in them
    get a zero shift, so an empty channel stays where it is.
    """
    n, h, w = last.shape
    fa = torch.fft.rfft2(prev.float())
    fb = torch.fft.rfft2(last.float())
    cross = fb * fa.conj()
    corr = torch.fft.irfft2(cross / (cross.abs() + 1e-6), s=(h, w))  # (N, H, W)
    # signed displacement of every correlation cell, to forbid implausible jumps
    dy = torch.fft.fftfreq(h, 1.0 / h).round().long()
    dx = torch.fft.fftfreq(w, 1.0 / w).round().long()
    allowed = (dy.abs()[:, None] <= max_shift) & (dx.abs()[None, :] <= max_shift)
    corr = corr.masked_fill(~allowed, float("-inf"))
    flat = corr.reshape(n, -1).argmax(dim=1)
    shift = torch.stack([dy[flat // w], dx[flat % w]], dim=1)
    empty = (prev.flatten(1).sum(1) < 1e-3) | (last.flatten(1).sum(1) < 1e-3)
    return shift.masked_fill(empty[:, None], 0)


def translate(images: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
    """Move (N, H, W) images by integer (N, 2) (dy, dx) pixels, zeros coming in."""
    n, h, w = images.shape
    ys = torch.arange(h, device=images.device)[None, :, None] - shift[:, 0, None, None]
    xs = torch.arange(w, device=images.device)[None, None, :] - shift[:, 1, None, None]
    inside = (ys >= 0) & (ys < h) & (xs >= 0) & (xs < w)
    flat = ys.clamp(0, h - 1) * w + xs.clamp(0, w - 1)  # (N, H, W) source index
    out = images.reshape(n, -1).gather(1, flat.reshape(n, -1)).reshape(n, h, w)
    return out * inside


@register_model("cv", trainable=False)
class ConstantVelocity(_Baseline):
    def __init__(self, frames_in: int, frames_out: int, max_shift: int = 8):
        super().__init__(frames_in, frames_out)
        self.max_shift = max_shift

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        b, t, c, h, w = inputs.shape
        if t < 2:
            return inputs[:, -1:].expand(-1, self.frames_out, -1, -1, -1).contiguous()
        prev = inputs[:, -2].reshape(b * c, h, w)
        last = inputs[:, -1].reshape(b * c, h, w)
        step = phase_correlation_shift(prev, last, self.max_shift)  # (B*C, 2)
        k = torch.arange(1, self.frames_out + 1, device=inputs.device)
        shifts = (k[:, None, None] * step[None]).reshape(-1, 2)  # (Tout*B*C, 2)
        frames = last[None].expand(self.frames_out, -1, -1, -1).reshape(-1, h, w)
        out = translate(frames, shifts).reshape(self.frames_out, b, c, h, w)
        # unknown cells that the motion uncovers are not known to be free: keep R as it was
        out[:, :, 0] = inputs[:, -1, 0]
        return out.transpose(0, 1).contiguous()


def splat(images: torch.Tensor, flow: torch.Tensor) -> torch.Tensor:
    """Forward bilinear splatting: each pixel's value of (N, H, W) ``images`` moves by its own
    (N, 2, H, W) ``flow`` = (d_col, d_row) pixels and is shared among the four pixels around
    where it lands, in proportion to its overlap with them.

    Forward rather than backward: the velocity is known where the mass is now, not where it
    goes, and every source pixel hands out weights summing to one, so the mass is conserved
    (what lands outside the frame leaves it). Backward warping would sample the source at
    ``x - v(x)``, with the velocity of the destination, where there is none yet: an agent
    would stay behind, and two agents crossing one cell could both be drawn twice.
    """
    n, h, w = images.shape
    rows = torch.arange(h, device=images.device, dtype=flow.dtype)[None, :, None]
    cols = torch.arange(w, device=images.device, dtype=flow.dtype)[None, None, :]
    x = cols + flow[:, 0]
    y = rows + flow[:, 1]
    x0, y0 = torch.floor(x), torch.floor(y)
    fx, fy = x - x0, y - y0
    out = torch.zeros(n * h * w, device=images.device, dtype=images.dtype)
    base = (torch.arange(n, device=images.device) * (h * w))[:, None, None]
    for dx, dy, wgt in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)),
                        (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
        xi, yi = (x0 + dx).long(), (y0 + dy).long()
        inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
        index = base + yi.clamp(0, h - 1) * w + xi.clamp(0, w - 1)
        out.index_add_(0, index.reshape(-1), (images * wgt * inside).reshape(-1).to(images.dtype))
    return out.view(n, h, w)


def check_spread_px(value: float, name: str) -> float:
    """``value`` as a spread (pixels of sigma a step), refused with ``name`` unless finite and >= 0."""
    if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a finite number >= 0 (pixels of sigma a step), got {value!r}")
    return float(value)


def spread(moved: torch.Tensor, spread_px: float) -> torch.Tensor:
    """(B, steps, H, W) with step k blurred by a Gaussian of sigma = ``spread_px`` x k pixels.

    The kernels are normalised, so a step's mass is kept except what the blur carries out
    of the frame. Each step is one channel of a grouped convolution, separable (rows, then
    columns), the kernels of the nearer steps padded with zeros to the widest one's size.
    """
    if spread_px <= 0:
        return moved
    steps = moved.shape[1]
    sigma = spread_px * torch.arange(1, steps + 1, dtype=torch.float64)
    radius = int(math.ceil(3 * float(sigma[-1])))
    x = torch.arange(-radius, radius + 1, dtype=torch.float64)
    kernels = torch.exp(-0.5 * (x[None, :] / sigma[:, None]) ** 2)
    kernels = (kernels / kernels.sum(1, keepdim=True)).to(moved.device, moved.dtype)  # (steps, 2r + 1)
    out = F.conv2d(F.pad(moved, (radius, radius, 0, 0)), kernels[:, None, None, :], groups=steps)
    return F.conv2d(F.pad(out, (0, 0, radius, radius)), kernels[:, None, :, None], groups=steps)


def filter_extrapolation(last: torch.Tensor, velocity: torch.Tensor, steps: int, spread_px: float = 0.0) -> torch.Tensor:
    """The filter's prediction of the next ``steps`` frames from the ``last`` one.

    last (B, C, H, W) in [0, 1]; velocity (B, 2, H, W) pixels per frame (v_col, v_row).
    Returns (B, steps, C, H, W): step k moves the dynamic channel (G) of ``last`` by k times
    each cell's displacement (forward splatting, mass conserved), static and unknown held.
    Also the base of the networks' residual head with ``residual_base: extrapolation``.

    ``spread_px`` > 0 then blurs step k's moved mass by a Gaussian of sigma ``spread_px`` x k
    pixels (:func:`spread`): the grid files keep each cell's mean velocity, while the
    filter's particles there disagree on it, so what they predict spreads with the horizon
    (``allogrid extrapolation-spread`` measures what that is worth; the networks'
    ``base_spread_px``). 0, the default and the baseline's, is the sharp projection.
    """
    b, c, h, w = last.shape
    if velocity.shape != (b, 2, h, w):
        raise ValueError(f"velocity must be (B, 2, H, W) = {(b, 2, h, w)}, got {tuple(velocity.shape)}")
    k = torch.arange(1, steps + 1, device=last.device, dtype=velocity.dtype)
    # every horizon at once: step k moves each cell by k times its per-frame displacement
    flows = (k[None, :, None, None, None] * velocity[:, None]).reshape(b * steps, 2, h, w)
    dynamic = last[:, None, 1].expand(-1, steps, -1, -1).reshape(b * steps, h, w)
    moved = spread(splat(dynamic.float(), flows.float()).view(b, steps, h, w), spread_px)
    out = last[:, None].expand(-1, steps, -1, -1, -1).clone()
    # agents converging on one cell may sum past one; a probability cannot
    out[:, :, 1] = moved.clamp(max=1.0).to(out.dtype)
    return out


# Below half a step of the uint8 grids (the frames the sequences stage stores) a cell holds
# no dynamic mass a stored prediction could show, so it is given no velocity either.
MIN_MOVED_MASS = 0.5 / 255


def extrapolated_velocity(last: torch.Tensor, velocity: torch.Tensor, steps: int,
                          spread_px: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
    """The velocity field that :func:`filter_extrapolation` predicts with its frames, and where it has one.

    last (B, C, H, W), velocity (B, 2, H, W) pixels per frame, as there. Each cell's dynamic
    mass moves at constant velocity, so at step k a cell holds the mass that landed there and
    the velocity it carries: the splat of mass x velocity over the splat of the mass, with
    the same weights (and, with ``spread_px``, the same blur) as the predicted G. Only the
    mass of the cells with an estimate counts (velocity not (0, 0): the grid files store no
    estimate as zero, and averaging those in as standing still would shrink every agent's
    speed towards its edges, as ``sequences.resize.resize_velocity`` avoids). Returns the
    (B, steps, 2, H, W) velocity, pixels per frame (0 where there is none), and (B, steps,
    H, W) bool: the cells where the moved mass with an estimate is at least ``MIN_MOVED_MASS``.
    """
    b, _, h, w = last.shape
    if velocity.shape != (b, 2, h, w):
        raise ValueError(f"velocity must be (B, 2, H, W) = {(b, 2, h, w)}, got {tuple(velocity.shape)}")
    velocity = velocity.float()
    k = torch.arange(1, steps + 1, device=last.device, dtype=torch.float32)
    flows = (k[None, :, None, None, None] * velocity[:, None])  # (B, steps, 2, H, W)
    mass = last[:, 1].float() * (velocity != 0).any(dim=1)
    # mass, mass x v_col, mass x v_row: three images moved by each step's one flow
    carried = torch.stack([mass, mass * velocity[:, 0], mass * velocity[:, 1]], dim=1)  # (B, 3, H, W)
    images = carried[:, :, None].expand(-1, -1, steps, -1, -1).reshape(b * 3 * steps, h, w)
    moved = splat(images, flows[:, None].expand(-1, 3, -1, -1, -1, -1).reshape(b * 3 * steps, 2, h, w))
    moved = spread(moved.view(b * 3, steps, h, w), spread_px).view(b, 3, steps, h, w)
    covered = moved[:, 0] >= MIN_MOVED_MASS
    carried_velocity = moved[:, 1:].transpose(1, 2) / moved[:, 0, :, None].clamp_min(MIN_MOVED_MASS)
    return torch.where(covered[:, :, None], carried_velocity, 0.0), covered


@register_model("extrapolation", trainable=False)
class FilterExtrapolation(_Baseline):
    needs_velocity = True
    predicts_velocity = True
    spread_px = 0.0

    def forward(self, inputs: torch.Tensor, velocity: torch.Tensor) -> torch.Tensor:
        return filter_extrapolation(inputs[:, -1], velocity, self.frames_out, self.spread_px)

    def velocity_field(self, inputs: torch.Tensor, velocity: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The velocity its frames carry (:func:`extrapolated_velocity`), and where it has one."""
        return extrapolated_velocity(inputs[:, -1], velocity, self.frames_out, self.spread_px)


@register_model("extrapolation_spread", trainable=False)
class SpreadExtrapolation(FilterExtrapolation):
    def __init__(self, frames_in: int, frames_out: int, spread_px: float = 0.0):
        super().__init__(frames_in, frames_out)
        self.spread_px = check_spread_px(spread_px, "spread_px")


def ego_motion_px(poses: np.ndarray, size_m: float, size: int) -> np.ndarray:
    """Each pose after the first of (N, 1 + K, 3) global ego poses (x, y [m], yaw [rad, CCW])
    in the ego view of the first, (N, K, 3) float32: (d_col, d_row) pixels along the view's
    image axes (columns to the right, rows backwards: the ego view has the ego at its centre,
    heading up, ``size_m`` wide in ``size`` pixels) and the change of heading d_yaw [rad].

    float64 until the differences are taken: global positions are kilometres from the origin.
    """
    poses = np.asarray(poses, np.float64)
    x0, y0, yaw0 = (poses[:, :1, i] for i in range(3))
    dx, dy = poses[:, 1:, 0] - x0, poses[:, 1:, 1] - y0
    c, s = np.cos(yaw0), np.sin(yaw0)
    forward, left = c * dx + s * dy, -s * dx + c * dy
    px_per_m = size / size_m
    return np.stack([-left * px_per_m, -forward * px_per_m, poses[:, 1:, 2] - yaw0], axis=-1).astype(np.float32)


def warp_to_poses(last: torch.Tensor, ego_motion: torch.Tensor) -> torch.Tensor:
    """(B, C, H, W) frames seen from (B, K, 3) later ego poses (:func:`ego_motion_px`): (B, K, C, H, W).

    Backward sampling with an affine per step: the cell at u (image coordinates about the
    centre) of the view at the later pose is the cell at d + M(d_yaw) u of the last one, where
    d is the later pose's offset and M the rotation in image axes (row down, so a CCW turn of
    the ego turns the scene clockwise in the image). Nearest sampling: each cell keeps a
    state that was observed (bilinear would blend a static wall with the free cell beside it
    into a hedge no grid holds, and smooth the error away). Cells from outside the last frame
    have no state: R = 1, G = B = 0. A step whose motion is exactly zero is the last frame itself.
    """
    b, c, h, w = last.shape
    k = ego_motion.shape[1]
    d_col, d_row, d_yaw = ego_motion.reshape(b * k, 3).to(torch.float32).unbind(-1)
    cos, sin = torch.cos(d_yaw), torch.sin(d_yaw)
    # normalised coordinates, align_corners=False: the frame spans [-1, 1], a pixel is 2 / size
    theta = torch.stack([torch.stack([cos, sin, 2 * d_col / w], -1),
                         torch.stack([-sin, cos, 2 * d_row / h], -1)], dim=1)
    grid = F.affine_grid(theta, [b * k, c + 1, h, w], align_corners=False)
    source = torch.cat([last, torch.ones_like(last[:, :1])], dim=1).float()
    source = source[:, None].expand(-1, k, -1, -1, -1).reshape(b * k, c + 1, h, w)
    warped = F.grid_sample(source, grid, mode="nearest", padding_mode="zeros", align_corners=False)
    seen = warped[:, -1:] > 0.5
    unknown = torch.zeros_like(warped[:, :c])
    unknown[:, 0] = 1.0
    out = torch.where(seen, warped[:, :c], unknown).reshape(b, k, c, h, w).to(last.dtype)
    still = (ego_motion == 0).all(dim=-1)[:, :, None, None, None]
    return torch.where(still, last[:, None], out)


@register_model("ego_persistence", trainable=False)
class EgoMotionPersistence(_Baseline):
    needs_poses = True

    def forward(self, inputs: torch.Tensor, ego_motion: torch.Tensor) -> torch.Tensor:
        if ego_motion.shape != (inputs.shape[0], self.frames_out, 3):
            raise ValueError(f"ego_motion must be (B, frames_out, 3) = {(inputs.shape[0], self.frames_out, 3)}, "
                             f"got {tuple(ego_motion.shape)}")
        return warp_to_poses(inputs[:, -1], ego_motion)


# A baseline's options come from the evaluate section (`models` holds the networks' blocks,
# so that a network's setting never reruns a baseline): constructor key -> evaluate key
BASELINE_OPTIONS = {"extrapolation_spread": {"spread_px": "extrapolation_spread_px"}}


def baseline_config(net: str, evaluate: dict) -> dict | None:
    """The constructor keywords of baseline ``net`` from the ``evaluate`` section (None: none)."""
    options = BASELINE_OPTIONS.get(net)
    return {key: evaluate[ev_key] for key, ev_key in options.items()} if options else None
