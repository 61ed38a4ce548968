"""PredNet (Lotter, Kreiman, Cox, ICLR 2017): predictive coding with stacked ConvLSTMs.

Each layer i holds a representation R_l (a ConvLSTM), a prediction Ahat_l of its input A_l,
and an error E_l = [ReLU(A_l - Ahat_l), ReLU(Ahat_l - A_l)] that becomes the next layer's
input (Sec. 2, Algorithm 1). Top-down first (R from the errors of t-1 and the upsampled R of
the layer above), then bottom-up. Ahat_0(t) is the prediction of frame t from frames < t.
Past the inputs the network runs in the original code's extrapolation mode: its own
prediction is fed back as the next frame.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from allogrid.models.base import Network
from allogrid.models.convlstm import ConvLSTMCell
from allogrid.models.registry import register_model


@register_model("prednet")
class PredNet(Network):
    tiny_config = {"channels": [8]}  # one level: every unit type, seconds to train (tests)

    def __init__(self, frames_in: int, frames_out: int, channels: tuple[int, ...] | list[int] = (48, 96, 192),
                 kernel: int = 3, output: str = "linear", residual: bool = False, residual_base: str = "fed",
                 hold_static: bool = False, base_spread_px: float = 0.0, image_channels: int = 3):
        super().__init__()
        if output not in ("linear", "sigmoid", "satlu"):
            raise ValueError(f"PredNet output must be linear, sigmoid or satlu, got {output!r}")
        if residual and output != "linear":
            # a change added to the last frame is signed: a SatLU or sigmoid of it makes no sense
            raise ValueError(f"PredNet residual output needs output: linear, got {output!r}")
        self.output = output
        self.set_residual(residual, residual_base, hold_static, base_spread_px)
        self.frames_in, self.frames_out = frames_in, frames_out
        stack = [image_channels, *channels]  # A_l and R_l widths, equal as in the original
        self.stack = stack
        n = len(stack)
        pad = kernel // 2
        self.r_cells = nn.ModuleList(
            ConvLSTMCell(2 * stack[i] + (stack[i + 1] if i < n - 1 else 0), stack[i], kernel) for i in range(n)
        )
        self.ahat = nn.ModuleList(nn.Conv2d(stack[i], stack[i], kernel, padding=pad) for i in range(n))
        self.a_conv = nn.ModuleList(nn.Conv2d(2 * stack[i - 1], stack[i], kernel, padding=pad) for i in range(1, n))
        if residual:
            # difference learning: Ahat_0 is the last frame fed plus a change that starts at
            # zero, so the untrained network is persistence (docs/models.md)
            nn.init.zeros_(self.ahat[0].weight)
            nn.init.zeros_(self.ahat[0].bias)

    def _pixels(self, x: torch.Tensor) -> torch.Tensor:
        if self.output == "satlu":
            return F.relu(x).clamp(max=1.0)  # the original: ReLU saturated at the pixel maximum
        if self.output == "sigmoid":
            return torch.sigmoid(x)
        # linear (default): on sparse grids most targets are exactly 0, so the loss drives a
        # SatLU below 0, where its gradient vanishes for good, and a sigmoid into saturation;
        # a linear output keeps learning (measured, docs/models.md). Clamped for feedback.
        return x

    def rollout(self, frames: torch.Tensor, extrap_start: int, total: int | None = None,
                velocity: torch.Tensor | None = None) -> torch.Tensor:
        """Ahat_0(t) for t = 0..total-1, shape (B, total, C, H, W).

        frames (B, T, C, H, W); from ``extrap_start`` on (and past T) the input frame is the
        network's own prediction, so E_0 is zero there and the loss compares Ahat_0 with the
        true frame instead (the original's extrapolation fine-tuning). velocity: the filter's
        at frame frames_in - 1 (``residual_base: extrapolation``).
        """
        b, _, _, height, width = frames.shape
        total = total or frames.shape[1]
        bases = self.output_bases(frames, velocity)
        n = len(self.stack)
        sizes = [(height >> i, width >> i) for i in range(n)]
        r = [frames.new_zeros(b, self.stack[i], *sizes[i]) for i in range(n)]
        c = [frames.new_zeros(b, self.stack[i], *sizes[i]) for i in range(n)]
        e = [frames.new_zeros(b, 2 * self.stack[i], *sizes[i]) for i in range(n)]
        preds = []
        fed = frames.new_zeros(b, self.stack[0], height, width)  # the frame A_0 of step t - 1
        for t in range(total):
            # the residual head's base of this step's prediction (of frame t)
            base = bases[:, t - self.frames_in] if bases is not None and t >= self.frames_in else fed
            for i in reversed(range(n)):
                parts = [e[i]]
                if i < n - 1:
                    parts.append(F.interpolate(r[i + 1], size=sizes[i], mode="nearest"))
                r[i], c[i] = self.r_cells[i](torch.cat(parts, dim=1), r[i], c[i])
            for i in range(n):
                ahat = self.ahat[i](r[i])
                if i == 0:
                    if self.residual:
                        ahat = base + self.change(ahat)
                    else:
                        ahat = self._pixels(ahat)
                    preds.append(ahat)
                    a = frames[:, t] if t < min(extrap_start, frames.shape[1]) else ahat.clamp(0.0, 1.0)
                    fed = a
                else:
                    ahat = F.relu(ahat)
                e[i] = torch.cat([F.relu(a - ahat), F.relu(ahat - a)], dim=1)
                if i < n - 1:
                    a = F.max_pool2d(F.relu(self.a_conv[i](e[i])), 2)
        return torch.stack(preds, dim=1)

    def infer(self, inputs: torch.Tensor, velocity: torch.Tensor | None = None) -> torch.Tensor:
        preds = self.rollout(inputs[:, -self.frames_in:], self.frames_in, total=self.frames_in + self.frames_out,
                             velocity=velocity)
        return preds[:, self.frames_in:]
