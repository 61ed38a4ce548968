"""Fill numba's on-disk cache with every kernel of the CPU filter (``allogrid.grids.jit``),
so that neither the first grid job nor each test worker pays the compile: ``make env``
calls :func:`warm_cache` once (docs/grids.md, "Compile cost"). It runs the whole filter
and the views, so it sits above them, apart from the kernels' own module
(``allogrid.grids.ordered``).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from allogrid.grids import toy, views
from allogrid.grids.config import default_grids_config
from allogrid.grids.dogm import DynamicGridFilter
from allogrid.grids.scene import render_views


def warm_cache(params_path: str = "params.yaml") -> float:
    """Compile every kernel of the numba path into its on-disk cache (``allogrid.grids.jit``)
    by running two steps and both views of a small toy scene; returns the seconds it took
    (the compile on a fresh machine, a load from the cache afterwards). ``make env`` calls
    it, so that neither the first grid job nor the tests pay the compile."""
    t0 = time.perf_counter()
    cfg = default_grids_config(params_path)
    cfg = replace(cfg, backend="numba", filter_size_m=40.0, filter=replace(cfg.filter, particles=2000))
    frames = list(toy.crossing_scene().frames((0.0, 0.0), (2.0, 0.0), 0.0, 2, 0.1))
    filt = DynamicGridFilter(cfg, frames[0].ego_xy_m)
    spec = views.ego_spec(20.0, cfg.resolution_m)
    for fr in frames:
        filt.step(fr.points_ego, fr.sensor_xyz_ego_m, fr.ego_xy_m, fr.ego_yaw_rad, 0.1)
        render_views(filt, [(spec, np.array([*fr.ego_xy_m, fr.ego_yaw_rad]))])
    return time.perf_counter() - t0
