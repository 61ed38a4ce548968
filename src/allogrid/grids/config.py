"""The grids stage's parameters as typed values, read once from ``params.yaml``.

The filter, the views and the scoring take these dataclasses rather than the raw mapping,
so each function states which numbers it depends on. Every field has its default, reason
and unit in ``params.yaml`` (sections ``grids`` and ``sequence``) and nowhere else: the
fields have no defaults of their own, and code that wants the defaults (tests, benchmarks)
reads them from a params file with :func:`default_grids_config`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class GroundConfig:
    sector_deg: float
    bin_m: float
    max_slope: float
    obstacle_min_m: float
    obstacle_max_m: float
    ego_ground_z_m: float
    ego_box_m: tuple[float, float, float, float]


@dataclass(frozen=True)
class SensorConfig:
    max_range_m: float
    azimuth_bins: int
    occ_mass: float
    free_mass: float
    hit_guard_cells: int


@dataclass(frozen=True)
class FilterConfig:
    particles: int
    birth_particles: float
    survival: float
    birth_prior: float
    birth_from_unknown: float
    birth_from_free: float
    static_keep: float
    free_keep: float
    max_dynamic: float
    position_noise_m: float
    velocity_noise_mps: float
    silent_noise_scale: float
    confirmed_noise_scale: float
    birth_speed_mps: float
    birth_velocity_share: float
    birth_velocity_noise_mps: float
    birth_velocity_radius_m: float
    max_speed_mps: float
    evidence_min_mass: float
    velocity_min_age: int
    streak_bonus: float
    streak_holds_unobserved: bool
    motion_transfer: float
    motion_min_speed_mps: float
    motion_min_mass: float
    motion_mahalanobis: float


@dataclass(frozen=True)
class AccuracyConfig:
    moving_speed_mps: float
    seen_for_s: float
    persistence_min_seen_s: float


@dataclass(frozen=True)
class GridsConfig:
    size_m: float
    resolution_m: float
    allo_behind_m: float
    allo_ahead_m: float
    filter_size_m: float
    device: str
    seed: int
    backend: str
    ground: GroundConfig
    sensor: SensorConfig
    filter: FilterConfig
    accuracy: AccuracyConfig

    @property
    def view_cells(self) -> int:
        return int(round(self.size_m / self.resolution_m))

    @property
    def filter_cells(self) -> int:
        return int(round(self.filter_size_m / self.resolution_m))


@dataclass(frozen=True)
class WindowConfig:
    frames_in: int
    frames_out: int
    dt_s: float
    warmup_s: float
    window_stride: int

    @property
    def frames(self) -> int:
        return self.frames_in + self.frames_out

    @property
    def first_frame(self) -> int:
        """The frame the first window starts at: the filter has warmed up for ``warmup_s``."""
        return int(round(self.warmup_s / self.dt_s))

    def starts(self, n_frames: int) -> list[int]:
        """The first frame of every window that fits in ``n_frames`` (one every ``window_stride``)."""
        return list(range(self.first_frame, n_frames - self.frames + 1, self.window_stride))


def _sub(cls, mapping: dict[str, Any]):
    mapping = dict(mapping)
    if "ego_box_m" in mapping:
        mapping["ego_box_m"] = tuple(float(v) for v in mapping["ego_box_m"])
    return cls(**mapping)


def grids_config(params: dict[str, Any]) -> GridsConfig:
    """From validated params (the schema requires every key, so none is filled in here)."""
    g = dict(params["grids"])
    nested = {k: g.pop(k) for k in ("ground", "sensor", "filter", "accuracy")}
    return GridsConfig(
        **g,
        ground=_sub(GroundConfig, nested["ground"]),
        sensor=_sub(SensorConfig, nested["sensor"]),
        filter=_sub(FilterConfig, nested["filter"]),
        accuracy=_sub(AccuracyConfig, nested["accuracy"]),
    )


def window_config(params: dict[str, Any]) -> WindowConfig:
    s = params["sequence"]
    return WindowConfig(frames_in=int(s["frames_in"]), frames_out=int(s["frames_out"]), dt_s=float(s["dt_s"]),
                        warmup_s=float(s["warmup_s"]), window_stride=int(s["window_stride"]))


def default_grids_config(params_path: str | Path = "params.yaml") -> GridsConfig:
    """The grids configuration of a params file (by default the project's own)."""
    from allogrid import params as params_mod

    return grids_config(params_mod.load(params_path))
