"""The common region of a sequence (paper, Section V-A; docs/architecture.md, Conventions).

At frame t it is the part of the allo grid that some ego grid of frames 0..t also
covered: ``allo_rect ∩ (ego_rect_0 ∪ ... ∪ ego_rect_t)`` in the world. In allo pixels it
grows with t (a running OR over frames). In the ego pixels of frame t it is
``ego_rect_t ∩ allo_rect ∩ (∪ ego_rect_k)``, and since ``ego_rect_t`` is one of the
union's terms that is simply the ego pixels of frame t that fall inside the allo grid.
Both are tested on pixel centres.
"""

from __future__ import annotations

import numpy as np

from allogrid.grids.view_geometry import ViewSpec, pixel_world_xy, world_to_view


def common_allo(allo: ViewSpec, ego: ViewSpec, anchor_pose, ego_poses: np.ndarray) -> np.ndarray:
    """(T, H, W) bool over allo pixels; ``ego_poses`` (T, 3) x, y, yaw per frame."""
    xy = pixel_world_xy(allo, anchor_pose)
    seen = np.stack([ego.contains(*world_to_view(ego, pose, xy)) for pose in ego_poses])
    return np.logical_or.accumulate(seen, axis=0)


def common_ego(allo: ViewSpec, ego: ViewSpec, anchor_pose, ego_poses: np.ndarray) -> np.ndarray:
    """(T, H, W) bool over the ego pixels of each frame."""
    return np.stack([allo.contains(*world_to_view(allo, anchor_pose, pixel_world_xy(ego, pose)))
                     for pose in ego_poses])
