"""Frames, masks and velocities of a window at a network's input size."""

from __future__ import annotations

import numpy as np


def resize_frames(frames_u8: np.ndarray, size: int) -> np.ndarray:
    """(N, T, C, H, W) uint8 -> (N, T, C, size, size) uint8, area-averaged when shrinking.

    Area averaging keeps probabilities meaningful (a 4x4 block's mean occupancy) where
    nearest-neighbour sampling would drop thin structure such as poles and walls.
    """
    import torch
    import torch.nn.functional as F

    n, t, c, h, w = frames_u8.shape
    if (h, w) == (size, size):
        return np.ascontiguousarray(frames_u8)
    x = torch.from_numpy(np.ascontiguousarray(frames_u8)).reshape(n * t, c, h, w).float()
    mode = "area" if size <= min(h, w) else "bilinear"
    kwargs = {} if mode == "area" else {"align_corners": False}
    y = F.interpolate(x, size=(size, size), mode=mode, **kwargs)
    return y.round().clamp(0, 255).to(torch.uint8).reshape(n, t, c, size, size).numpy()


def resize_masks(masks: np.ndarray, size: int) -> np.ndarray:
    """(N, T, H, W) bool -> (N, T, size, size) bool: a cell is in when most of it is."""
    frac = resize_frames(masks[:, :, None].astype(np.uint8) * 255, size)[:, :, 0]
    return frac >= 128


def resize_velocity(velocity: np.ndarray, frames_u8: np.ndarray, size: int) -> np.ndarray:
    """(N, T, 2, H, W) velocity [m/s] -> (N, T, 2, size, size) float16, resized like the images.

    A resized cell's velocity is the mean over the cells it covers that carry an estimate,
    weighted by their dynamic occupancy (``frames_u8``' G channel): the mean velocity of
    the dynamic mass there, as the filter defines it per cell. A plain area average would
    count the cells without an estimate (stored as zero) as standing still and shrink the
    speed of every agent towards its edges. Magnitudes stay in m/s.
    """
    import torch
    import torch.nn.functional as F

    n, t, c, h, w = velocity.shape
    if (h, w) == (size, size):
        return np.ascontiguousarray(velocity, dtype=np.float16)
    v = torch.from_numpy(np.ascontiguousarray(velocity, dtype=np.float32)).reshape(n * t, c, h, w)
    has = (v.abs().sum(1, keepdim=True) > 0).float()
    weight = torch.from_numpy(np.ascontiguousarray(frames_u8[:, :, 1])).reshape(n * t, 1, h, w).float() * has
    mode = "area" if size <= min(h, w) else "bilinear"
    kwargs = {} if mode == "area" else {"align_corners": False}
    num = F.interpolate(v * weight, size=(size, size), mode=mode, **kwargs)
    den = F.interpolate(weight, size=(size, size), mode=mode, **kwargs)
    out = torch.where(den > 0, num / den.clamp_min(1e-6), torch.zeros_like(num))
    return out.to(torch.float16).reshape(n, t, c, size, size).numpy()
