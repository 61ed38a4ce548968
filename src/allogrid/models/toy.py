"""Moving-box grid sequences shaped like the sequences stage's output, for tests and probes.

Static blocks in B, boxes moving at constant velocity in G, R = unknown outside a view cone
whose apex is the ego position (bottom centre, heading up, like the allo grid's first
frame). Values are uint8 x255, shape (N, T, 3, size, size), as in ``train_<size>.npy``.
With ``with_velocity``, also the boxes' true velocity on their cells, float32
(N, T, 2, size, size) pixels per frame (v_col, v_row), as the filter estimates it.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np


def moving_boxes(n: int, frames: int, size: int, *, boxes: int = 3, blocks: int = 4,
                 box_px: int | None = None, max_speed_px: float = 1.5, fov_deg: float = 120.0,
                 seed: int = 0, with_velocity: bool = False):
    rng = np.random.default_rng(seed)
    box_px = box_px or max(2, size // 10)
    yy, xx = np.mgrid[0:size, 0:size]  # (size, size) row, column of every cell

    # view cone: cells whose bearing from the ego (bottom centre) is within fov/2 of "up"
    bearing = np.degrees(np.arctan2(np.abs(xx - size / 2), np.maximum(size - yy, 1e-6)))
    unknown = (bearing > fov_deg / 2).astype(np.float32)  # (size, size)

    out = np.zeros((n, frames, 3, size, size), np.float32)
    out[:, :, 0] = unknown
    flow = np.zeros((n, frames, 2, size, size), np.float32)
    for i in range(n):  # a handful of sequences; the cells themselves are array operations
        static = np.zeros((size, size), np.float32)
        corners = rng.integers(0, size - box_px * 2, size=(blocks, 2))
        extents = rng.integers(box_px, box_px * 2, size=(blocks, 2))
        for (y0, x0), (hy, hx) in zip(corners, extents, strict=True):
            static[y0:y0 + hy, x0:x0 + hx] = 1.0
        out[i, :, 2] = static * (1 - unknown)

        start = rng.uniform(0, size - box_px, size=(boxes, 2))       # (boxes, 2) y, x [px]
        velocity = rng.uniform(-max_speed_px, max_speed_px, size=(boxes, 2))
        t = np.arange(frames)[:, None, None]
        pos = start[None] + velocity[None] * t                         # (T, boxes, 2)
        pos = np.mod(pos, size - box_px)                               # wrap instead of leaving
        inside = ((yy[None, None] >= pos[..., 0, None, None]) & (yy[None, None] < pos[..., 0, None, None] + box_px)
                  & (xx[None, None] >= pos[..., 1, None, None]) & (xx[None, None] < pos[..., 1, None, None] + box_px))
        dynamic = inside.any(axis=1).astype(np.float32)                # (T, size, size)
        # each cell takes the velocity of the (last drawn) box covering it
        covering = inside.shape[1] - 1 - np.argmax(inside[:, ::-1], axis=1)  # (T, size, size)
        cell_v = velocity[covering] * inside.any(axis=1)[..., None]         # (T, size, size, 2) y, x
        flow[i] = cell_v[..., ::-1].transpose(0, 3, 1, 2) * (1 - unknown)   # (T, 2, size, size) col, row
        out[i, :, 1] = dynamic * (1 - unknown)
        out[i, :, 2] *= 1 - dynamic
    frames_u8 = np.round(out * 255).astype(np.uint8)
    return (frames_u8, flow) if with_velocity else frames_u8


class _TinyConfigs(Mapping):
    """Every trainable network's ``tiny_config``, read from the registry when first asked
    (the smallest configuration that still exercises every part: tests, probes)."""

    def _all(self) -> dict[str, dict]:
        from allogrid.models import registry

        return {name: registry.tiny_config(name) for name in registry.names(trainable=True)}

    def __getitem__(self, name: str) -> dict:
        return self._all()[name]

    def __iter__(self):
        return iter(self._all())

    def __len__(self) -> int:
        return len(self._all())


TINY_CONFIGS: Mapping[str, dict] = _TinyConfigs()


def tiny_params(params: dict, size: int = 16, frames_in: int = 3, frames_out: int = 4) -> dict:
    """A copy of a params mapping shrunk to TINY_CONFIGS, for seconds-long training runs."""
    import copy

    p = copy.deepcopy(params)
    p["sequence"].update(frames_in=frames_in, frames_out=frames_out)
    for net, cfg in TINY_CONFIGS.items():
        # epochs: None, so that train.epochs below sets every network's length
        if net in p["models"]:
            p["models"][net].update(cfg, input_size=size, batch_size=2, epochs=None)
    p["models"]["lmc"]["long_len"] = frames_in + frames_out
    # fp32: bf16 rounding differs between a batch and its halves, which the DDP test compares
    p["train"].update(epochs=2, threads=1, val_fraction=0.2, checkpoint_steps=0, amp="off")
    return p


def write_toy_sequences(folder, n: int, frames: int, size: int, *, seed: int = 0, box_px: int = 3,
                        frames_in: int = 3) -> None:
    """A sequences-stage folder of moving-box training windows: ``train_<size>.npy``,
    ``train_last_input_velocity_<size>.npy`` (float16 m/s at frame ``frames_in - 1``; the
    default is ``tiny_params``') and the ``meta.json`` keys the readers check.

    The views are ``size`` metres wide and one second a frame, so a velocity in m/s is also
    one in pixels per frame. ``folder``'s name is the frame kind (``.../allo``).
    """
    import json
    from pathlib import Path

    from allogrid.sequences.files import velocity_name

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    x, v = moving_boxes(n, frames, size, box_px=box_px, seed=seed, with_velocity=True)
    np.save(folder / f"train_{size}.npy", x)
    np.save(folder / velocity_name("train", size), v[:, frames_in - 1].astype(np.float16))
    (folder / "meta.json").write_text(json.dumps({"frame": folder.name, "size_m": float(size), "dt_s": 1.0,
                                                  "velocity": {"frame": frames_in - 1}}))
