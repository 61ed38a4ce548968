"""nuScenes rotations: unit quaternions [w, x, y, z], yaw counter-clockwise from +x (east)."""

from __future__ import annotations

import numpy as np


def quaternion_matrix(wxyz) -> np.ndarray:
    """Rotation matrix of a nuScenes quaternion [w, x, y, z]."""
    w, x, y, z = np.asarray(wxyz, dtype=np.float64) / np.linalg.norm(wxyz)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def quaternion_yaw(wxyz) -> float:
    """Heading (rotation about z) of a nuScenes quaternion, CCW from +x."""
    rot = quaternion_matrix(wxyz)
    return float(np.arctan2(rot[1, 0], rot[0, 0]))


def quaternion_yaws(wxyz: np.ndarray) -> np.ndarray:
    """``quaternion_yaw`` of each row of ``wxyz`` (N, 4), as one array operation."""
    q = np.asarray(wxyz, dtype=np.float64).reshape(-1, 4)
    q = q / np.linalg.norm(q, axis=1, keepdims=True) if len(q) else q
    w, x, y, z = q.T
    return np.arctan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))
