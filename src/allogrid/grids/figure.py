"""The paper's Fig. 2 from a grid file: allo and ego views of one window at a few instants,
side by side, the common region outlined in yellow and the ego marked in pink, the
filter's velocity estimate drawn as arrows on the dynamic cells; and the same window as
an animation.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from allogrid.atomic import atomic_path
from allogrid.grids.view_geometry import allo_spec, ego_spec, world_to_view

EGO_LENGTH_M, EGO_WIDTH_M = 4.1, 1.75
# arrows on a lattice of about 30 x 30 pixels (denser ones hide the cells), on mostly
# dynamic cells whose estimate is above the noise of agents standing still
ARROW_LATTICE = 30
ARROW_MIN_DYNAMIC = 0.3
ARROW_MIN_SPEED_MPS = 0.5
# the grid meta fields the figure reads (checked with the rest of the file by
# allogrid.grids.storage.check_contract)
META_NEEDS = ("scene", "resolution_m", "size_m", "dt_s", "allo_ahead_m")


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


def _arrows(ax, img, vel, res_m):
    """The velocity of the dynamic cells as arrows to where each would be 1 s later."""
    h, w = img.shape[-2:]
    step = max(1, h // ARROW_LATTICE)
    v = vel.astype(np.float32)
    speed = np.hypot(v[0], v[1])
    show = (img[1] >= ARROW_MIN_DYNAMIC * 255) & (speed >= ARROW_MIN_SPEED_MPS)
    lattice = np.zeros_like(show)
    lattice[step // 2::step, step // 2::step] = True
    rows, cols = np.nonzero(show & lattice)
    if rows.size:
        # image axes: v_col to the right, v_row down, as the inverted y axis draws them
        ax.quiver(cols, rows, v[0, rows, cols] / res_m, v[1, rows, cols] / res_m, angles="xy",
                  scale_units="xy", scale=1.0, color="white", width=0.006, headwidth=3.5)


def _draw(ax, img, mask, outline, title, vel=None, res_m=None):
    ax.imshow(_image(img), interpolation="nearest")
    if vel is not None:
        _arrows(ax, img, vel, res_m)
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
              _ego_outline(allo_v, anchor, poses[k]), f"allo-centric, t = {t:.1f} s",
              arrays["allo_velocity"][window, k], res)
        _draw(axes[1, j], arrays["ego"][window, k], arrays["common_ego"][window, k],
              _ego_outline(ego_v, poses[k], poses[k]), f"ego-centric, t = {t:.1f} s",
              arrays["ego_velocity"][window, k], res)
    fig.suptitle(f"{meta['scene']}, window {window}: R unknown, G dynamic, B static; "
                 "yellow: common region; arrows: estimated velocity (1 s)", fontsize=9)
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
        # drop the previous frame's artists: cheaper than ax.clear(), which rebuilds both
        # axes and their ticks each frame (a quarter of the animation's time)
        for ax in axes:
            for artist in [*ax.images, *ax.lines, *ax.collections]:
                artist.remove()
        _draw(axes[0], arrays["allo"][window, k], arrays["common_allo"][window, k],
              _ego_outline(allo_v, anchor, poses[k]), f"allo, t = {k * meta['dt_s']:.1f} s",
              arrays["allo_velocity"][window, k], meta["resolution_m"])
        _draw(axes[1], arrays["ego"][window, k], arrays["common_ego"][window, k],
              _ego_outline(ego_v, poses[k], poses[k]), f"ego, t = {k * meta['dt_s']:.1f} s",
              arrays["ego_velocity"][window, k], meta["resolution_m"])

    anim = FuncAnimation(fig, frame, frames=poses.shape[0])
    with atomic_path(gif) as tmp:
        anim.save(str(tmp), writer=PillowWriter(fps=int(round(1.0 / meta["dt_s"]))))
    plt.close(fig)
