"""Frames per second of the whole grid filter (ground removal, inverse sensor model,
particle prediction/update/birth/resampling, ego and allo rendering), at the default
profile's resolution and at the paper's.

    python benchmarks/bench_grids.py                      # CPU, 2 threads
    python benchmarks/bench_grids.py --threads 1
    python benchmarks/bench_grids.py --device cuda        # on a GPU
    python benchmarks/bench_grids.py --stages             # + where a step's time goes

Input: lidar sweeps ray-cast from a street scene (``allogrid.grids.toy``: 32 rings, 1,080
azimuths, ~27k points a sweep, like nuScenes' LIDAR_TOP), generated before timing so that
only the filter is measured. Prints the median over frames after a warm-up; with
``--stages``, the share of each labelled part of the step (``grids.measure``, ...) from
``torch.profiler`` over the same frames, run again after the timing (the profiler's own
overhead is not in the frames per second).
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from allogrid.grids import toy, views
from allogrid.grids.config import default_grids_config
from allogrid.grids.dogm import DynamicGridFilter

PARAMS = Path(__file__).resolve().parents[1] / "params.yaml"  # every other filter parameter
COPY_MIB = 200  # well beyond any cache
STAGES = ("grids.measure", "grids.predict", "grids.update", "grids.motion", "grids.resample",
          "grids.velocity")

PROFILES = {
    # name: (resolution_m, particles, azimuth_bins)
    "default (0.5 m)": (0.5, 100_000, 720),
    "paper (0.1 m)": (0.1, 1_000_000, 2160),
}


def make_filter(profile: str, frames: list, device: torch.device) -> DynamicGridFilter:
    res, n_particles, n_az = PROFILES[profile]
    base = default_grids_config(PARAMS)
    cfg = replace(base, resolution_m=res, filter=replace(base.filter, particles=n_particles),
                  sensor=replace(base.sensor, azimuth_bins=n_az))
    return DynamicGridFilter(cfg, frames[0].ego_xy_m, device=device)


def bench(profile: str, device: torch.device, frames: list, warmup: int) -> tuple[float, float]:
    filt = make_filter(profile, frames, device)
    cfg, res = filt.cfg, filt.cfg.resolution_m
    ego_v = views.ego_spec(cfg.size_m, res)
    allo_v = views.allo_spec(cfg.size_m, res, cfg.allo_ahead_m)
    anchor = np.array([*frames[0].ego_xy_m, frames[0].ego_yaw_rad])
    times, filter_only = [], []
    for i, fr in enumerate(frames):
        pose = np.array([*fr.ego_xy_m, fr.ego_yaw_rad])
        if device.type == "cuda":
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        filt.step(fr.points_ego, fr.sensor_xyz_ego_m, fr.ego_xy_m, fr.ego_yaw_rad, 0.1)
        if device.type == "cuda":
            torch.cuda.synchronize()
        t1 = time.perf_counter()
        views.quantise(views.render(filt, ego_v, pose))
        views.quantise(views.render(filt, allo_v, anchor))
        t2 = time.perf_counter()
        if i >= warmup:
            filter_only.append(t1 - t0)
            times.append(t2 - t0)
    return statistics.median(times), statistics.median(filter_only)


def stage_shares(profile: str, device: torch.device, frames: list, warmup: int) -> dict[str, tuple[float, float]]:
    """Per labelled stage: (host ms, device ms) per step, from torch.profiler."""
    from torch.profiler import ProfilerActivity
    from torch.profiler import profile as torch_profile

    filt = make_filter(profile, frames, device)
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
    parser.add_argument("--stages", action="store_true", help="also print where a step's time goes")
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
        total, filt = bench(profile, device, frames, args.warmup)
        res, n_particles, n_az = PROFILES[profile]
        cells = int(round(default_grids_config(PARAMS).filter_size_m / res))
        print(f"{profile:16s} filter {cells}x{cells} cells, {n_particles:,} particles: "
              f"{1 / total:6.1f} frames/s with both views ({total * 1e3:6.1f} ms), "
              f"filter step alone {filt * 1e3:6.1f} ms (median of {args.frames})")
        if args.stages:
            shares = stage_shares(profile, device, frames, args.warmup)
            total_host = sum(h for h, _ in shares.values()) or 1.0
            for name in STAGES:
                host, dev = shares.get(name, (0.0, 0.0))
                extra = f", device {dev:6.2f} ms" if device.type == "cuda" else ""
                print(f"    {name:16s} host {host:6.1f} ms ({100 * host / total_host:4.1f} %){extra}")


if __name__ == "__main__":
    main()
