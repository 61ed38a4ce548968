"""Which test sequences the qualitative figures show (Fig. 4), chosen from the data alone.

Every evaluated model stores its predictions for the same sequences, so the choice may
depend only on the test set: the sequence in which the ego vehicle turns the most (the
paper's Fig. 4 is the ego leaving a roundabout, where ego-centric grids lose the static
structure), then sequences spread evenly over the rest of the test set.
"""

from __future__ import annotations

import numpy as np


def heading_change_rad(ego_pose: np.ndarray) -> np.ndarray:
    """|yaw(last) - yaw(first)| per sequence of (N, T, 3) x, y, yaw poses, unwrapped."""
    yaw = np.unwrap(ego_pose[..., 2], axis=1)
    return np.abs(yaw[:, -1] - yaw[:, 0])


def qualitative_indices(n_sequences: int, count: int, ego_pose: np.ndarray | None = None) -> list[int]:
    """``count`` distinct sequence indices; the first is the strongest turn when poses are given."""
    count = min(count, n_sequences)
    if count == 0:
        return []
    chosen: list[int] = []
    if ego_pose is not None and len(ego_pose) == n_sequences:
        chosen.append(int(np.argmax(heading_change_rad(ego_pose))))
    rest = np.setdiff1d(np.arange(n_sequences), chosen)
    need = count - len(chosen)
    if need > 0:
        picks = np.linspace(0, len(rest) - 1, need).round().astype(int)
        chosen.extend(int(i) for i in rest[np.unique(picks)])
    return chosen[:count]
