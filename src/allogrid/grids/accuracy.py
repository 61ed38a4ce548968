"""Scoring the filter against ground truth (synthetic scenes carry it; CMCDOT's never did).

Four figures, accumulated frame by frame over one filter run and kept as counts and raw
samples, so that scenes combine exactly (``combine``):

- **moving, visible, classified dynamic**: among the filter cells that hold a lidar
  return (obstacle hit) and lie on an agent moving faster than ``moving_speed_mps``, the
  share with P(dynamic) > P(static), counted only once the agent has been seen for
  ``seen_for_s`` (time since its first hit). Goal: at least 0.8.
- **static structure classified dynamic**: among the cells that hold a hit and contain
  static structure of the truth raster (any of 3 x 3 sample points per cell, so a wall
  thinner than a cell counts), away from moving agents, the share with P(dynamic) >
  P(static). Goal: at most 0.04.
- **velocity error**: per moving agent and frame (seen long enough, hit this frame), the
  distance between its true velocity and the mean velocity of the particles inside its
  box that vote on velocities (see ``DynamicGridFilter.velocity_mass``); zero if none. Goal: median at most 1 m/s.
- **persistence behind occluders**: when an agent that had been tracked for
  ``persistence_min_seen_s`` stops being hit while it is within sensor range, inside
  the grid and in a shadow (at most a fifth of its cells cleared by beams), the dynamic
  mass inside its true box relative to the mass at its last hit; the persistence is the time until that ratio falls under one half (an event that
  ends first, because the agent is seen again or leaves, is censored at its length).
  Only agents the filter held as dynamic at their last hit (a hit cell with P_D > P_S)
  count: one it never detected has no dynamic mass to keep, and the ratio of its
  near-zero masses falls under one half at once (on the default test scenes 14 of 36
  events, 9 of them scored 0 s), which is the first figure's miss, not this one's. The
  summary gives the figure over every event beside it (``..._all``).
  Most events are short (an agent missed for a frame or two), and a censored event can
  never count more than its own length, so the plain median of the persistences is
  bounded by the median event length (0.2-0.7 s on the default scenes) whatever the
  filter does. The headline is therefore the Kaplan-Meier estimate (``kaplan_meier``):
  a censored event counts as "still held" for as long as it lasted and then leaves the
  set at risk, the standard estimator of a duration under right censoring. The summary
  gives its median, its survival at 1 s, and the plain median beside it.

An agent's cells are those whose centre lies in its box grown by one cell on every side:
returns lie on the box surface, and a cell centre can be up to half a cell off it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from allogrid.grids.config import AccuracyConfig

if TYPE_CHECKING:  # the scorer takes the filter's tensors; `allogrid grid-accuracy` needs no torch
    import torch


@dataclass
class TruthBoxes:
    """Agents at one instant, global frame (the fields of ``reader.Boxes`` used here)."""

    center_xy_m: np.ndarray  # (K, 2)
    size_lw_m: np.ndarray  # (K, 2)
    yaw_rad: np.ndarray  # (K,)
    velocity_xy_mps: np.ndarray  # (K, 2), NaN where unknown
    instance_token: list[str]


@dataclass
class _Occlusion:
    start_s: float
    mass_at_last_hit: float
    detected: bool  # at its last hit the filter held the agent as dynamic (a hit cell with P_D > P_S)
    ratios: list[tuple[float, float]] = field(default_factory=list)  # (time since, ratio)


class AccuracyScorer:
    def __init__(self, cfg: AccuracyConfig, static_lookup: Callable[[np.ndarray], np.ndarray],
                 max_range_m: float):
        self.cfg = cfg
        self.static_lookup = static_lookup
        self.max_range_m = max_range_m
        self.first_seen: dict[str, float] = {}
        self.last_mass: dict[str, float] = {}
        self.last_detected: dict[str, bool] = {}
        self.occluded: dict[str, _Occlusion] = {}
        self.moving_cells = 0
        self.moving_dynamic = 0
        self.static_cells = 0
        self.static_dynamic = 0
        self.velocity_errors: list[float] = []
        self.events: list[dict] = []
        self.frames = 0

    def update(self, t_s: float, filt, hits: torch.Tensor, boxes: TruthBoxes, ego_xy_m,
               m_free: torch.Tensor | None = None) -> None:
        geom = filt.geom
        n, res = geom.n, geom.resolution_m
        ox, oy = geom.origin_m
        ref = filt.reference_xy_m
        static = filt.static.detach().cpu().numpy()
        dynamic = filt.dynamic.detach().cpu().numpy()
        vel = filt.velocity.detach().cpu().numpy()
        vmass = filt.velocity_mass.detach().cpu().numpy()
        hit = hits.detach().cpu().numpy() > 0
        cleared = (m_free.detach().cpu().numpy() > 0) if m_free is not None else np.zeros_like(hit)
        is_dyn = dynamic > static
        self.frames += 1

        speed = np.linalg.norm(np.nan_to_num(boxes.velocity_xy_mps), axis=1)
        moving = speed > self.cfg.moving_speed_mps
        near_moving = np.zeros((n, n), dtype=bool)
        for k in range(len(boxes.instance_token)):
            token = boxes.instance_token[k]
            rows, cols, inside = self._box_cells(boxes, k, geom, ref)
            if inside is None:
                self._end_occlusion(token, t_s)
                continue
            if speed[k] > 0.5 * self.cfg.moving_speed_mps:
                near_moving[rows, cols] |= inside
            if not moving[k]:
                continue
            cell_hit = hit[rows, cols] & inside
            mass = float((dynamic[rows, cols] * inside).sum())
            if cell_hit.any():
                self._end_occlusion(token, t_s)
                self.first_seen.setdefault(token, t_s)
                self.last_mass[token] = mass
                self.last_detected[token] = bool((cell_hit & is_dyn[rows, cols]).any())
                if t_s - self.first_seen[token] >= self.cfg.seen_for_s - 1e-6:
                    self.moving_cells += int(cell_hit.sum())
                    self.moving_dynamic += int((cell_hit & is_dyn[rows, cols]).sum())
                    d = vmass[rows, cols] * inside
                    if d.sum() > 1e-6:
                        v_est = np.array([(vel[0][rows, cols] * d).sum(), (vel[1][rows, cols] * d).sum()]) / d.sum()
                    else:
                        v_est = np.zeros(2)
                    self.velocity_errors.append(float(np.linalg.norm(v_est - boxes.velocity_xy_mps[k])))
                continue
            in_range = np.linalg.norm(boxes.center_xy_m[k] - np.asarray(ego_xy_m)) < self.max_range_m
            tracked = token in self.first_seen and (
                t_s - self.first_seen[token] >= self.cfg.persistence_min_seen_s - 1e-6)
            # occluded = in a shadow; an agent the beams pass through (missed between rings)
            # is cleared by the measurement, which is not what this figure is about
            in_shadow = (cleared[rows, cols] & inside).sum() <= 0.2 * inside.sum()
            if not (in_range and tracked and in_shadow):
                self._end_occlusion(token, t_s)
                continue
            if token not in self.occluded:
                self.occluded[token] = _Occlusion(t_s, max(self.last_mass.get(token, 0.0), 1e-6),
                                                  self.last_detected.get(token, False))
            ev = self.occluded[token]
            ev.ratios.append((t_s - ev.start_s, mass / ev.mass_at_last_hit))

        # static structure: hit cells whose footprint holds truth-static structure
        rows, cols = np.nonzero(hit & ~near_moving)
        if rows.size:
            sub = (np.array([0.17, 0.5, 0.83]) * res)
            gx = ref[0] + ox + cols[:, None, None] * res + sub[None, None, :]
            gy = ref[1] + oy + rows[:, None, None] * res + sub[None, :, None]
            pts = np.stack(np.broadcast_arrays(gx, gy), axis=-1)
            on_static = self.static_lookup(pts).reshape(rows.size, -1).any(axis=1)
            self.static_cells += int(on_static.sum())
            self.static_dynamic += int((on_static & is_dyn[rows, cols]).sum())

    def _box_cells(self, boxes: TruthBoxes, k: int, geom, ref):
        """Rows/cols slice of the filter grid around box k and the mask of its cells."""
        res, n = geom.resolution_m, geom.n
        ox, oy = geom.origin_m
        c = boxes.center_xy_m[k] - ref
        half_l, half_w = boxes.size_lw_m[k] / 2 + res
        radius = math.hypot(half_l, half_w)
        c0 = int(math.floor((c[0] - radius - ox) / res))
        c1 = int(math.ceil((c[0] + radius - ox) / res))
        r0 = int(math.floor((c[1] - radius - oy) / res))
        r1 = int(math.ceil((c[1] + radius - oy) / res))
        c0, r0, c1, r1 = max(c0, 0), max(r0, 0), min(c1, n), min(r1, n)
        if c1 <= c0 or r1 <= r0:
            return None, None, None
        xs = ox + (np.arange(c0, c1) + 0.5) * res - c[0]
        ys = oy + (np.arange(r0, r1) + 0.5) * res - c[1]
        cy, sy = math.cos(boxes.yaw_rad[k]), math.sin(boxes.yaw_rad[k])
        along = cy * xs[None, :] + sy * ys[:, None]
        across = -sy * xs[None, :] + cy * ys[:, None]
        inside = (np.abs(along) <= half_l) & (np.abs(across) <= half_w)
        return slice(r0, r1), slice(c0, c1), inside

    def _end_occlusion(self, token: str, t_s: float) -> None:
        ev = self.occluded.pop(token, None)
        if ev is None or not ev.ratios:
            return
        times = np.array([t for t, _ in ev.ratios])
        ratios = np.array([r for _, r in ev.ratios])
        below = np.nonzero(ratios < 0.5)[0]
        if below.size:
            duration, censored = float(times[below[0]]), False
        else:
            duration, censored = float(times[-1]), True
        self.events.append({"instance": token, "persistence_s": round(duration, 3),
                            "censored": censored, "occluded_s": round(float(times[-1]), 3),
                            "mass_at_last_hit": round(ev.mass_at_last_hit, 3), "detected": ev.detected})

    def result(self) -> dict:
        for token in list(self.occluded):
            self._end_occlusion(token, math.inf)
        return {
            "frames": self.frames,
            "moving_visible_cells": self.moving_cells,
            "moving_visible_dynamic": self.moving_dynamic,
            "static_cells": self.static_cells,
            "static_dynamic": self.static_dynamic,
            "velocity_errors_mps": [round(e, 4) for e in self.velocity_errors],
            "occlusions": self.events,
        }


def kaplan_meier(durations, censored) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Kaplan-Meier survival of right-censored durations: (times, S(t) just after each
    time, number at risk at each time), at the distinct times of uncensored events.

    An event censored at the same time as a failure counts as at risk at that time (the
    usual convention: censoring is taken to follow the failures of its instant).
    """
    d = np.round(np.asarray(durations, dtype=np.float64), 6)
    c = np.asarray(censored, dtype=bool)
    times = np.unique(d[~c])
    if times.size == 0:
        return times, np.ones(0), np.zeros(0, dtype=np.int64)
    at_risk = (d[None, :] >= times[:, None]).sum(axis=1)
    failed = ((d[None, :] == times[:, None]) & ~c[None, :]).sum(axis=1)
    return times, np.cumprod(1.0 - failed / at_risk), at_risk


def kaplan_meier_median(durations, censored) -> tuple[float | None, bool]:
    """(median, reached): the first time at which the survival falls to one half or
    below; when it never does, the longest duration seen as a lower bound and False."""
    times, surv, _ = kaplan_meier(durations, censored)
    below = np.nonzero(surv <= 0.5)[0]
    if below.size:
        return float(times[below[0]]), True
    d = np.asarray(durations, dtype=np.float64)
    return (float(d.max()) if d.size else None), False


def kaplan_meier_at(durations, censored, t_s: float) -> float | None:
    """S(t_s): the estimated share of occluded agents whose mass holds longer than t_s
    (None when no event lasted that long, so nothing is known about it)."""
    d = np.asarray(durations, dtype=np.float64)
    if not d.size or d.max() < t_s - 1e-9:
        return None
    times, surv, _ = kaplan_meier(durations, censored)
    done = np.nonzero(times <= t_s + 1e-9)[0]
    return float(surv[done[-1]]) if done.size else 1.0


def summary(parts: list[dict]) -> dict:
    """Combine per-scene results into the headline figures (ratios of sums, medians)."""
    mv = sum(p["moving_visible_cells"] for p in parts)
    md = sum(p["moving_visible_dynamic"] for p in parts)
    sc = sum(p["static_cells"] for p in parts)
    sd = sum(p["static_dynamic"] for p in parts)
    errs = np.array([e for p in parts for e in p["velocity_errors_mps"]], dtype=np.float64)
    every = [e for p in parts for e in p["occlusions"]]
    if any("detected" not in e for e in every):
        raise ValueError("occlusion events without a 'detected' flag: an accuracy record of an "
                         "older `allogrid grids`; rerun it for these scenes")
    # the persistence of a hidden agent's dynamic mass needs dynamic mass to start from: an
    # agent the filter did not hold as dynamic when it was last hit is a miss of detection
    # (the first figure), not of persistence, and its ratio of near-zero masses is noise
    events = [e for e in every if e["detected"]]

    def ratio(a, b):
        return float(a / b) if b else None

    def med(a):
        return float(np.median(a)) if a.size else None

    def persistence(evs):
        pers = np.array([e["persistence_s"] for e in evs], dtype=np.float64)
        cens = np.array([e["censored"] for e in evs], dtype=bool)
        return pers, cens, kaplan_meier_median(pers, cens)

    pers, cens, (km_median, km_reached) = persistence(events)
    uncensored = pers[~cens]
    lengths = np.array([e["occluded_s"] for e in events], dtype=np.float64)
    pers_all, cens_all, (km_all, _) = persistence(every)

    return {
        "moving_visible_dynamic_fraction": ratio(md, mv),
        "moving_visible_cells": mv,
        "static_dynamic_fraction": ratio(sd, sc),
        "static_cells": sc,
        "velocity_error_median_mps": med(errs),
        "velocity_error_p90_mps": float(np.percentile(errs, 90)) if errs.size else None,
        "velocity_samples": int(errs.size),
        "occlusion_events": len(events),
        "occlusion_persistence_km_median_s": km_median,
        "occlusion_persistence_km_median_reached": km_reached,
        "occlusion_persistence_km_at_1s": kaplan_meier_at(pers, cens, 1.0),
        "occlusion_persistence_median_s": med(pers),
        "occlusion_persistence_median_uncensored_s": med(uncensored),
        "occlusion_events_censored": int(cens.sum()),
        "occlusion_length_median_s": med(lengths),
        "occlusion_events_1s": int((lengths >= 1.0 - 1e-9).sum()),
        # every event, those of agents never held as dynamic included (the figure before)
        "occlusion_events_all": len(every),
        "occlusion_events_undetected": len(every) - len(events),
        "occlusion_persistence_km_median_all_s": km_all,
        "occlusion_persistence_km_at_1s_all": kaplan_meier_at(pers_all, cens_all, 1.0),
        "goals": {
            "moving_visible_dynamic_fraction": ">= 0.8",
            "static_dynamic_fraction": "<= 0.04",
            "velocity_error_median_mps": "<= 1.0",
            "occlusion_persistence_km_median_s": ">= 1.0",
        },
    }
