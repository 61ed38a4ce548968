"""Where an occluded agent's dynamic mass goes: a car driving behind a wall, frame by frame.

    python benchmarks/probe_occlusion.py [--speed 8] [--frames 50]

A stationary ego watches a car (4.5 x 1.9 m) cross from left to right 14 m ahead; a wall 8 m
long, 8 m ahead, hides it for about a second. Each line prints the frame, the car's true
position, its lidar hits, the dynamic mass inside its true box (grown by half a metre, as
``allogrid.grids.accuracy`` counts it) and inside the box grown by 2 m and by 5 m, its static
mass, and the mass-weighted mean velocity of the particles around it. Mass that stays
within 5 m while it leaves the box spreads rather than dies. This is a probe: it prints
what it measured and asserts nothing.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from allogrid.grids import toy
from allogrid.grids.config import default_grids_config
from allogrid.grids.dogm import DynamicGridFilter

PARAMS = Path(__file__).resolve().parents[1] / "params.yaml"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speed", type=float, default=8.0, help="the car's speed [m/s]")
    ap.add_argument("--frames", type=int, default=50)
    args = ap.parse_args()
    cfg = default_grids_config(PARAMS)
    wall = toy.Box((10.0, 8.0), 8.0, 0.6, height_m=3.0)
    car = toy.Box((-14.0, 14.0), 4.5, 1.9, velocity_mps=(args.speed, 0.0))
    world = toy.ToyWorld([wall], [car])
    filt = DynamicGridFilter(cfg, (0.0, 0.0))
    print(f"car at {args.speed:.1f} m/s behind a wall; resolution {cfg.resolution_m} m, "
          f"{cfg.filter.particles:,} particles")
    print(" frame  car x  hits  dyn box  dyn +2 m  dyn +5 m  static box  particle v_x (mass-weighted, 4 m around)")
    for k, fr in enumerate(world.frames((0.0, 0.0), (0.0, 0.0), 0.0, args.frames)):
        info = filt.step(fr.points_ego, fr.sensor_xyz_ego_m, fr.ego_xy_m, fr.ego_yaw_rad, 0.1)
        box = fr.boxes[0]
        cx, cy = filt._cell_centres()
        dx = cx.cpu().numpy() + filt.reference_xy_m[0] - box.centre_xy_m[0]
        dy = cy.cpu().numpy() + filt.reference_xy_m[1] - box.centre_xy_m[1]
        dynamic, static = filt.dynamic.cpu().numpy(), filt.static.cpu().numpy()
        within = {g: (np.abs(dx) < box.length_m / 2 + g) & (np.abs(dy) < box.width_m / 2 + g)
                  for g in (0.5, 2.0, 5.0)}
        hits = int((within[0.5] & (info.hits.cpu().numpy() > 0)).sum())
        p = filt.particles
        xy = p.xy_m.cpu().numpy() + filt.reference_xy_m
        near = (np.abs(xy[:, 0] - box.centre_xy_m[0]) < 4.0) & (np.abs(xy[:, 1] - box.centre_xy_m[1]) < 4.0)
        w = p.weight.cpu().numpy()[near]
        vx = float((p.v_mps.cpu().numpy()[near, 0] * w).sum() / max(w.sum(), 1e-9))
        print(f"{k:6d} {box.centre_xy_m[0]:6.1f} {hits:5d} {dynamic[within[0.5]].sum():8.2f} "
              f"{dynamic[within[2.0]].sum():9.2f} {dynamic[within[5.0]].sum():9.2f} "
              f"{static[within[0.5]].sum():11.2f}  {vx:5.1f}")


if __name__ == "__main__":
    main()
