"""PredRNN-V2 (Wang et al., TPAMI 2022): ST-LSTM cells, zigzag memory, memory decoupling.

Frames are cut into ``patch x patch`` blocks stacked as channels (space-to-depth), which is
what makes 192 px affordable. The spatiotemporal memory ``m`` zigzags: up through the
layers within a time step, then from the top layer at ``t`` to the bottom layer at ``t+1``.
:meth:`PredRNN.rollout` is the network of the official code (one step ahead for every frame,
each input chosen by a teacher-forcing mask, Sec. 4.2 reverse scheduled sampling); the mask
schedule and the losses live in :mod:`allogrid.training.methods`.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from allogrid.models.base import Network
from allogrid.models.registry import register_model


class STLSTMCell(nn.Module):
    """Spatiotemporal LSTM with decoupled increments (TPAMI 2022, Eqs. 6 and 9)."""

    def __init__(self, in_channels: int, hidden: int, kernel: int, layer_norm: bool, forget_bias: float = 1.0):
        super().__init__()
        self.hidden = hidden
        self.forget_bias = forget_bias
        pad = kernel // 2

        def conv(cin: int, cout: int, k: int = kernel, p: int = pad) -> nn.Module:
            # no bias, as the official cell (thuml/predrnn-pytorch, OpenSTL): the forget bias
            # is the constant forget_bias, and the gate sums need no second one
            layers: list[nn.Module] = [nn.Conv2d(cin, cout, k, padding=p, bias=False)]
            if layer_norm:
                # the official code normalises over (C, H, W) with nn.LayerNorm, which fixes
                # the image size; GroupNorm(1, C) normalises over the same axes at any size
                layers.append(nn.GroupNorm(1, cout))
            return nn.Sequential(*layers)

        self.conv_x = conv(in_channels, 7 * hidden)
        self.conv_h = conv(hidden, 4 * hidden)
        self.conv_m = conv(hidden, 3 * hidden)
        self.conv_o = conv(2 * hidden, hidden)
        self.conv_last = nn.Conv2d(2 * hidden, hidden, 1, bias=False)

        self.layer_norm = layer_norm
        self.pad = pad
        # the regrouped convolutions (below); False runs the seven separate ones, the
        # reference the tests compare it with. Layer norm normalises each convolution on its
        # own, so it always takes the separate path
        self.fused = not layer_norm

    def fused_weights(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The gate convolutions regrouped by the sum they feed (same parameters, same function).

        ``i_x + i_h`` is one convolution of ``[x, h]`` with the two kernels side by side, so
        the seven convolutions' worth of gate inputs become two: ``[x, h] -> (i, f, g, o)`` and
        ``[x, m] -> (i', f', g')``. The arithmetic is the same; the separate outputs, their
        sums and their copies in the backward pass are not made (``benchmarks/bench_predrnn_openstl.py``).
        """
        n = self.hidden
        wx, wh, wm = self.conv_x[0].weight, self.conv_h[0].weight, self.conv_m[0].weight
        w_xh = torch.cat([torch.cat([wx[:3 * n], wx[6 * n:]]), wh], dim=1)  # (4n, cin + n, k, k)
        w_xm = torch.cat([wx[3 * n:6 * n], wm], dim=1)  # (3n, cin + n, k, k)
        return w_xh, w_xm

    def forward(self, x, h, c, m, weights: tuple[torch.Tensor, torch.Tensor] | None = None):
        if self.fused:
            return self._forward_fused(x, h, c, m, weights or self.fused_weights())
        i_x, f_x, g_x, i_xm, f_xm, g_xm, o_x = self.conv_x(x).chunk(7, dim=1)
        i_h, f_h, g_h, o_h = self.conv_h(h).chunk(4, dim=1)
        i_m, f_m, g_m = self.conv_m(m).chunk(3, dim=1)

        delta_c = torch.sigmoid(i_x + i_h) * torch.tanh(g_x + g_h)
        c_new = torch.sigmoid(f_x + f_h + self.forget_bias) * c + delta_c
        delta_m = torch.sigmoid(i_xm + i_m) * torch.tanh(g_xm + g_m)
        m_new = torch.sigmoid(f_xm + f_m + self.forget_bias) * m + delta_m

        mem = torch.cat([c_new, m_new], dim=1)
        o = torch.sigmoid(o_x + o_h + self.conv_o(mem))
        h_new = o * torch.tanh(self.conv_last(mem))
        return h_new, c_new, m_new, delta_c, delta_m

    def _forward_fused(self, x, h, c, m, weights):
        w_xh, w_xm = weights
        i, f, g, o_xh = F.conv2d(torch.cat([x, h], dim=1), w_xh, padding=self.pad).chunk(4, dim=1)
        i_m, f_m, g_m = F.conv2d(torch.cat([x, m], dim=1), w_xm, padding=self.pad).chunk(3, dim=1)
        delta_c = torch.sigmoid(i) * torch.tanh(g)
        c_new = torch.sigmoid(f + self.forget_bias) * c + delta_c
        delta_m = torch.sigmoid(i_m) * torch.tanh(g_m)
        m_new = torch.sigmoid(f_m + self.forget_bias) * m + delta_m
        mem = torch.cat([c_new, m_new], dim=1)
        o = torch.sigmoid(o_xh + self.conv_o(mem))
        h_new = o * torch.tanh(self.conv_last(mem))
        return h_new, c_new, m_new, delta_c, delta_m


@register_model("predrnn")
class PredRNN(Network):
    # two layers (the zigzag memory between them), patch 2 (tests)
    tiny_config = {"layers": 2, "hidden": 8, "patch": 2, "kernel": 3}

    def __init__(self, frames_in: int, frames_out: int, layers: int = 4, hidden: int = 64,
                 patch: int = 4, kernel: int = 5, layer_norm: bool = False, residual: bool = False,
                 residual_base: str = "fed", hold_static: bool = False, base_spread_px: float = 0.0,
                 channels: int = 3):
        super().__init__()
        self.frames_in, self.frames_out = frames_in, frames_out
        self.patch = patch
        self.size_multiple = patch
        self.size_multiple_reason = f"frames are cut into patch x patch = {patch} x {patch} cells"
        self.set_residual(residual, residual_base, hold_static, base_spread_px)
        patch_channels = channels * patch * patch
        self.cells = nn.ModuleList(
            STLSTMCell(patch_channels if i == 0 else hidden, hidden, kernel, layer_norm) for i in range(layers)
        )
        self.conv_last = nn.Conv2d(hidden, patch_channels, 1, bias=False)
        if residual:
            # difference learning: the head predicts the change from the frame it was fed, and
            # starts at zero, so the untrained network is persistence (docs/models.md)
            nn.init.zeros_(self.conv_last.weight)
        # shared 1x1 projection before the decoupling cosine (TPAMI 2022, Eq. 8)
        self.adapter = nn.Conv2d(hidden, hidden, 1, bias=False)

    def rollout(self, frames: torch.Tensor, mask: torch.Tensor | None, total: int | None = None,
                velocity: torch.Tensor | None = None):
        """One-step-ahead predictions of frames 1..total-1 and the decoupling loss.

        frames: (B, T, C, H, W), T >= number of frames the mask asks for as ground truth.
        mask: (B, total - 2) float, 1 = feed the true frame t, 0 = feed the prediction
        (entry t-1 decides frame t); ``None`` = true frames while there are any.
        velocity: the filter's at frame frames_in - 1 (``residual_base: extrapolation``).
        Returns (B, total - 1, C, H, W) and a scalar.
        """
        b = frames.shape[0]
        total = total or frames.shape[1]
        x = F.pixel_unshuffle(frames.flatten(0, 1), self.patch).unflatten(0, (b, -1))  # (B, T, C p^2, h, w)
        bases = self.output_bases(frames, velocity)
        if bases is not None:
            bases = F.pixel_unshuffle(bases.flatten(0, 1), self.patch).unflatten(0, (b, -1))
        first_out = self.frames_in - 1  # step t predicts frame t + 1: the outputs start here
        hidden = self.cells[0].hidden
        zeros = x.new_zeros(b, hidden, x.shape[-2], x.shape[-1])
        h = [zeros] * len(self.cells)
        c = [zeros] * len(self.cells)
        m = zeros
        preds, decouple = [], []
        x_gen = None
        weights = [cell.fused_weights() if cell.fused else None for cell in self.cells]
        for t in range(total - 1):
            if t == 0:
                net = x[:, 0]
            elif mask is None:
                net = x[:, t] if t < x.shape[1] else x_gen
            else:
                w = mask[:, t - 1, None, None, None]
                truth = x[:, t] if t < x.shape[1] else x_gen
                net = w * truth + (1 - w) * x_gen
            # the residual head's base of this step's prediction (of frame t + 1)
            base = bases[:, t - first_out] if bases is not None and t >= first_out else net
            for i, cell in enumerate(self.cells):
                h[i], c[i], m, dc, dm = cell(net if i == 0 else h[i - 1], h[i], c[i], m, weights[i])
                # one adapter call for both increments (the same 1x1 convolution)
                dc, dm = F.normalize(self.adapter(torch.cat([dc, dm])).flatten(2), dim=2).chunk(2)
                decouple.append(torch.cosine_similarity(dc, dm, dim=2).abs().mean())
            x_gen = self.conv_last(h[-1])
            if self.residual:
                x_gen = base + self.change(x_gen, self.patch)
            preds.append(x_gen)
        out = torch.stack(preds, dim=1)  # (B, total-1, C p^2, h, w)
        out = F.pixel_shuffle(out.flatten(0, 1), self.patch).unflatten(0, (b, -1))
        return out, torch.stack(decouple).mean()

    def infer(self, inputs: torch.Tensor, velocity: torch.Tensor | None = None) -> torch.Tensor:
        out, _ = self.rollout(inputs[:, -self.frames_in:], None, total=self.frames_in + self.frames_out,
                              velocity=velocity)
        return out[:, self.frames_in - 1:]
