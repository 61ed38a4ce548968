"""The grid filter's kernel choices against their alternatives, at the paper's 0.1 m.

    python benchmarks/bench_grid_kernels.py [--threads 2] [--repeats 10]

- hit guard: the exact shifted-OR dilation of ``sensor_model._dilate`` against a float
  ``max_pool2d`` over the same 3 x 3 window (1200 x 1200 cells, 2 % occupied);
- systematic resampling (1.1 M weights, 1 M draws): ``searchsorted`` on the cumulative
  weights (the previous code), counting draws per particle and ``repeat_interleave``, and
  the linear pass of ``particles.systematic_indices`` (first draw of each entry, running
  maximum), plain and through ``torch.compile``;
- per-particle access to the cells (1 M particles, 1200 x 1200 cells): gathering a cell value
  by advanced indexing (the previous code) against ``index_select`` (``particles.gather``),
  per-cell sums with ``index_add_`` (previous) against ``scatter_add_`` (``particles.cell_sum``),
  a particle-state row gather both ways (``Particles.take``), and a speed as
  ``linalg.vector_norm`` over the (N, 2) velocities (previous) against the two squares
  summed by hand (``particles._clip_speed``; they differ in the last bit of some speeds,
  which moves a particle only when its speed is clipped at ``max_speed_mps``);
- rendering a view: pixel centres built on the filter's device (``views.render``) against
  building them on the host in numpy and uploading them (the previous code).

Checks that each pair gives the same result, prints medians, asserts nothing else.
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from allogrid.grids import particles, sensor_model, toy, views
from allogrid.grids.config import default_grids_config
from allogrid.grids.dogm import DynamicGridFilter

PARAMS = Path(__file__).resolve().parents[1] / "params.yaml"


def median_ms(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3


def render_on_host(filt, spec, pose):
    """The previous ``views.render``: pixel centres in float64 numpy, then uploaded."""
    xy_local = views.pixel_world_xy(spec, pose) - filt.reference_xy_m
    grid = filt.geom.normalised(torch.as_tensor(xy_local, dtype=torch.float32, device=filt.device))
    stack = torch.stack([filt.unknown, filt.dynamic, filt.static, torch.ones_like(filt.static)])[None]
    out = F.grid_sample(stack, grid[None], mode="bilinear", padding_mode="zeros", align_corners=False)[0]
    image = out[:3].clone()
    image[views.UNKNOWN] += 1.0 - out[3]
    return image.clamp_(0.0, 1.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=10)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    gen = torch.Generator().manual_seed(0)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, median of {args.repeats}")

    occupied = torch.rand((1200, 1200), generator=gen) < 0.02
    pooled = F.max_pool2d(occupied[None, None].float(), 3, stride=1, padding=1)[0, 0] > 0
    assert torch.equal(pooled, sensor_model._dilate(occupied, 1))
    t_or = median_ms(lambda: sensor_model._dilate(occupied, 1), args.repeats)
    t_pool = median_ms(lambda: F.max_pool2d(occupied[None, None].float(), 3, stride=1, padding=1)[0, 0] > 0,
                       args.repeats)
    print(f"hit guard 3x3, 1200x1200: shifted-OR {t_or:6.2f} ms, max_pool2d {t_pool:6.2f} ms")

    n, k = 1_100_000, 1_000_000
    w = torch.rand(n, generator=gen) * (torch.rand(n, generator=gen) < 0.3)
    r = torch.rand((), dtype=torch.float64, generator=gen)

    def by_search():  # the previous particles.systematic_indices
        cum = torch.cumsum(w.double(), 0)
        u = (r + torch.arange(k, dtype=torch.float64)) * (cum[-1] / k)
        return torch.searchsorted(cum, u, right=True).clamp_(max=n - 1)

    def by_counts():
        cum = torch.cumsum(w.double(), 0)
        reached = torch.ceil(cum / (cum[-1] / k) - r).clamp_(0, k).long()
        reached[-1] = k
        counts = torch.diff(reached, prepend=torch.zeros(1, dtype=torch.long))
        return torch.repeat_interleave(torch.arange(n), counts, output_size=k)

    def by_pass():  # particles.systematic_indices now: first draw per entry + running maximum
        return particles.systematic_indices(w, k, r)

    compiled_pass = torch.compile(lambda: particles.systematic_indices(w, k, r), dynamic=False)
    ref = by_search()
    differ = {name: int((fn() != ref).sum()) for name, fn in
              (("counts", by_counts), ("pass", by_pass), ("compiled pass", compiled_pass))}
    print(f"systematic resampling, {n:,} weights, {k:,} draws (indices differing from searchsorted: {differ}):")
    print(f"    searchsorted {median_ms(by_search, args.repeats):6.2f} ms, counts + repeat_interleave "
          f"{median_ms(by_counts, args.repeats):6.2f} ms, linear pass {median_ms(by_pass, args.repeats):6.2f} ms, "
          f"linear pass compiled {median_ms(compiled_pass, args.repeats):6.2f} ms")

    cells, count = 1200 * 1200, 1_000_000
    values = torch.rand(cells, generator=gen)
    flat = torch.randint(0, cells, (count,), generator=gen)
    weight = torch.rand(count, generator=gen)
    state = torch.rand((count + count // 10, 2), generator=gen)
    pick = torch.randint(0, state.shape[0], (count,), generator=gen)
    speed_of = torch.randn((count, 2), generator=gen) * 10

    def summed_by_index_add():
        return torch.zeros(cells).index_add_(0, flat, weight)

    def speed_by_norm():
        return torch.linalg.vector_norm(speed_of, dim=1, keepdim=True)

    def speed_by_hand():
        return torch.sqrt(speed_of[:, 0] * speed_of[:, 0] + speed_of[:, 1] * speed_of[:, 1])[:, None]

    same = (torch.equal(values[flat], particles.gather(values, flat)),
            torch.equal(summed_by_index_add(), particles.cell_sum(flat, weight, cells)),
            torch.equal(state[pick], state.index_select(0, pick)))
    # the norm kernel rounds differently (and differently again on a transposed input)
    speed_rel = float(((speed_by_norm() - speed_by_hand()).abs() / speed_by_norm().clamp_min(1e-12)).max())
    print(f"particles and cells, {count:,} particles, {cells:,} cells (bit for bit the same: gather, sum, "
          f"take = {same}; speeds within a relative {speed_rel:.1e}):")
    print(f"    gather: advanced indexing {median_ms(lambda: values[flat], args.repeats):6.2f} ms, "
          f"index_select {median_ms(lambda: particles.gather(values, flat), args.repeats):6.2f} ms")
    print(f"    per-cell sum: index_add_ {median_ms(summed_by_index_add, args.repeats):6.2f} ms, "
          f"scatter_add_ {median_ms(lambda: particles.cell_sum(flat, weight, cells), args.repeats):6.2f} ms")
    print(f"    state rows (N, 2): advanced indexing {median_ms(lambda: state[pick], args.repeats):6.2f} ms, "
          f"index_select {median_ms(lambda: state.index_select(0, pick), args.repeats):6.2f} ms")
    print(f"    speed of (N, 2): vector_norm {median_ms(speed_by_norm, args.repeats):6.2f} ms, "
          f"by hand {median_ms(speed_by_hand, args.repeats):6.2f} ms")

    base = default_grids_config(PARAMS)
    cfg = replace(base, resolution_m=0.1, filter=replace(base.filter, particles=200_000),
                  sensor=replace(base.sensor, azimuth_bins=2160))
    world = toy.street_scene()
    filt = DynamicGridFilter(cfg, (0.0, 0.0))
    for fr in world.frames((0.0, 0.0), (8.0, 0.0), 0.0, 5):
        filt.step(fr.points_ego, fr.sensor_xyz_ego_m, fr.ego_xy_m, fr.ego_yaw_rad, 0.1)
    spec = views.allo_spec(cfg.size_m, cfg.resolution_m, cfg.allo_ahead_m)
    pose = np.array([3.3, 1.2, 0.3])
    differ = int((views.quantise(views.render(filt, spec, pose))
                  != views.quantise(render_on_host(filt, spec, pose))).sum())
    print(f"render a {spec.cells}x{spec.cells} view: on the device "
          f"{median_ms(lambda: views.render(filt, spec, pose), args.repeats):6.2f} ms, host numpy + upload "
          f"{median_ms(lambda: render_on_host(filt, spec, pose), args.repeats):6.2f} ms "
          f"({differ} uint8 values differ)")


if __name__ == "__main__":
    main()
