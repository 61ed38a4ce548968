"""Seconds to generate one synthetic 20 s scene (401 sweeps at 20 Hz), on one core, and
how fast the reader gives its frames back.

    python benchmarks/bench_synth.py [--repeats 3] [--params params.yaml]

Times each part of ``build_scene`` (world and traffic, lidar casting, writing sweeps and
records, the static-truth raster) with numpy's thread pools pinned to one thread, then the
reader's 10 Hz frames of the scene. Prints the median of the repeats, wall-clock and CPU
time (the CPU figure is the one to trust on a shared machine); nothing is asserted.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # before numpy is imported: one core, the budget the speed goal is set for

import argparse  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from allogrid import params as P  # noqa: E402
from allogrid.data.synth import scene as scene_mod  # noqa: E402
from allogrid.data.synth.lidar import LidarModel  # noqa: E402
from allogrid.data.synth.world import rasterise  # noqa: E402


def one_scene(cfg: dict, index: int, out: Path) -> dict[str, float]:
    from allogrid.data.synth.dataroot import build_scene

    t0 = time.perf_counter()
    sim = scene_mod.simulate_scene(cfg, "train", index)
    t1 = time.perf_counter()
    model, static = LidarModel.from_params(cfg), sim.world.segments()
    rng = scene_mod.scene_rng(cfg["seed"], "train", index, 1)
    n_points = [len(scene_mod.sweep_points(sim, k, model, static, rng)[0]) for k in range(sim.n_sweeps)]
    t2 = time.perf_counter()
    rasterise(sim.world, cfg["truth_resolution_m"])
    t3, c3 = time.perf_counter(), time.process_time()
    build_scene(cfg, "train", index, out)  # everything again, as `allogrid synth` runs it
    t4, c4 = time.perf_counter(), time.process_time()
    return {"simulate": t1 - t0, "lidar": t2 - t1, "raster": t3 - t2, "build_scene": t4 - t3, "build_cpu": c4 - c3,
            "points_per_sweep": float(np.median(n_points)), "sweeps": sim.n_sweeps,
            "agents": len(sim.population.kind)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--params", action="append",
                        help="params file, given again for a profile merged over it (default: params.yaml)")
    args = parser.parse_args()
    params = P.load(args.params or ["params.yaml"])
    cfg = dict(params["synth"], duration_s=20.0)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus visible, "
          f"numpy threads pinned to 1, python {platform.python_version()}")
    print(f"lidar: {cfg['lidar_beams']} beams x {cfg['lidar_azimuths']} azimuths, world {cfg['world_size_m']} m")
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(args.repeats):
            runs.append(one_scene(cfg, rep, Path(tmp) / f"r{rep}"))
            r = runs[-1]
            print(f"  scene {rep}: build_scene {r['build_scene']:.2f} s wall, {r['build_cpu']:.2f} s cpu (simulate {r['simulate']:.2f}, "
                  f"lidar {r['lidar']:.2f}, raster {r['raster']:.2f}), {r['agents']} agents, "
                  f"{r['points_per_sweep']:.0f} points/sweep")
        med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
        print(f"median of {args.repeats}: one 20 s scene ({med['sweeps']:.0f} sweeps) in "
              f"{med['build_scene']:.2f} s wall ({med['build_cpu']:.2f} s cpu): simulate {med['simulate']:.2f} s, lidar {med['lidar']:.2f} s "
              f"({1000 * med['lidar'] / med['sweeps']:.1f} ms/sweep), raster {med['raster']:.2f} s, "
              f"writing = the rest")

        from allogrid.data.reader import SceneReader
        from allogrid.data.synth.dataroot import generate_dataroot

        root = Path(tmp) / "root"
        generate_dataroot({"synth": dict(cfg, scenes_train=1, scenes_test=1), "dataset": {"root": str(root), "version": "v1.0-synth"}})
        reader = SceneReader(root, "v1.0-synth")
        times = []
        for _ in range(args.repeats):
            t = time.perf_counter()
            n = sum(1 for _ in reader.frames("synth-train-0000", rate_hz=10.0))
            times.append(time.perf_counter() - t)
        print(f"reader: {n} frames at 10 Hz in {statistics.median(times):.2f} s (median of {args.repeats})")


if __name__ == "__main__":
    main()
