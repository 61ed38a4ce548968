"""The paper's channel-weighted loss (Eq. 1): L = alpha * L_R + beta * (L_G + L_B)."""

from __future__ import annotations

import torch


def per_channel(kind: str, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean error of each channel: (..., C, H, W) -> (C,). kind: "l1" | "l2"."""
    diff = (pred.float() - target.float())
    err = diff.abs() if kind == "l1" else diff.square()
    return err.transpose(0, -3).flatten(1).mean(dim=1)


def channel_weighted(kind: str, pred: torch.Tensor, target: torch.Tensor, alpha: float, beta: float,
                     dynamic_weight: float = 1.0) -> torch.Tensor:
    # channels are R = unknown, G = dynamic, B = static (docs/architecture.md); alpha < beta so the
    # network spends its capacity on what is occupied rather than on what is unseen (Sec. III-C).
    # dynamic_weight = 1 is Eq. 1 exactly; above 1 it makes the sparse dynamic channel (about
    # 1 % of the cells) count in a short run (an option of the default profile, docs/models.md)
    err = per_channel(kind, pred, target)
    return alpha * err[0] + beta * (dynamic_weight * err[1] + err[2])


def occupancy_mse(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """The evaluation MSE: mean over the G and B channels only (docs/architecture.md, Conventions)."""
    return per_channel("l2", pred, target)[1:].mean()
