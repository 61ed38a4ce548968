"""LPIPS v0.1 with the AlexNet backbone (Zhang et al. 2018), in torch without torchvision.

d(x, y) = sum_l mean_hw || w_l * (f_l(x) / |f_l(x)| - f_l(y) / |f_l(y)|) ||^2 over the five
ReLU outputs of AlexNet's convolutional trunk, each unit-normalised over channels, weighted
by the 1x1 "lin" layers of v0.1. Inputs are in [-1, 1] and go through the fixed scaling
layer (the ImageNet statistics the trunk was trained with, expressed in [-1, 1]).

For occupancy grids (paper, Section V) the frame is scored with R zeroed, so that LPIPS
sees only the dynamic and static channels (``allogrid.metrics.masking.zero_unknown``).
The weights come from ``allogrid lpips-weights`` (see ``lpips_weights.py``).
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from allogrid.errors import AllogridError

# (out_channels, kernel, stride, padding, max-pool before this conv); AlexNet's trunk.
ALEX_CONVS = ((64, 11, 4, 2, False), (192, 5, 1, 2, True), (384, 3, 1, 1, True),
              (256, 3, 1, 1, False), (256, 3, 1, 1, False))
# Smallest side for which the two 3x3/2 max-pools still have an input (conv1 has stride 4).
MIN_SIDE = 32
_SHIFT = (-0.030, -0.088, -0.188)
_SCALE = (0.458, 0.448, 0.450)
_EPS = 1e-10


class LPIPS(nn.Module):
    """Maps two (N, 3, H, W) batches in [-1, 1] to (N,) distances."""

    def __init__(self) -> None:
        super().__init__()
        self.register_buffer("shift", torch.tensor(_SHIFT).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("scale", torch.tensor(_SCALE).view(1, 3, 1, 1), persistent=False)
        convs, pools, lins = [], [], []
        c_in = 3
        for c_out, k, s, p, pool in ALEX_CONVS:
            convs.append(nn.Conv2d(c_in, c_out, k, stride=s, padding=p))
            pools.append(pool)
            lins.append(nn.Conv2d(c_out, 1, 1, bias=False))
            c_in = c_out
        self.convs = nn.ModuleList(convs)
        self.lins = nn.ModuleList(lins)
        self._pools = tuple(pools)
        self.requires_grad_(False)
        self.eval()

    def features(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = (x - self.shift) / self.scale
        taps = []
        for conv, pool in zip(self.convs, self._pools, strict=True):
            if pool:
                x = nn.functional.max_pool2d(x, 3, stride=2)
            x = torch.relu(conv(x))
            taps.append(x)
        return taps

    def forward(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        if x.shape[-1] < MIN_SIDE or x.shape[-2] < MIN_SIDE:
            raise AllogridError(f"LPIPS needs images of at least {MIN_SIDE}x{MIN_SIDE} cells, got {tuple(x.shape[-2:])}")
        # one trunk pass for both images: half the kernel launches
        taps = self.features(torch.cat([x, y], dim=0))
        n = x.shape[0]
        total = x.new_zeros(n)
        for tap, lin in zip(taps, self.lins, strict=True):
            unit = tap / (tap.square().sum(dim=1, keepdim=True).sqrt() + _EPS)
            diff = (unit[:n] - unit[n:]).square()
            total = total + lin(diff).mean(dim=(-3, -2, -1))
        return total


LPIPS_FORMAT = "allogrid-lpips-alex-v0.1"  # what `allogrid lpips-weights` writes


def load_lpips(path: str | Path, device: str | torch.device = "cpu", source_sha256: str | None = None) -> LPIPS:
    """An LPIPS network with the converted weights of ``allogrid lpips-weights``.

    ``source_sha256`` (``evaluate.lpips_sha256``): the weights must have been converted from
    that archive, so that a run's LPIPS figures are the published network's.
    """
    path = Path(path)
    if not path.is_file():
        raise AllogridError(f"LPIPS weights not found: {path} (run `allogrid lpips-weights --out {path}`)")
    from allogrid import torch_files

    expected = f"the LPIPS AlexNet weights written by `allogrid lpips-weights --out {path}`"
    blob = torch_files.load_dict(path, expected, keys=("state_dict",))
    # a state dict of the right shapes but another origin (random, retrained, edited by
    # hand) would give LPIPS figures that look like the paper's metric and are not
    if blob.get("format") != LPIPS_FORMAT:
        raise AllogridError(f"{path}: format {blob.get('format')!r}, expected {LPIPS_FORMAT!r} ({expected})")
    if source_sha256 is not None and blob.get("source_sha256") != source_sha256:
        raise AllogridError(f"{path}: converted from an archive of sha256 {blob.get('source_sha256')!r}, expected "
                            f"evaluate.lpips_sha256 = {source_sha256} (rerun `allogrid lpips-weights --out {path}`)")
    # NaN weights would make every distance NaN, and the report would print it as a score
    state = torch_files.check_state_dict(blob["state_dict"], path, expected)
    net = LPIPS()
    torch_files.load_into(net, state, path, expected)
    return net.to(device)


def lpips_distance(net: LPIPS, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Per-frame LPIPS of (..., 3, H, W) frames in [0, 1] with R already zeroed."""
    lead = pred.shape[:-3]
    x = pred.reshape(-1, *pred.shape[-3:]) * 2 - 1
    y = target.reshape(-1, *target.shape[-3:]) * 2 - 1
    return net(x, y).reshape(lead)
