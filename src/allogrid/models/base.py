"""The base class of the networks: ``forward`` is inference unless an ``entry`` is named.

Training methods reach a network's training entry points (PredRNN's masked rollout,
LMC-Memory's phases) through ``forward(..., entry=name)`` rather than by calling the method
directly, because DistributedDataParallel only synchronises gradients of calls that go
through the wrapped module's ``__call__``.
"""

from __future__ import annotations

import torch
from torch import nn


class Network(nn.Module):
    frames_in: int
    frames_out: int

    def forward(self, inputs: torch.Tensor, entry: str | None = None, **kwargs):
        if entry is None:
            return self.infer(inputs)
        return getattr(self, entry)(inputs, **kwargs)

    def infer(self, inputs: torch.Tensor) -> torch.Tensor:  # (B, Tin, 3, H, W) -> (B, Tout, 3, H, W)
        raise NotImplementedError
