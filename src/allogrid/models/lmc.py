"""LMC-Memory (Lee, Kim, Choi, Kim, Ro, CVPR 2021): long-term motion context memory.

A frame encoder (1/4 resolution), a stack of ConvLSTMs and a decoder predict frame by frame;
their output is conditioned on a *motion context* recalled from an external memory of
``slots`` vectors. Two 3-D conv encoders read difference frames: the motion-context encoder
sees a long clip (training phase 1, which writes the memory), the motion-matching encoder
only the inputs (phase 2 and test time, which learns to recall the same slots). The query is
decomposed per spatial cell (memory query decomposition, Sec. 3.3): every cell of the 1/16
feature map addresses the memory on its own. The phases are run by
:class:`allogrid.training.methods.LMCMethod`.
"""

from __future__ import annotations

import contextlib

import torch
import torch.nn.functional as F
from torch import nn

from allogrid.models.base import Network
from allogrid.models.convlstm import ConvLSTMCell
from allogrid.models.registry import register_model


def _motion_encoder(in_channels: int, width: int) -> nn.Sequential:
    w = [width, 2 * width, 4 * width, 4 * width, 8 * width, 8 * width]

    def conv(cin: int, cout: int) -> list[nn.Module]:
        return [nn.Conv3d(cin, cout, 3, padding=1), nn.ReLU()]

    # ceil_mode: the official pooling needs >= 8 difference frames; rounding up admits any clip
    def pool(t: int) -> nn.Module:
        return nn.MaxPool3d((t, 2, 2), stride=(t, 2, 2), ceil_mode=True)

    return nn.Sequential(
        *conv(in_channels, w[0]), pool(1),
        *conv(w[0], w[1]), pool(2),
        *conv(w[1], w[2]), *conv(w[2], w[3]), pool(2),
        *conv(w[3], w[4]), *conv(w[4], w[5]), pool(2),
        nn.AdaptiveAvgPool3d((1, None, None)),
    )


class MotionMemory(nn.Module):
    def __init__(self, channels: int, motion_width: int, slots: int, out_channels: int):
        super().__init__()
        self.context_encoder = _motion_encoder(channels, motion_width)
        self.matching_encoder = _motion_encoder(channels, motion_width)
        dim = 8 * motion_width
        self.memory = nn.Parameter(torch.randn(slots, dim))
        self.embedder = nn.Sequential(
            nn.ConvTranspose2d(dim, 4 * motion_width, 3, stride=2, padding=1, output_padding=1), nn.ReLU(),
            nn.ConvTranspose2d(4 * motion_width, out_channels, 3, stride=2, padding=1, output_padding=1), nn.ReLU(),
        )

    def forward(self, clip: torch.Tensor, phase: int) -> tuple[torch.Tensor, torch.Tensor]:
        """clip (B, T, C, H, W) -> (motion feature (B, out, H/4, W/4), addressing (B, h, w, slots))."""
        # bf16 Conv3d on CPU is pathologically slow (40 s against 0.06 s, measured): stay in fp32
        kind = clip.device.type
        with torch.autocast(kind, enabled=False) if kind in ("cpu", "cuda", "mps") else contextlib.nullcontext():
            diff = (clip[:, 1:] - clip[:, :-1]).float().transpose(1, 2)  # (B, C, T-1, H, W)
            encoder = self.context_encoder if phase == 1 else self.matching_encoder
            query = encoder(diff).squeeze(2).permute(0, 2, 3, 1)  # (B, h, w, dim)
            # phase 2 recalls what phase 1 stored and must not rewrite it (official: requires_grad=False)
            memory = self.memory if phase == 1 else self.memory.detach()
            scores = F.normalize(query, dim=-1) @ F.normalize(memory, dim=-1).T
            address = scores.softmax(dim=-1)
            recalled = (address @ memory).permute(0, 3, 1, 2)  # (B, dim, h, w)
        return self.embedder(recalled), address


@register_model("lmc")
class LMCMemory(Network):
    # the smallest configuration that still exercises every part (tests)
    tiny_config = {"layers": 1, "hidden": 8, "encoder_width": 8, "motion_width": 2, "slots": 10}

    def __init__(self, frames_in: int, frames_out: int, layers: int = 4, hidden: int = 128,
                 encoder_width: int = 64, motion_width: int = 64, slots: int = 100, residual: bool = False,
                 residual_base: str = "fed", hold_static: bool = False, base_spread_px: float = 0.0,
                 channels: int = 3):
        super().__init__()
        self.frames_in, self.frames_out = frames_in, frames_out
        self.set_residual(residual, residual_base, hold_static, base_spread_px)
        self.size_multiple = 16
        self.size_multiple_reason = "its motion encoders halve the image side four times"
        w = encoder_width
        self.encoder = nn.Sequential(
            nn.Conv2d(channels, w, 3, stride=2, padding=1), nn.ELU(),
            nn.Conv2d(w, w, 3, padding=1), nn.ELU(),
            nn.Conv2d(w, hidden, 3, stride=2, padding=1), nn.ELU(),
            nn.Conv2d(hidden, hidden, 3, padding=1), nn.ELU(),
        )
        self.cells = nn.ModuleList(ConvLSTMCell(hidden, hidden, 3) for _ in range(layers))
        self.memory = MotionMemory(channels, motion_width, slots, hidden)
        # channel attention on the recalled context, from the top cell state and the context
        self.attention = nn.Sequential(
            nn.AdaptiveAvgPool2d(1), nn.Flatten(),
            nn.Linear(2 * hidden, 16), nn.ReLU(), nn.Linear(16, hidden), nn.Sigmoid(),
        )
        self.decoder = nn.Sequential(
            nn.ConvTranspose2d(2 * hidden, hidden, 3, stride=1, padding=1), nn.ELU(),
            nn.ConvTranspose2d(hidden, w, 3, stride=2, padding=1, output_padding=1), nn.ELU(),
            nn.ConvTranspose2d(w, w, 3, stride=1, padding=1), nn.ELU(),
            nn.ConvTranspose2d(w, channels, 3, stride=2, padding=1, output_padding=1),
        )
        # linear output, as the official MovingMNIST model (its KTH model adds a sigmoid, which
        # saturates on sparse grids whose cells are mostly exactly 0; docs/models.md)
        if residual:
            # difference learning: the decoder outputs the change from the frame it was fed,
            # starting at zero, so the untrained network is persistence (docs/models.md)
            nn.init.zeros_(self.decoder[-1].weight)
            nn.init.zeros_(self.decoder[-1].bias)

    def predict(self, short: torch.Tensor, context_clip: torch.Tensor, out_len: int, phase: int,
                velocity: torch.Tensor | None = None) -> torch.Tensor:
        """short (B, Tin, C, H, W) inputs; context_clip: the long clip (phase 1) or the inputs;
        velocity: the filter's at the last input frame (``residual_base: extrapolation``)."""
        feature, _ = self.memory(context_clip, phase)
        b, tin = short.shape[:2]
        bases = self.output_bases(short, velocity)
        h_size, w_size = feature.shape[-2:]
        state = [cell.zero_state(feature, h_size, w_size) for cell in self.cells]
        outs: list[torch.Tensor] = []
        for t in range(tin + out_len - 1):
            fed = short[:, t] if t < tin else outs[-1].clamp(0.0, 1.0)
            # the residual head's base of this step's output (of frame t + 1)
            base = bases[:, len(outs)] if bases is not None and t >= tin - 1 else fed
            x = self.encoder(fed)
            for i, cell in enumerate(self.cells):
                state[i] = cell(x if i == 0 else state[i - 1][0], *state[i])
            if t >= tin - 1:
                att = self.attention(torch.cat([state[-1][1], feature], dim=1))[:, :, None, None]
                out = self.decoder(torch.cat([state[-1][0], feature * att], dim=1))
                outs.append(base + self.change(out) if self.residual else out)
        return torch.stack(outs, dim=1)

    def infer(self, inputs: torch.Tensor, velocity: torch.Tensor | None = None) -> torch.Tensor:
        short = inputs[:, -self.frames_in:]
        return self.predict(short, short, self.frames_out, phase=2, velocity=velocity)
