"""The grids stage's parameters as typed values, read once from ``params.yaml``.

The filter, the views and the scoring take these dataclasses rather than the raw mapping,
so each function states which numbers it depends on. Every field has its default, reason
and unit in ``params.yaml`` (section ``grids``); this module only converts.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class GroundConfig:
    sector_deg: float = 2.0
    bin_m: float = 2.0
    max_slope: float = 0.15
    obstacle_min_m: float = 0.3
    obstacle_max_m: float = 3.0
    ego_ground_z_m: float = 0.0
    ego_box_m: tuple[float, float, float, float] = (-1.2, 3.4, -1.2, 1.2)


@dataclass(frozen=True)
class SensorConfig:
    max_range_m: float = 50.0
    azimuth_bins: int = 720
    occ_mass: float = 0.9
    free_mass: float = 0.7
    hit_guard_cells: int = 1


@dataclass(frozen=True)
class FilterConfig:
    particles: int = 100_000
    birth_particles: float = 0.1
    survival: float = 0.99
    birth_prior: float = 0.3
    birth_from_unknown: float = 0.1
    birth_from_free: float = 0.9
    static_keep: float = 0.98
    free_keep: float = 0.95
    max_dynamic: float = 0.99
    position_noise_m: float = 0.1
    velocity_noise_mps: float = 0.3
    birth_speed_mps: float = 15.0
    max_speed_mps: float = 20.0
    evidence_min_mass: float = 0.1
    velocity_min_age: int = 6
    streak_bonus: float = 2.0
    motion_transfer: float = 0.3
    motion_min_speed_mps: float = 0.8
    motion_min_mass: float = 0.2
    motion_mahalanobis: float = 2.0


@dataclass(frozen=True)
class AccuracyConfig:
    moving_speed_mps: float = 1.0
    seen_for_s: float = 1.0
    persistence_min_seen_s: float = 1.0


@dataclass(frozen=True)
class GridsConfig:
    size_m: float = 60.0
    resolution_m: float = 0.5
    allo_behind_m: float = 10.0
    allo_ahead_m: float = 50.0
    filter_size_m: float = 120.0
    device: str = "auto"
    seed: int = 0
    ground: GroundConfig = field(default_factory=GroundConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    accuracy: AccuracyConfig = field(default_factory=AccuracyConfig)

    @property
    def view_cells(self) -> int:
        return int(round(self.size_m / self.resolution_m))

    @property
    def filter_cells(self) -> int:
        return int(round(self.filter_size_m / self.resolution_m))


@dataclass(frozen=True)
class WindowConfig:
    frames_in: int = 10
    frames_out: int = 25
    dt_s: float = 0.1
    warmup_s: float = 2.0
    window_stride: int = 35

    @property
    def frames(self) -> int:
        return self.frames_in + self.frames_out


def _sub(cls, mapping: dict[str, Any] | None):
    mapping = dict(mapping or {})
    if "ego_box_m" in mapping:
        mapping["ego_box_m"] = tuple(float(v) for v in mapping["ego_box_m"])
    return cls(**mapping)


def grids_config(params: dict[str, Any]) -> GridsConfig:
    g = dict(params.get("grids", {}))
    nested = {k: g.pop(k, None) for k in ("ground", "sensor", "filter", "accuracy")}
    return GridsConfig(
        **g,
        ground=_sub(GroundConfig, nested["ground"]),
        sensor=_sub(SensorConfig, nested["sensor"]),
        filter=_sub(FilterConfig, nested["filter"]),
        accuracy=_sub(AccuracyConfig, nested["accuracy"]),
    )


def window_config(params: dict[str, Any]) -> WindowConfig:
    s = params.get("sequence", {})
    return WindowConfig(
        frames_in=int(s.get("frames_in", 10)),
        frames_out=int(s.get("frames_out", 25)),
        dt_s=float(s.get("dt_s", 0.1)),
        warmup_s=float(s.get("warmup_s", 2.0)),
        window_stride=int(s.get("window_stride", s.get("frames_in", 10) + s.get("frames_out", 25))),
    )


def resolve_device(name: str):
    """``auto`` picks CUDA when present; asking for CUDA without one is an error."""
    import torch

    from allogrid.errors import AllogridError

    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise AllogridError("grids.device / --device is 'cuda' but torch sees no CUDA device")
    if name not in ("cpu", "cuda"):
        raise AllogridError(f"grids.device / --device must be auto, cpu or cuda, got {name!r}")
    return torch.device(name)
