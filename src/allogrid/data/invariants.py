"""What the scene reader relies on in a dataroot's records, checked on whole arrays at once.

The grid filter turns whatever poses, calibrations and timestamps it is given into a grid:
a NaN pose, a quaternion of zeros, a sweep that goes back in time or an ego that jumps a
kilometre between two sweeps give a wrong grid, not an error. So the reader gathers the
records of a scene into arrays and refuses, naming the table file and the record, any row
that breaks one of these invariants:

- positions finite and within ``MAX_ABS_POSITION_M`` of the map origin (nuScenes' maps span
  a few kilometres; synthetic worlds a few hundred metres); sensor offsets within
  ``MAX_SENSOR_OFFSET_M`` of the ego (a sensor sits on the vehicle);
- rotations unit quaternions (to ``UNIT_TOLERANCE``);
- timestamps whole numbers of microseconds (as nuScenes stores them), strictly increasing
  along a scene's chain of records;
- an ego speed between consecutive sweeps below ``MAX_EGO_SPEED_MPS`` (a jump beyond it is a
  pose of another log, not motion);
- box sizes finite and positive;
- tokens unique within a table (the devkit's index would keep the last of two silently).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from allogrid.errors import AllogridError
from allogrid.values import is_count

MAX_ABS_POSITION_M = 1.0e5
MAX_SENSOR_OFFSET_M = 10.0
MAX_EGO_SPEED_MPS = 100.0
UNIT_TOLERANCE = 1.0e-3
MAX_BOX_SIZE_M = 50.0  # the longest articulated bus is under 25 m
MAX_TIMESTAMP_US = 2**63 - 1  # int64, as the reader stores them


def field_array(table: Path, records: Sequence[dict], field: str, width: int) -> np.ndarray:
    """``records[i][field]`` stacked into a float64 (N, width) array, or a named error."""
    if not len(records):  # an empty table is valid: v1.0-test ships its annotations empty
        return np.zeros((0, width), dtype=np.float64)
    try:
        arr = np.array([r[field] for r in records], dtype=np.float64).reshape(len(records), -1)
    except (KeyError, TypeError, ValueError) as exc:
        raise AllogridError(f"{table}: the {field!r} of some record is missing or not a list of numbers "
                            f"({type(exc).__name__}: {exc}); expected {width} numbers per record") from exc
    if len(records) and arr.shape[1] != width:
        raise AllogridError(f"{table}: {field!r} has {arr.shape[1]} numbers per record, expected {width}")
    return arr.reshape(len(records), width)


def _refuse(table: Path, tokens: Sequence[str], bad: np.ndarray, what: str) -> None:
    """Raise for the first row of ``bad`` (a boolean mask over ``tokens``), if any."""
    if bad.any():
        rows = np.flatnonzero(bad)
        more = f" (and {len(rows) - 1} more)" if len(rows) > 1 else ""
        raise AllogridError(f"{table}: record {tokens[rows[0]]!r} {what}{more}")


def check_positions(table: Path, tokens: Sequence[str], xyz: np.ndarray, max_abs_m: float, what: str) -> None:
    """``xyz`` (N, 3) finite and within ``max_abs_m`` on every axis."""
    if not len(tokens):
        return
    xyz = np.asarray(xyz, dtype=np.float64).reshape(len(tokens), -1)
    finite = np.isfinite(xyz).all(axis=1)
    _refuse(table, tokens, ~finite, f"has a non-finite {what} translation")
    _refuse(table, tokens, (np.abs(xyz) > max_abs_m).any(axis=1),
            f"has an implausible {what} translation (expected |x|, |y|, |z| <= {max_abs_m:g} m)")


def check_rotations(table: Path, tokens: Sequence[str], wxyz: np.ndarray, what: str) -> None:
    """``wxyz`` (N, 4) finite unit quaternions."""
    if not len(tokens):
        return
    wxyz = np.asarray(wxyz, dtype=np.float64).reshape(len(tokens), -1)
    if wxyz.shape[1] != 4:
        raise AllogridError(f"{table}: {what} rotations have {wxyz.shape[1]} components, expected a quaternion [w, x, y, z]")
    norm = np.linalg.norm(wxyz, axis=1)
    _refuse(table, tokens, ~(np.abs(norm - 1.0) <= UNIT_TOLERANCE),
            f"has a {what} rotation that is not a unit quaternion [w, x, y, z] (norm off by more than {UNIT_TOLERANCE:g})")


def check_timestamp(table: Path, record: dict, what: str = "timestamp") -> int:
    """``record[what]`` a whole number of microseconds >= 0 (nuScenes' int64 timestamps): a
    string, a float, null or NaN would fail later comparisons or pass them wrongly."""
    value = record.get(what) if isinstance(record, dict) else None
    if not (is_count(value) and value <= MAX_TIMESTAMP_US):
        token = record.get("token") if isinstance(record, dict) else None
        raise AllogridError(f"{table}: record {token!r} has {what} {value!r}, expected a whole number of "
                            "microseconds >= 0 (nuScenes timestamps are int64 microseconds)")
    return value


def check_increasing(table: Path, tokens: Sequence[str], times_us: np.ndarray, what: str) -> None:
    """``times_us`` strictly increasing along the chain (record k names the k-th)."""
    times_us = np.asarray(times_us, dtype=np.int64)
    later = np.zeros(len(tokens), dtype=bool)
    later[1:] = np.diff(times_us) <= 0
    _refuse(table, tokens, later, f"is not later than the record before it in {what} (timestamps must increase)")


def check_ego_speed(table: Path, tokens: Sequence[str], xy_m: np.ndarray, times_us: np.ndarray) -> None:
    """No jump between consecutive poses faster than ``MAX_EGO_SPEED_MPS``."""
    if len(tokens) < 2:
        return
    step_m = np.linalg.norm(np.diff(np.asarray(xy_m, dtype=np.float64), axis=0), axis=1)
    dt_s = np.diff(np.asarray(times_us, dtype=np.int64)) / 1e6
    fast = np.zeros(len(tokens), dtype=bool)
    fast[1:] = step_m > MAX_EGO_SPEED_MPS * dt_s
    _refuse(table, tokens, fast, f"puts the ego further from the pose before it than {MAX_EGO_SPEED_MPS:g} m/s "
                                 "allows (a pose of another drive?)")


def check_sizes(table: Path, tokens: Sequence[str], sizes_m: np.ndarray) -> None:
    """Box sizes (N, 3) finite, positive and below ``MAX_BOX_SIZE_M``."""
    if not len(tokens):
        return
    sizes_m = np.asarray(sizes_m, dtype=np.float64).reshape(len(tokens), -1)
    ok = np.isfinite(sizes_m).all(axis=1) & (sizes_m > 0).all(axis=1) & (sizes_m <= MAX_BOX_SIZE_M).all(axis=1)
    _refuse(table, tokens, ~ok, f"has a box size that is not finite, positive and below {MAX_BOX_SIZE_M:g} m")


def check_unique(table: Path, values: Sequence[str], what: str = "token") -> None:
    """No ``what`` appears twice in ``values``."""
    if len(set(values)) == len(values):  # the common case, without sorting
        return
    unique, counts = np.unique(np.asarray(values, dtype=object).astype(str), return_counts=True)
    dupes = unique[counts > 1]
    raise AllogridError(f"{table}: {len(dupes)} {what}(s) appear more than once, e.g. {dupes[0]!r} "
                        f"(expected every {what} once)")


def check_ego_poses(table: Path, tokens: Sequence[str], xyz: np.ndarray, wxyz: np.ndarray,
                    times_us: np.ndarray) -> None:
    """A scene's ego poses along its sweeps: positions, rotations and the speed between them."""
    check_positions(table, tokens, xyz, MAX_ABS_POSITION_M, "ego")
    check_rotations(table, tokens, wxyz, "ego")
    check_ego_speed(table, tokens, np.asarray(xyz)[:, :2], times_us)


def check_calibrations(table: Path, tokens: Sequence[str], xyz: np.ndarray, wxyz: np.ndarray) -> None:
    """Lidar calibrations: on the vehicle, unit rotations."""
    check_positions(table, tokens, xyz, MAX_SENSOR_OFFSET_M, "sensor")
    check_rotations(table, tokens, wxyz, "sensor")


def check_boxes(table: Path, tokens: Sequence[str], xyz: np.ndarray, wxyz: np.ndarray, sizes_m: np.ndarray) -> None:
    """Annotated boxes: positions, rotations and sizes."""
    check_positions(table, tokens, xyz, MAX_ABS_POSITION_M, "box")
    check_rotations(table, tokens, wxyz, "box")
    check_sizes(table, tokens, sizes_m)


def check_chain_end(table: Path, scene: dict, chain: Sequence[str]) -> None:
    """A scene's ``last_sample_token`` and ``nbr_samples`` agree with its chain of samples
    (``chain``: their tokens from ``first_sample_token`` along ``next``)."""
    where = f"scene {scene.get('name')!r}"
    if chain[-1] != scene["last_sample_token"]:
        raise AllogridError(
            f"{table}: {where} has last_sample_token {scene['last_sample_token']!r}, but its chain "
            f"of samples ends at {chain[-1]!r} after {len(chain)} samples "
            "(expected the chain from first_sample_token to end at last_sample_token)")
    if "nbr_samples" in scene and scene["nbr_samples"] != len(chain):
        raise AllogridError(f"{table}: {where} has nbr_samples {scene['nbr_samples']!r}, but "
                            f"its chain of samples holds {len(chain)} (expected them to agree)")
