"""Frames per second of the whole grid filter (ground removal, inverse sensor model,
particle prediction/update/birth/resampling, ego and allo rendering), at the default
profile's resolution and at the paper's.

    python benchmarks/bench_grids.py                      # CPU, 2 threads
    python benchmarks/bench_grids.py --threads 1
    python benchmarks/bench_grids.py --device cuda        # on a GPU

Input: lidar sweeps ray-cast from a street scene (``allogrid.grids.toy``: 32 rings, 1,080
azimuths, ~27k points a sweep, like nuScenes' LIDAR_TOP), generated before timing so that
only the filter is measured. Prints the median over frames after a warm-up.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from dataclasses import replace

import numpy as np
import torch

from allogrid.grids import toy, views
from allogrid.grids.config import FilterConfig, GridsConfig, SensorConfig
from allogrid.grids.dogm import DynamicGridFilter

PROFILES = {
    # name: (resolution_m, particles, azimuth_bins)
    "default (0.5 m)": (0.5, 100_000, 720),
    "paper (0.1 m)": (0.1, 1_000_000, 2160),
}


def bench(profile: str, device: torch.device, frames: list, warmup: int) -> tuple[float, float]:
    res, n_particles, n_az = PROFILES[profile]
    base = GridsConfig()
    cfg = replace(base, resolution_m=res, filter=replace(FilterConfig(), particles=n_particles),
                  sensor=replace(SensorConfig(), azimuth_bins=n_az))
    ego_v = views.ego_spec(cfg.size_m, res)
    allo_v = views.allo_spec(cfg.size_m, res, cfg.allo_ahead_m)
    filt = DynamicGridFilter(cfg, frames[0].ego_xy_m, device=device)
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--profiles", nargs="+", default=list(PROFILES), choices=list(PROFILES))
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    name = torch.cuda.get_device_name(0) if device.type == "cuda" else platform.processor() or platform.machine()
    print(f"device: {device} ({name}); torch {torch.__version__}; threads {torch.get_num_threads()}")
    world = toy.street_scene()
    frames = list(world.frames((0.0, 0.0), (8.0, 0.0), 0.0, args.frames + args.warmup))
    print(f"input: {len(frames)} sweeps, median {int(np.median([len(f.points_ego) for f in frames]))} points each")
    for profile in args.profiles:
        total, filt = bench(profile, device, frames, args.warmup)
        res, n_particles, n_az = PROFILES[profile]
        cells = int(round(GridsConfig().filter_size_m / res))
        print(f"{profile:16s} filter {cells}x{cells} cells, {n_particles:,} particles: "
              f"{1 / total:6.1f} frames/s with both views ({total * 1e3:6.1f} ms), "
              f"filter step alone {filt * 1e3:6.1f} ms (median of {args.frames})")


if __name__ == "__main__":
    main()
