"""The base class of the networks: ``forward`` is inference unless an ``entry`` is named.

What a network class must offer (``allogrid check-network NAME`` checks it):

- a constructor that accepts the keyword arguments ``frames_in`` and ``frames_out`` (the
  registry passes ``sequence.frames_in`` and ``sequence.frames_out``; a constructor without
  them fails the training with ``TypeError: ... unexpected keyword argument 'frames_in'``)
  and keeps them as ``self.frames_in``/``self.frames_out``; its other keyword arguments are
  the network's keys of its ``models.<name>`` block;
- ``infer(inputs, velocity=None)``: ``(B, T >= frames_in, 3, H, W)`` floats in [0, 1] to
  ``(B, frames_out, 3, H, W)``, predicting from the last ``frames_in`` frames;
- optionally ``tiny_config`` (the smallest keyword arguments that still exercise all of it,
  for the checks), ``size_multiple``/``size_multiple_reason`` (what ``input_size`` must be a
  multiple of) and ``display_name`` (a string literal: its name in Table I and the figures;
  without one the report's own name, else the registered name).

Training methods reach a network's training entry points (PredRNN's masked rollout,
LMC-Memory's phases) through ``forward(..., entry=name)`` rather than by calling the method
directly, because DistributedDataParallel only synchronises gradients of calls that go
through the wrapped module's ``__call__``.

A network with a residual head predicts, at each step, a change added to a base frame:
``residual_base: fed`` (the frame it was fed at that step) or ``extrapolation`` (at the
output steps, the grid filter's own prediction of that frame from the last input frame and
the filter's velocity there; at the input steps still the frame fed). With
``extrapolation`` the network ``needs_velocity``: ``forward(inputs, velocity)`` takes the
filter's velocity at the last input frame, (B, 2, H, W) pixels per frame, as the
``extrapolation`` baseline does.

With ``base_spread_px`` > 0 the ``extrapolation`` base is spread with the horizon (a
Gaussian of sigma ``base_spread_px`` x k pixels at output step k,
``baselines.filter_extrapolation``): the filter's particles in a cell disagree on its
velocity, and the grid files keep only the mean.

With ``hold_static`` the change leaves the static channel alone: the prediction's P(static)
is the base's, so the network predicts the dynamic and unknown channels only. On the
allo-centric grid the static world stands still, and what changes in its channel is evidence
that grows as cells are seen again, which the inputs do not predict (docs/models.md).
"""

from __future__ import annotations

import torch
from torch import nn

# P(static)'s place among the RGB channels, as the metrics name it (docs/architecture.md, Conventions)
from allogrid.metrics.masking import STATIC as STATIC_CHANNEL
from allogrid.models.baselines import check_spread_px
from allogrid.models.registry import RESIDUAL_BASES


class Network(nn.Module):
    frames_in: int
    frames_out: int
    display_name: str | None = None  # read from the class's source by the report (allogrid.report.paper)
    residual: bool = False
    residual_base: str = "fed"
    hold_static: bool = False
    base_spread_px: float = 0.0

    def set_residual(self, residual: bool, residual_base: str, hold_static: bool = False,
                     base_spread_px: float = 0.0) -> None:
        base_spread_px = check_spread_px(base_spread_px, "base_spread_px")
        if base_spread_px > 0 and not (residual and residual_base == "extrapolation"):
            raise ValueError(f"base_spread_px: {base_spread_px} needs residual: true and residual_base: extrapolation "
                             "(it spreads the filter's extrapolation, the base of the residual head)")
        if residual_base not in RESIDUAL_BASES:
            raise ValueError(f"residual_base must be one of {list(RESIDUAL_BASES)}, got {residual_base!r}")
        if residual_base != "fed" and not residual:
            raise ValueError(f"residual_base: {residual_base} needs residual: true (it is the base of the residual head)")
        if hold_static and not residual:
            raise ValueError("hold_static: true needs residual: true (it holds the static channel of the residual "
                             "head's base)")
        self.residual, self.residual_base, self.hold_static = residual, residual_base, bool(hold_static)
        self.base_spread_px = base_spread_px

    def change(self, delta: torch.Tensor, patch: int = 1) -> torch.Tensor:
        """The residual head's change ``delta`` (..., C p^2, h, w), in image space or, with
        ``patch`` > 1, in ``pixel_unshuffle``'s patch space (channel c's p^2 sub-cells are
        contiguous), with the static channel's part zeroed when ``hold_static``."""
        if not self.hold_static:
            return delta
        per_channel = patch * patch
        keep = torch.ones(delta.shape[-3] // per_channel, device=delta.device, dtype=delta.dtype)
        keep[STATIC_CHANNEL] = 0
        return delta * keep.repeat_interleave(per_channel)[:, None, None]

    # the image side must be a multiple of this (patches, strided encoders); a network
    # that needs one says why, so that a wrong input_size is refused before training
    size_multiple: int = 1
    size_multiple_reason: str = ""

    @property
    def needs_velocity(self) -> bool:
        return self.residual_base == "extrapolation"

    def check_velocity(self, velocity: torch.Tensor | None) -> torch.Tensor:
        if velocity is None:
            raise ValueError(f"{type(self).__name__} with residual_base: extrapolation needs "
                             "the filter's velocity at the last input frame (B, 2, H, W)")
        return velocity

    def forward(self, inputs: torch.Tensor, velocity: torch.Tensor | None = None, *, entry: str | None = None,
                **kwargs):
        if entry is None:
            return self.infer(inputs, velocity)
        return getattr(self, entry)(inputs, velocity=velocity, **kwargs)

    def infer(self, inputs: torch.Tensor, velocity: torch.Tensor | None = None) -> torch.Tensor:
        raise NotImplementedError  # (B, Tin, 3, H, W) -> (B, Tout, 3, H, W)

    def output_bases(self, frames: torch.Tensor, velocity: torch.Tensor | None) -> torch.Tensor | None:
        """The residual head's base at the output steps, (B, frames_out, C, H, W), from the last
        input frame of ``frames`` (B, T >= frames_in, C, H, W); ``None`` where the base is the
        frame fed."""
        if self.residual_base != "extrapolation":
            return None
        velocity = self.check_velocity(velocity)
        from allogrid.models.baselines import filter_extrapolation

        last = frames[:, self.frames_in - 1]
        with torch.no_grad():
            return filter_extrapolation(last.detach().float(), velocity.float(), self.frames_out,
                                        self.base_spread_px).to(last.dtype)
