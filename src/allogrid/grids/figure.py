"""The paper's Fig. 2 from a grid file: allo and ego views of one window at a few instants,
side by side, the common region outlined in yellow and the ego marked in pink; and the
same window as an animation.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from allogrid.atomic import atomic_path
from allogrid.grids.views import allo_spec, ego_spec, world_to_view

EGO_LENGTH_M, EGO_WIDTH_M = 4.1, 1.75


def _image(frame_u8: np.ndarray) -> np.ndarray:
    return np.transpose(frame_u8, (1, 2, 0))  # (3, H, W) -> (H, W, 3), R G B as stored


def _ego_outline(spec, anchor, pose) -> np.ndarray:
    """Pixel (col, row) corners of the ego box in a view hung from ``anchor``."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    corners = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1], [1, 1]]) * [EGO_LENGTH_M / 2, EGO_WIDTH_M / 2]
    xy = np.stack([pose[0] + c * corners[:, 0] - s * corners[:, 1],
                   pose[1] + s * corners[:, 0] + c * corners[:, 1]], -1)
    fwd, left = world_to_view(spec, anchor, xy)
    col = (spec.size_m / 2 - left) / spec.resolution_m - 0.5
    row = (spec.ahead_m - fwd) / spec.resolution_m - 0.5
    return np.stack([col, row], -1)


def _draw(ax, img, mask, outline, title):
    ax.imshow(_image(img), interpolation="nearest")
    if mask.any():
        # pad with a ring of False so that the outline also runs along the image border
        padded = np.pad(mask.astype(float), 1)
        coords = np.arange(-1, mask.shape[0] + 1)
        ax.contour(coords, coords, padded, levels=[0.5], colors="yellow", linewidths=1.2, linestyles="--")
    ax.set_xlim(-0.5, mask.shape[1] - 0.5)
    ax.set_ylim(mask.shape[0] - 0.5, -0.5)
    ax.plot(outline[:, 0], outline[:, 1], color="#ff66cc", linewidth=1.0)
    ax.set_title(title, fontsize=8)
    ax.set_xticks([])
    ax.set_yticks([])


def draw(arrays: dict, meta: dict, out_png: str | Path, window: int = 0,
         instants_s=(0.0, 1.0, 2.0, 3.4), gif: str | Path | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res, size = meta["resolution_m"], meta["size_m"]
    ego_v, allo_v = ego_spec(size, res), allo_spec(size, res, meta["allo_ahead_m"])
    poses = arrays["ego_pose"][window]
    anchor = arrays["anchor_pose"][window]
    T = poses.shape[0]
    frames = sorted({min(T - 1, int(round(t / meta["dt_s"]))) for t in instants_s})
    fig, axes = plt.subplots(2, len(frames), figsize=(2.6 * len(frames), 6.0), squeeze=False)
    for j, k in enumerate(frames):
        t = k * meta["dt_s"]
        _draw(axes[0, j], arrays["allo"][window, k], arrays["common_allo"][window, k],
              _ego_outline(allo_v, anchor, poses[k]), f"allo-centric, t = {t:.1f} s")
        _draw(axes[1, j], arrays["ego"][window, k], arrays["common_ego"][window, k],
              _ego_outline(ego_v, poses[k], poses[k]), f"ego-centric, t = {t:.1f} s")
    fig.suptitle(f"{meta['scene']}, window {window}: R unknown, G dynamic, B static; "
                 "yellow: common region", fontsize=9)
    fig.tight_layout(h_pad=1.5)
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
    if gif is not None:
        _animate(arrays, meta, gif, window, ego_v, allo_v)


def _animate(arrays, meta, gif, window, ego_v, allo_v) -> None:
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    poses, anchor = arrays["ego_pose"][window], arrays["anchor_pose"][window]
    fig, axes = plt.subplots(1, 2, figsize=(6.4, 3.4))

    def frame(k):
        for ax in axes:
            ax.clear()
        _draw(axes[0], arrays["allo"][window, k], arrays["common_allo"][window, k],
              _ego_outline(allo_v, anchor, poses[k]), f"allo, t = {k * meta['dt_s']:.1f} s")
        _draw(axes[1], arrays["ego"][window, k], arrays["common_ego"][window, k],
              _ego_outline(ego_v, poses[k], poses[k]), f"ego, t = {k * meta['dt_s']:.1f} s")

    anim = FuncAnimation(fig, frame, frames=poses.shape[0])
    with atomic_path(gif) as tmp:
        anim.save(str(tmp), writer=PillowWriter(fps=int(round(1.0 / meta["dt_s"]))))
    plt.close(fig)
