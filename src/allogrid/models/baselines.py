"""Training-free baselines, registered and evaluated like the networks.

* ``persistence``: the last input frame, repeated (the usual floor for grid prediction).
* ``cv``: constant velocity. Each channel of the last frame is translated, step after step,
  by the displacement that best aligns the last two input frames (phase correlation). In the
  allo-centric frame the static channel does not move, so this extrapolates the dominant
  motion of the dynamic channel; in the ego-centric frame it also carries the scene along the
  ego motion (translation only: rotation is not modelled).
"""

from __future__ import annotations

import torch
from torch import nn

from allogrid.models.registry import register


class _Baseline(nn.Module):
    def __init__(self, frames_in: int, frames_out: int):
        super().__init__()
        self.frames_in = frames_in
        self.frames_out = frames_out


@register("persistence", trainable=False)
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


@register("cv", trainable=False)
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
