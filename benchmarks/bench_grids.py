"""Frames per second of the whole grid filter (ground removal, inverse sensor model,
particle prediction/update/birth/resampling, ego and allo rendering), at the default
profile's resolution and at the paper's.

    python benchmarks/bench_grids.py                      # CPU, 2 threads
    python benchmarks/bench_grids.py --threads 1
    python benchmarks/bench_grids.py --device cuda        # on a GPU
    python benchmarks/bench_grids.py --stages             # + where a step's time goes
    python benchmarks/bench_grids.py --paths plain fused  # which paths (default: all three)

Paths, interleaved frame by frame: ``before`` (the code of commit d450395, bitwise the same
grids as ``plain``: a binary search per draw in resampling, each view's image and velocity
rendered on its own, the gathers and sums of ``indexing``), ``indexing`` (the code of commit
afaee50: ``plain`` with particles' cell values gathered by advanced indexing and summed
with ``index_add_``, the same grids bit for bit), ``plain`` (``grids.fused: false``, the reference), ``fused`` (the
step after the measurement compiled, ``grids.fused: true``; its first step, which compiles
or loads the compiled code, is printed apart). Both views are rendered with their
velocity, as ``allogrid grids`` stores them.

Input: lidar sweeps ray-cast from a street scene (``allogrid.grids.toy``: 32 rings, 1,080
azimuths, ~27k points a sweep, like nuScenes' LIDAR_TOP), generated before timing so that
only the filter is measured. Prints the median over frames after a warm-up; with
``--stages``, the share of each labelled part of the step (``grids.measure``, ...) from
``torch.profiler`` over the same frames, run again after the timing (the profiler's own
overhead is not in the frames per second).
"""

from __future__ import annotations

import argparse
import contextlib
import platform
import statistics
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from allogrid.grids import particles, toy, velocity, views
from allogrid.grids.config import default_grids_config
from allogrid.grids.dogm import DynamicGridFilter
from allogrid.grids.scene import render_views

PARAMS = Path(__file__).resolve().parents[1] / "params.yaml"  # every other filter parameter
COPY_MIB = 200  # well beyond any cache
STAGES = ("grids.measure", "grids.predict", "grids.update", "grids.motion", "grids.resample",
          "grids.velocity")

PATHS = ("before", "indexing", "plain", "fused")
PROFILES = {
    # name: (resolution_m, particles, azimuth_bins)
    "default (0.5 m)": (0.5, 100_000, 720),
    "paper (0.1 m)": (0.1, 1_000_000, 2160),
}


def make_filter(profile: str, frames: list, device: torch.device, fused: bool = False) -> DynamicGridFilter:
    res, n_particles, n_az = PROFILES[profile]
    base = default_grids_config(PARAMS)
    cfg = replace(base, resolution_m=res, fused=fused, filter=replace(base.filter, particles=n_particles),
                  sensor=replace(base.sensor, azimuth_bins=n_az))
    return DynamicGridFilter(cfg, frames[0].ego_xy_m, device=device)


def render_separately(filt, ego_v, allo_v, pose, anchor) -> None:
    """The previous rendering: each view's image and velocity sampled on their own, from
    layers built for each (``views.render``, ``velocity.render_velocity``)."""
    for spec, at in ((ego_v, pose), (allo_v, anchor)):
        img = views.quantise(views.render(filt, spec, at))
        velocity.encode(velocity.render_velocity(filt, spec, at), img)


def searchsorted_indices(weight: torch.Tensor, count: int, offset: torch.Tensor) -> torch.Tensor:
    """The previous ``particles.systematic_indices``: a binary search per draw (the same
    indices as the linear pass, ``bench_grid_kernels.py`` checks)."""
    cum = torch.cumsum(weight.double(), dim=0)
    u = (offset + torch.arange(count, device=weight.device, dtype=torch.float64)) * (cum[-1] / count)
    return torch.searchsorted(cum, u, right=True).clamp_(max=weight.shape[0] - 1)


def indexing_gather(cells: torch.Tensor, flat: torch.Tensor) -> torch.Tensor:
    """The previous ``particles.gather``: advanced indexing."""
    return cells.reshape(-1)[flat]


def indexing_cell_sum(flat: torch.Tensor, values: torch.Tensor, n_cells: int) -> torch.Tensor:
    """The previous ``particles.cell_sum``: ``index_add_``."""
    out = torch.zeros(n_cells, device=values.device, dtype=values.dtype)
    out.index_add_(0, flat, values)
    return out


def indexing_take(self: particles.Particles, index: torch.Tensor) -> particles.Particles:
    """The previous ``Particles.take``: advanced indexing."""
    return particles.Particles(self.xy_m[index], self.v_mps[index], self.weight[index], self.age[index],
                               self.evidence[index])


@contextlib.contextmanager
def previous_code(path: str):
    """Within it, the filter runs the code of ``path`` (``before``: the resampling of
    :func:`searchsorted_indices`, and for ``before`` and ``indexing`` the gathers and sums
    by advanced indexing and ``index_add_``); other paths run the present code."""
    saved = (particles.systematic_indices, particles.gather, particles.cell_sum, particles.Particles.take)
    if path == "before":
        particles.systematic_indices = searchsorted_indices
    if path in ("before", "indexing"):
        particles.gather, particles.cell_sum = indexing_gather, indexing_cell_sum
        particles.Particles.take = indexing_take
    try:
        yield
    finally:
        (particles.systematic_indices, particles.gather, particles.cell_sum, particles.Particles.take) = saved


def bench(profile: str, device: torch.device, frames: list, warmup: int, paths: list[str]) -> dict[str, tuple]:
    """Per path: median (whole frame, filter step, views) seconds and the first step's time.

    The paths run interleaved, frame by frame, each on its own filter fed the same sweeps,
    so that a load that comes and goes on a shared machine hits them alike.
    """
    filters = {path: make_filter(profile, frames, device, fused=path == "fused") for path in paths}
    cfg, res = filters[paths[0]].cfg, filters[paths[0]].cfg.resolution_m
    ego_v = views.ego_spec(cfg.size_m, res)
    allo_v = views.allo_spec(cfg.size_m, res, cfg.allo_ahead_m)
    anchor = np.array([*frames[0].ego_xy_m, frames[0].ego_yaw_rad])
    times = {path: ([], [], []) for path in paths}
    first = {}
    for i, fr in enumerate(frames):
        pose = np.array([*fr.ego_xy_m, fr.ego_yaw_rad])
        for path, filt in filters.items():
            if device.type == "cuda":
                torch.cuda.synchronize()
            t0 = time.perf_counter()
            with previous_code(path):
                filt.step(fr.points_ego, fr.sensor_xyz_ego_m, fr.ego_xy_m, fr.ego_yaw_rad, 0.1)
            if device.type == "cuda":
                torch.cuda.synchronize()
            t1 = time.perf_counter()
            if path == "before":
                render_separately(filt, ego_v, allo_v, pose, anchor)
            else:
                render_views(filt, [(ego_v, pose), (allo_v, anchor)])
            t2 = time.perf_counter()
            first.setdefault(path, t1 - t0)
            if i >= warmup:
                for k, t in enumerate((t2 - t0, t1 - t0, t2 - t1)):
                    times[path][k].append(t)
    return {path: (*(statistics.median(t) for t in times[path]), first[path]) for path in paths}


def stage_shares(profile: str, device: torch.device, frames: list, warmup: int, fused: bool) -> dict[str, tuple[float, float]]:
    """Per labelled stage: (host ms, device ms) per step, from torch.profiler."""
    from torch.profiler import ProfilerActivity
    from torch.profiler import profile as torch_profile

    filt = make_filter(profile, frames, device, fused)
    for fr in frames[:warmup]:
        filt.step(fr.points_ego, fr.sensor_xyz_ego_m, fr.ego_xy_m, fr.ego_yaw_rad, 0.1)
    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if device.type == "cuda" else [])
    timed = frames[warmup:]
    with torch_profile(activities=activities) as prof:
        for fr in timed:
            filt.step(fr.points_ego, fr.sensor_xyz_ego_m, fr.ego_xy_m, fr.ego_yaw_rad, 0.1)
        if device.type == "cuda":
            torch.cuda.synchronize()
    out = {}
    for ev in prof.key_averages():
        if ev.key in STAGES:
            host, dev = out.get(ev.key, (0.0, 0.0))
            dev_us = getattr(ev, "device_time_total", getattr(ev, "cuda_time_total", 0.0))
            out[ev.key] = (host + ev.cpu_time_total / 1e3 / len(timed), dev + dev_us / 1e3 / len(timed))
    return out


def copy_bandwidth_gbs(device: torch.device, mib: int = COPY_MIB) -> float:
    """Read + write rate of a large tensor copy: the ceiling of a memory-bound filter step."""
    x = torch.rand(mib * 2**20 // 4, device=device)
    y = torch.empty_like(x)
    times = []
    for _ in range(7):
        if device.type == "cuda":
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        y.copy_(x)
        if device.type == "cuda":
            torch.cuda.synchronize()
        times.append(time.perf_counter() - t0)
    return 2 * x.numel() * 4 / statistics.median(times) / 1e9


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--profiles", nargs="+", default=list(PROFILES), choices=list(PROFILES))
    parser.add_argument("--paths", nargs="+", default=list(PATHS), choices=PATHS,
                        help="plain: grids.fused false; fused: true; indexing: plain with the gathers and sums of "
                             "afaee50; before: the code of d450395 (binary-search resampling, each view rendered on "
                             "its own, indexing's gathers); ratios are against the first")
    parser.add_argument("--stages", action="store_true",
                        help="also print where a step's time goes (the plain path's, if timed)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    name = torch.cuda.get_device_name(0) if device.type == "cuda" else platform.processor() or platform.machine()
    print(f"device: {device} ({name}); torch {torch.__version__}; threads {torch.get_num_threads()}")
    print(f"memory: a {COPY_MIB} MiB tensor copy moves {copy_bandwidth_gbs(device):.1f} GB/s (read + write)")
    world = toy.street_scene()
    frames = list(world.frames((0.0, 0.0), (8.0, 0.0), 0.0, args.frames + args.warmup))
    print(f"input: {len(frames)} sweeps, median {int(np.median([len(f.points_ego) for f in frames]))} points each")
    for profile in args.profiles:
        results = bench(profile, device, frames, args.warmup, args.paths)
        res, n_particles, n_az = PROFILES[profile]
        cells = int(round(default_grids_config(PARAMS).filter_size_m / res))
        print(f"{profile}: filter {cells}x{cells} cells, {n_particles:,} particles, both views with their "
              f"velocity, median of {args.frames} frames:")
        for path, (total, filt, rendering, first) in results.items():
            print(f"    {path:19s} {1 / total:6.1f} frames/s ({total * 1e3:6.1f} ms): filter step "
                  f"{filt * 1e3:6.1f} ms, views {rendering * 1e3:5.1f} ms; first step {first:5.1f} s")
        ref = args.paths[0]
        for path in args.paths[1:]:
            print(f"    {path} against {ref}: whole frame x{results[ref][0] / results[path][0]:.2f} as fast, "
                  f"filter step x{results[ref][1] / results[path][1]:.2f}, views x{results[ref][2] / results[path][2]:.2f}")
        if args.stages:
            shares = stage_shares(profile, device, frames, args.warmup, fused=args.paths == ["fused"])
            total_host = sum(h for h, _ in shares.values()) or 1.0
            for name in STAGES:
                host, dev = shares.get(name, (0.0, 0.0))
                extra = f", device {dev:6.2f} ms" if device.type == "cuda" else ""
                print(f"    {name:16s} host {host:6.1f} ms ({100 * host / total_host:4.1f} %){extra}")


if __name__ == "__main__":
    main()
