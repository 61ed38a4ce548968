"""Frames per second of the whole grid filter (ground removal, inverse sensor model,
particle prediction/update/birth/resampling, ego and allo rendering), at the default
profile's resolution and at the paper's; and the whole ``allogrid grids`` job on a 20 s
synthetic scene.

    python benchmarks/bench_grids.py                        # CPU, 2 threads: numba against unsorted
    python benchmarks/bench_grids.py --threads 1 --profiles "default (0.5 m)"
    python benchmarks/bench_grids.py --paths numba torch    # the new path against its reference
    python benchmarks/bench_grids.py --stages               # + where a frame's time goes
    python benchmarks/bench_grids.py --device cuda          # on a GPU: torch against unsorted
    python benchmarks/bench_grids.py --scene                # the whole job; last, one line per profile

Paths, interleaved frame by frame, each on its own filter fed the same sweeps: ``numba``
(``grids.backend: numba``, the CPU default: particles in cell order, compiled loops,
views sampled from the cells), ``torch`` (``grids.backend: torch``: the reference, the same
particle order in torch operations) and ``unsorted`` (the torch path with the particles
left in the order resampling gives them, as the filter ran before they were kept in cell
order: the previous default). Both views are rendered with their velocity, as
``allogrid grids`` stores them. Ratios are against the last path named.

Input: lidar sweeps ray-cast from a street scene (``allogrid.grids.toy``: 32 rings, 1,080
azimuths, ~27k points a sweep, like nuScenes' LIDAR_TOP), generated before timing so that
only the filter is measured. Prints the median over frames after a warm-up, and each
path's first step apart (numba: loading its compiled kernels from the cache, or compiling
them). ``--stages``: the mean time of each part of a frame (numba: its compiled passes,
with their CPU time; torch paths: the ``torch.profiler`` labels), run again after the timing.

``--scene``: generates a one-scene synthetic dataroot (the project's own generator, default
parameters, 20 s) and times ``allogrid grids`` on it as a separate process (start, import,
read, filter, views, scoring, writing) once per profile: ``paper (0.1 m)`` with the paper
profile's ``grids`` section, ``default (0.5 m)`` with the default's.
"""

from __future__ import annotations

import argparse
import contextlib
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from allogrid.grids import particles, toy, views
from allogrid.grids.config import default_grids_config
from allogrid.grids.dogm import DynamicGridFilter
from allogrid.grids.scene import render_views

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / "params.yaml"  # every other filter parameter
COPY_MIB = 200  # well beyond any cache
STAGES = ("grids.measure", "grids.predict", "grids.update", "grids.motion", "grids.resample",
          "grids.velocity")
# the numba path's parts: (module, function) timed by wrapping
NUMBA_STAGES = (("sensor_kernels", "measurement_masses"), ("dogm", "DynamicGridFilter._draw"),
                ("ordered_kernels", "predict"), ("ordered_kernels", "counting_sort"),
                ("ordered_kernels", "update"), ("ordered_kernels", "newborn_starts"),
                ("ordered_kernels", "velocity_table"), ("ordered_kernels", "pool_total"),
                ("ordered_kernels", "resample"), ("view_kernels", "render_views"))

PATHS = ("numba", "torch", "unsorted")
PROFILES = {
    # name: (resolution_m, particles, azimuth_bins, the profile whose grids and sequence sections the scene job runs)
    "default (0.5 m)": (0.5, 100_000, 720, "params.yaml"),
    "paper (0.1 m)": (0.1, 1_000_000, 2160, "params/paper.yaml"),
}


def make_filter(profile: str, frames: list, device: torch.device, path: str) -> DynamicGridFilter:
    res, n_particles, n_az, _ = PROFILES[profile]
    base = default_grids_config(PARAMS)
    cfg = replace(base, resolution_m=res, backend="numba" if path == "numba" else "torch",
                  filter=replace(base.filter, particles=n_particles), sensor=replace(base.sensor, azimuth_bins=n_az))
    return DynamicGridFilter(cfg, frames[0].ego_xy_m, device=device)


@contextlib.contextmanager
def previous_code(path: str):
    """Within it, ``unsorted`` runs the torch step without keeping the particles in cell
    order (no sort after the prediction, newborns appended); other paths run as they are."""
    saved = (particles.sort_by_cell, particles.merge_by_cell)
    if path == "unsorted":
        particles.sort_by_cell = lambda p, flat, inside, n: (p, flat, inside, flat)
        particles.merge_by_cell = lambda a, a_key, b, b_key: particles.Particles.cat(a, b)
    try:
        yield
    finally:
        particles.sort_by_cell, particles.merge_by_cell = saved


def bench(profile: str, device: torch.device, frames: list, warmup: int, paths: list[str]) -> dict[str, tuple]:
    """Per path: median (whole frame, filter step, views, the process's CPU time for the
    frame) seconds and the first step's time. With one thread the CPU time is what a frame
    costs a quiet core, whatever share of it a loaded machine gives the benchmark.

    The paths run interleaved, frame by frame, each on its own filter fed the same sweeps,
    so that a load that comes and goes on a shared machine hits them alike.
    """
    filters = {path: make_filter(profile, frames, device, path) for path in paths}
    cfg, res = filters[paths[0]].cfg, filters[paths[0]].cfg.resolution_m
    ego_v = views.ego_spec(cfg.size_m, res)
    allo_v = views.allo_spec(cfg.size_m, res, cfg.allo_ahead_m)
    anchor = np.array([*frames[0].ego_xy_m, frames[0].ego_yaw_rad])
    times = {path: ([], [], [], []) for path in paths}
    first = {}
    for i, fr in enumerate(frames):
        pose = np.array([*fr.ego_xy_m, fr.ego_yaw_rad])
        for path, filt in filters.items():
            if device.type == "cuda":
                torch.cuda.synchronize()
            t0, c0 = time.perf_counter(), time.process_time()
            with previous_code(path):
                filt.step(fr.points_ego, fr.sensor_xyz_ego_m, fr.ego_xy_m, fr.ego_yaw_rad, 0.1)
            if device.type == "cuda":
                torch.cuda.synchronize()
            t1 = time.perf_counter()
            render_views(filt, [(ego_v, pose), (allo_v, anchor)])
            t2, c2 = time.perf_counter(), time.process_time()
            first.setdefault(path, t1 - t0)
            if i >= warmup:
                for k, t in enumerate((t2 - t0, t1 - t0, t2 - t1, c2 - c0)):
                    times[path][k].append(t)
    return {path: (*(statistics.median(t) for t in times[path]), first[path]) for path in paths}


def torch_stages(profile: str, device: torch.device, frames: list, warmup: int, path: str) -> dict[str, float]:
    """Per labelled stage of a torch path: host ms per step, from torch.profiler."""
    from torch.profiler import ProfilerActivity
    from torch.profiler import profile as torch_profile

    filt = make_filter(profile, frames, device, path)
    with previous_code(path):
        for fr in frames[:warmup]:
            filt.step(fr.points_ego, fr.sensor_xyz_ego_m, fr.ego_xy_m, fr.ego_yaw_rad, 0.1)
        activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if device.type == "cuda" else [])
        timed = frames[warmup:]
        with torch_profile(activities=activities) as prof:
            for fr in timed:
                filt.step(fr.points_ego, fr.sensor_xyz_ego_m, fr.ego_xy_m, fr.ego_yaw_rad, 0.1)
            if device.type == "cuda":
                torch.cuda.synchronize()
    return {ev.key: ev.cpu_time_total / 1e3 / len(timed) for ev in prof.key_averages() if ev.key in STAGES}


def numba_stages(profile: str, frames: list, warmup: int) -> dict[str, str]:
    """Mean ms per frame of each compiled pass of the numba path (and its random draws
    and views), each timed by wrapping it, over the frames after the warm-up: wall time,
    and the process's CPU time in brackets (on a shared machine the wall time grows with
    the load, the CPU time much less; a pass that keeps both threads busy has about twice
    its wall time)."""
    import importlib

    filt = make_filter(profile, frames, torch.device("cpu"), "numba")
    cfg, res = filt.cfg, filt.cfg.resolution_m
    requests = [views.ego_spec(cfg.size_m, res), views.allo_spec(cfg.size_m, res, cfg.allo_ahead_m)]
    anchor = np.array([*frames[0].ego_xy_m, frames[0].ego_yaw_rad])
    spent: dict[str, list[tuple[float, float]]] = {}
    saved = []
    for module_name, name in NUMBA_STAGES:
        owner = importlib.import_module(f"allogrid.grids.{module_name}")
        *outer, attr = name.split(".")
        for part in outer:
            owner = getattr(owner, part)
        original = getattr(owner, attr)
        saved.append((owner, attr, original))

        def timed(*args, _f=original, _name=attr, **kwargs):
            t0, c0 = time.perf_counter(), time.process_time()
            out = _f(*args, **kwargs)
            spent.setdefault(_name, []).append((time.perf_counter() - t0, time.process_time() - c0))
            return out

        setattr(owner, attr, timed)
    try:
        for i, fr in enumerate(frames):
            if i == warmup:
                spent.clear()
            filt.step(fr.points_ego, fr.sensor_xyz_ego_m, fr.ego_xy_m, fr.ego_yaw_rad, 0.1)
            pose = np.array([*fr.ego_xy_m, fr.ego_yaw_rad])
            render_views(filt, [(requests[0], pose), (requests[1], anchor)])
    finally:
        for owner, attr, original in saved:
            setattr(owner, attr, original)
    per_frame = len(frames) - warmup
    return {name: f"{sum(w for w, _ in t) / per_frame * 1e3:.1f} ({sum(c for _, c in t) / per_frame * 1e3:.1f})"
            for name, t in spent.items()}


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


def scene_job_params(base: dict, profile: str) -> dict:
    """``base`` with the profile's grids and sequence sections over its own.

    A profile names only the keys it changes. The sequence section sets the windows a
    scene's file holds (the paper's stride of 35 frames makes 5 disjoint windows of a 20 s
    scene, the default's 15 overlapping ones, each window's allo views rendered and stored
    apart), so without it the paper's row would time another job than the paper's."""
    import yaml

    from allogrid.params import merge

    overlay = yaml.safe_load((ROOT / PROFILES[profile][3]).read_text())
    return dict(base, grids=merge(base["grids"], overlay.get("grids", {})),
                sequence=merge(base["sequence"], overlay.get("sequence", {})))


def scene_job(profiles: list[str], threads: int, device: str, work: Path) -> dict[str, float]:
    """Seconds of ``allogrid grids`` on one generated 20 s scene, per profile (a fresh
    process each: start, import, compiled-code cache, read, filter, views, scoring, writing)."""
    import yaml

    base = yaml.safe_load(PARAMS.read_text())
    base["dataset"]["root"] = str(work / "synth")
    base["synth"].update(scenes_train=1, scenes_test=1)
    params = work / "params.yaml"
    params.write_text(yaml.safe_dump(base))
    subprocess.run([sys.executable, "-m", "allogrid.cli", "synth", "--params", str(params)], check=True)
    import json

    scenes = json.loads((work / "synth" / base["dataset"]["version"] / "scene.json").read_text())
    scene = sorted(s["name"] for s in scenes if "test" in s["name"])[0]
    out = {}
    for profile in profiles:
        job = scene_job_params(base, profile)
        job_params = work / f"params-{PROFILES[profile][0]}.yaml"
        job_params.write_text(yaml.safe_dump(job))
        grid = work / f"{scene}-{PROFILES[profile][0]}.npz"
        for stale in (grid, grid.with_name(grid.name.removesuffix(".npz") + ".accuracy.json")):
            stale.unlink(missing_ok=True)
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "allogrid.cli", "grids", "--params", str(job_params), "--scene", scene,
                        "--out", str(grid), "--threads", str(threads), "--device", device], check=True)
        out[profile] = time.perf_counter() - t0
        print(f"    {profile}: {scene}, {out[profile]:.1f} s", flush=True)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--profiles", nargs="+", default=list(PROFILES), choices=list(PROFILES))
    parser.add_argument("--paths", nargs="+", default=None, choices=PATHS,
                        help="numba: grids.backend numba; torch: grids.backend torch (the reference, in cell order); "
                             "unsorted: torch without the cell order (the previous default). Ratios against the "
                             "last one. Default: numba unsorted (cuda: torch unsorted)")
    parser.add_argument("--stages", action="store_true", help="also print where a frame's time goes, per path")
    parser.add_argument("--scene", action="store_true",
                        help="time the whole `allogrid grids` job on a generated 20 s scene instead")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    name = torch.cuda.get_device_name(0) if device.type == "cuda" else platform.processor() or platform.machine()
    print(f"device: {device} ({name}); torch {torch.__version__}; threads {torch.get_num_threads()}")
    if args.scene:
        with tempfile.TemporaryDirectory(prefix="bench-grids-") as work:
            seconds = scene_job(args.profiles, args.threads, args.device, Path(work))
        for profile, s in seconds.items():
            print(f"scene {profile}: {s:.1f} s")
        return
    paths = args.paths or (["torch", "unsorted"] if device.type == "cuda" else ["numba", "unsorted"])
    print(f"memory: a {COPY_MIB} MiB tensor copy moves {copy_bandwidth_gbs(device):.1f} GB/s (read + write)")
    world = toy.street_scene()
    frames = list(world.frames((0.0, 0.0), (8.0, 0.0), 0.0, args.frames + args.warmup))
    print(f"input: {len(frames)} sweeps, median {int(np.median([len(f.points_ego) for f in frames]))} points each")
    for profile in args.profiles:
        results = bench(profile, device, frames, args.warmup, paths)
        res, n_particles = PROFILES[profile][:2]
        cells = int(round(default_grids_config(PARAMS).filter_size_m / res))
        print(f"{profile}: filter {cells}x{cells} cells, {n_particles:,} particles, both views with their "
              f"velocity, median of {args.frames} frames:")
        for path, (total, filt, rendering, cpu, first) in results.items():
            print(f"    {path:9s} {1 / total:6.1f} frames/s ({total * 1e3:6.1f} ms): filter step "
                  f"{filt * 1e3:6.1f} ms, views {rendering * 1e3:5.1f} ms; CPU time {cpu * 1e3:6.1f} ms; "
                  f"first step {first:5.1f} s")
        ref = paths[-1]
        for path in paths[:-1]:
            print(f"    {path} against {ref}: whole frame x{results[ref][0] / results[path][0]:.2f} as fast, "
                  f"filter step x{results[ref][1] / results[path][1]:.2f}, views x{results[ref][2] / results[path][2]:.2f}, "
                  f"CPU time x{results[ref][3] / results[path][3]:.2f}")
        if args.stages:
            for path in paths:
                shares = (numba_stages(profile, frames, args.warmup) if path == "numba"
                          else torch_stages(profile, device, frames, args.warmup, path))
                print(f"    {path} stages, ms a frame{' (CPU ms)' if path == 'numba' else ''}: "
                      + ", ".join(f"{k} {v:.1f}" if isinstance(v, float) else f"{k} {v}" for k, v in shares.items()))


if __name__ == "__main__":
    main()
