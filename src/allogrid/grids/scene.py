"""One filter run over one scene, rendered into its windows (sequences) and scored.

Windows: T = ``frames_in + frames_out`` frames; the first starts after ``warmup_s`` (the
filter needs a few frames before its evidence means anything), the next ones every
``window_stride`` frames, as long as they fit in the scene. Each frame's ego view is
rendered once; its allo view once per window it belongs to (windows overlap when the
stride is shorter than T, and each window has its own anchor). Each view comes with the
filter's per-cell velocity in that view's image axes (``allogrid.grids.velocity``).

A gap in the sweep chain (a tick of the ``dt_s`` clock without a frame, or a frame more
than ``frame_clock.TOLERANCE_S`` off its tick) ends every window open across it, unmade;
the filter predicts over the real elapsed time there, and the next window starts
``warmup_s`` after the gap, on the stride counted from there. The gaps and the windows
dropped are in ``SceneResult.extra`` (the grid file's meta, the log).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np
import torch

from allogrid.data import frame_clock
from allogrid.grids import common_region, velocity, views
from allogrid.grids.accuracy import AccuracyScorer
from allogrid.grids.config import GridsConfig, WindowConfig
from allogrid.grids.dogm import DynamicGridFilter
from allogrid.progress import progress

log = logging.getLogger(__name__)


@dataclass
class _Window:
    start: int
    ego: np.ndarray
    allo: np.ndarray
    ego_velocity: np.ndarray
    allo_velocity: np.ndarray
    pose: np.ndarray
    stamp: np.ndarray
    filled: int = 0


@dataclass
class SceneResult:
    arrays: dict[str, np.ndarray]
    accuracy: dict | None
    frames: int
    filter_s: float  # time spent in filter steps
    total_s: float
    extra: dict = field(default_factory=dict)


@dataclass
class _Gaps:
    """The scene's gaps so far (``allogrid.data.frame_clock``): where windows may start,
    what was dropped and why."""

    dt_s: float
    resume: int = 0  # the first frame after the latest gap
    first_us: int | None = None
    previous: tuple[int, int] | None = None  # (tick, timestamp [us]) of the frame before
    found: list = field(default_factory=list)
    dropped_at_gap: int = 0

    def step(self, k: int, timestamp_us: int, open_windows: list) -> float:
        """The filter's time step to frame ``k``; at a gap (a skipped tick, or a frame off its
        tick by more than the tolerance) the open windows are dropped."""
        if self.first_us is None:
            self.first_us = timestamp_us
        tick, off_s = frame_clock.tick_of(timestamp_us, self.first_us, self.dt_s)
        previous, self.previous = self.previous, (tick, timestamp_us)
        if previous is None:
            return self.dt_s
        if tick == previous[0] + 1 and abs(off_s) <= frame_clock.TOLERANCE_S:
            return self.dt_s
        step = (timestamp_us - previous[1]) * 1e-6
        self.found.append({"after_frame": k - 1, "step_s": round(step, 6)})
        self.dropped_at_gap += len(open_windows)
        log.warning("frames %d and %d are %.3f s apart, not %.3f s +- %.3f s (a gap in the sweep chain): "
                    "%d window(s) open across it dropped", k - 1, k, step, self.dt_s, frame_clock.TOLERANCE_S,
                    len(open_windows))
        open_windows.clear()
        self.resume = k
        return step

    def opens_window(self, k: int, wcfg: WindowConfig) -> bool:
        since = k - self.resume - wcfg.first_frame
        return since >= 0 and since % wcfg.window_stride == 0


def run_scene(
    frames: Iterable,
    cfg: GridsConfig,
    wcfg: WindowConfig,
    device="cpu",
    boxes_at: Callable[[int], object] | None = None,
    static_lookup: Callable[[np.ndarray], np.ndarray] | None = None,
    n_frames_hint: int | None = None,
) -> SceneResult:
    """Run the filter over ``frames`` (objects with the fields of ``reader.Frame``).

    ``boxes_at(timestamp_us)`` (truth boxes) and ``static_lookup`` turn on scoring.
    """
    t_start = time.perf_counter()
    ego_spec = views.ego_spec(cfg.size_m, cfg.resolution_m)
    allo_spec = views.allo_spec(cfg.size_m, cfg.resolution_m, cfg.allo_ahead_m)
    h = ego_spec.cells
    T = wcfg.frames
    filt = None
    scorer = None
    if boxes_at is not None and static_lookup is not None:
        scorer = AccuracyScorer(cfg.accuracy, static_lookup, cfg.sensor.max_range_m)
    open_windows: list[_Window] = []
    done: list[_Window] = []
    gaps = _Gaps(wcfg.dt_s)
    filter_s = 0.0
    k = -1
    for k, frame in enumerate(progress(frames, total=n_frames_hint, desc="grids", unit="frame")):
        pose = np.array([frame.ego_xy_m[0], frame.ego_xy_m[1], frame.ego_yaw_rad], dtype=np.float64)
        if filt is None:
            filt = DynamicGridFilter(cfg, frame.ego_xy_m, device=device)
        dt_s = gaps.step(k, frame.timestamp_us, open_windows)
        t0 = time.perf_counter()
        info = filt.step(frame.points_ego, frame.sensor_xyz_ego_m, frame.ego_xy_m, frame.ego_yaw_rad, dt_s)
        if filt.device.type == "cuda":
            torch.cuda.synchronize()
        filter_s += time.perf_counter() - t0
        if scorer is not None:
            scorer.update(frame.timestamp_us * 1e-6, filt, info.hits, boxes_at(frame.timestamp_us),
                          frame.ego_xy_m, info.m_free)
        if gaps.opens_window(k, wcfg):
            open_windows.append(_Window(
                k, np.zeros((T, 3, h, h), np.uint8), np.zeros((T, 3, h, h), np.uint8),
                np.zeros((T, 2, h, h), velocity.DTYPE), np.zeros((T, 2, h, h), velocity.DTYPE),
                np.zeros((T, 3)), np.zeros(T, np.int64)))
        if not open_windows:
            continue
        anchors = [win.pose[0] if win.filled > 0 else pose for win in open_windows]
        rendered = render_views(filt, [(ego_spec, pose)] + [(allo_spec, a) for a in anchors])
        ego_img, ego_vel = rendered[0]
        for win, (allo_img, allo_vel) in zip(open_windows, rendered[1:], strict=True):
            i = win.filled
            win.ego[i] = ego_img
            win.ego_velocity[i] = ego_vel
            win.allo[i] = allo_img
            win.allo_velocity[i] = allo_vel
            win.pose[i] = pose
            win.stamp[i] = frame.timestamp_us
            win.filled += 1
        done.extend(w for w in open_windows if w.filled == T)
        open_windows = [w for w in open_windows if w.filled < T]
    n_frames = k + 1
    if open_windows:
        log.info("dropping %d window(s) that do not fit in the scene's %d frames", len(open_windows), n_frames)
    arrays = _stack(done, allo_spec, ego_spec, T, h)
    accuracy = scorer.result() if scorer is not None else None
    extra = {"frame_gaps": gaps.found,
             "windows_dropped": {"at_gap": gaps.dropped_at_gap, "at_scene_end": len(open_windows)}}
    return SceneResult(arrays, accuracy, n_frames, filter_s, time.perf_counter() - t_start, extra)


def render_views(filt, requests) -> list[tuple[np.ndarray, np.ndarray]]:
    """The stored image (uint8, (3, H, W)) and velocity (float16, (2, H, W)) of each
    ``(spec, pose)`` view of the filter's present state.

    On the torch path all views of a frame are sampled together from layers built once
    (``views.sample_views``): per view, building the layers of the whole filter grid cost
    more than sampling them. The numba path samples each pixel from the cells directly, their
    values side by side (``allogrid.grids.view_kernels``).
    """
    if filt.backend == "numba":
        from allogrid.grids import view_kernels

        return view_kernels.render_views(filt, requests)
    layers = torch.stack([*views.image_layers(filt), *velocity.velocity_layers(filt)])
    out = []
    for samples, (_, pose) in zip(views.sample_views(filt, layers, requests), requests, strict=True):
        img = views.quantise(views.image_from_samples(samples[:4]))
        out.append((img, velocity.encode(velocity.velocity_from_samples(samples[4:], float(pose[2])), img)))
    return out


def _stack(done: list[_Window], allo_spec, ego_spec, T: int, h: int) -> dict[str, np.ndarray]:
    s = len(done)
    arrays = {
        "ego": np.stack([w.ego for w in done]) if s else np.zeros((0, T, 3, h, h), np.uint8),
        "allo": np.stack([w.allo for w in done]) if s else np.zeros((0, T, 3, h, h), np.uint8),
        "ego_velocity": (np.stack([w.ego_velocity for w in done]) if s
                         else np.zeros((0, T, 2, h, h), velocity.DTYPE)),
        "allo_velocity": (np.stack([w.allo_velocity for w in done]) if s
                          else np.zeros((0, T, 2, h, h), velocity.DTYPE)),
        "window_start": np.array([w.start for w in done], dtype=np.int32),
        "ego_pose": np.stack([w.pose for w in done]) if s else np.zeros((0, T, 3)),
        "timestamp_us": np.stack([w.stamp for w in done]) if s else np.zeros((0, T), np.int64),
    }
    arrays["anchor_pose"] = arrays["ego_pose"][:, 0].copy()
    arrays["common_allo"] = (np.stack([common_region.common_allo(allo_spec, ego_spec, w.pose[0], w.pose) for w in done])
                             if s else np.zeros((0, T, h, h), bool))
    arrays["common_ego"] = (np.stack([common_region.common_ego(allo_spec, ego_spec, w.pose[0], w.pose) for w in done])
                            if s else np.zeros((0, T, h, h), bool))
    return arrays
