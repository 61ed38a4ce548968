"""A view sampled directly from the filter's cells on the CPU (``grids.backend: numba``).

The torch path (``allogrid.grids.views``) builds seven whole-grid layers (unknown,
dynamic, static, coverage, velocity times mass, mass) and samples them with
``grid_sample``; at 0.1 m that is 10 million cell values written and read for 720,000
pixels. Here each pixel reads its four cells' state and writes its stored values at once:
the same bilinear weights (``align_corners=False``, zero beyond the grid, the uncovered
share counted as unknown), the same quantisation, the velocity weighted by its voters'
mass and turned into the image's axes (``allogrid.grids.velocity``).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from allogrid.grids.jit import Parallel, numba

F0, F1 = np.float32(0.0), np.float32(1.0)
EPS = np.float32(1e-6)


# inlined into ``render``: a call passes each array with a reference count taken and
# dropped (atomics), which costs more than a pixel's arithmetic
_inline = numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
LAYERS = 6  # per cell: unknown, dynamic, static, v_x m, v_y m, m


@Parallel
def cell_layers(static, dynamic, free, velocity, vm, out):
    """``out`` (n, n, LAYERS): what a pixel reads of a cell, side by side, so that its four
    cells are four short reads rather than 24 from six grids (at 0.1 m each grid is
    5.8 MB, and a rotated view's row of pixels crosses many of their cache lines)."""
    n = static.shape[0]
    for r in numba.prange(n):
        for col in range(n):
            s, d, f, m = static[r, col], dynamic[r, col], free[r, col], vm[r, col]
            out[r, col, 0] = max(F1 - s - d - f, F0)
            out[r, col, 1] = d
            out[r, col, 2] = s
            out[r, col, 3] = velocity[0, r, col] * m
            out[r, col, 4] = velocity[1, r, col] * m
            out[r, col, 5] = m


@_inline
def _pixel(layers, fx, fy, n):
    """Bilinear samples at fractional cell (fx, fy): unknown, dynamic, static, coverage,
    v_x m, v_y m, m."""
    ix, iy = math.floor(fx), math.floor(fy)
    tx, ty = fx - np.float32(ix), fy - np.float32(iy)
    u, dyn, st, cov, px, py, pm = F0, F0, F0, F0, F0, F0, F0
    for dy in range(2):
        r = iy + dy
        if r < 0 or r >= n:
            continue
        wy = ty if dy else F1 - ty
        for dx in range(2):
            col = ix + dx
            if col < 0 or col >= n:
                continue
            w = wy * (tx if dx else F1 - tx)
            u += w * layers[r, col, 0]
            dyn += w * layers[r, col, 1]
            st += w * layers[r, col, 2]
            cov += w
            px += w * layers[r, col, 3]
            py += w * layers[r, col, 4]
            pm += w * layers[r, col, 5]
    return u, dyn, st, cov, px, py, pm


@_inline
def _u8(p):
    return np.uint8(min(max(p * np.float32(255.0) + np.float32(0.5), F0), np.float32(255.0)))


@Parallel
def render(layers, x0, y0, cos_yaw, sin_yaw, fwd, left, ox, oy, res, image, flow):
    """One view: ``image`` (3, H, W) uint8 (R unknown, G dynamic, B static) and ``flow``
    (2, H, W) float32 (v_col, v_row), zero where no mass voted or G is zero.

    ``layers``: :func:`cell_layers`. The pose (x0, y0) and the grid's corner (ox, oy) are
    local metres; ``fwd`` (H,) and ``left`` (W,) are the pixel centres' offsets in the
    view's frame."""
    n = layers.shape[0]
    for row in numba.prange(fwd.shape[0]):
        for col in range(left.shape[0]):
            x = x0 + cos_yaw * fwd[row] - sin_yaw * left[col]
            y = y0 + sin_yaw * fwd[row] + cos_yaw * left[col]
            u, dyn, st, cov, px, py, pm = _pixel(layers, (x - ox) / res - np.float32(0.5),
                                                 (y - oy) / res - np.float32(0.5), n)
            image[0, row, col] = _u8(min(max(u + (F1 - cov), F0), F1))
            image[1, row, col] = _u8(min(max(dyn, F0), F1))
            image[2, row, col] = _u8(min(max(st, F0), F1))
            if pm > EPS and image[1, row, col] > 0:
                wx, wy = px / pm, py / pm
                # image axes: columns run right (minus the view's left), rows backwards
                flow[0, row, col] = -(-sin_yaw * wx + cos_yaw * wy)
                flow[1, row, col] = -(cos_yaw * wx + sin_yaw * wy)
            else:
                flow[0, row, col] = F0
                flow[1, row, col] = F0


def render_views(filt, requests) -> list[tuple[np.ndarray, np.ndarray]]:
    """The stored image (uint8, (3, H, W)) and velocity (float16, (2, H, W)) of each
    ``(spec, pose)`` view of a CPU filter's present state (``scene.render_views`` of the
    torch path), all sampled from one :func:`cell_layers` of it."""
    from allogrid.grids import jit

    jit.match_torch_threads()
    n = filt.geom.n
    layers = jit.scratch("view_layers", (n, n, LAYERS), np.float32)
    cell_layers(filt.static.numpy(), filt.dynamic.numpy(), filt.free.numpy(), filt.velocity.numpy(),
                filt.velocity_mass.numpy(), layers)
    return [_render_view(filt, layers, spec, pose) for spec, pose in requests]


def _render_view(filt, layers, spec, pose_xyyaw) -> tuple[np.ndarray, np.ndarray]:
    f32 = np.float32
    x0 = float(pose_xyyaw[0]) - float(filt.reference_xy_m[0])
    y0 = float(pose_xyyaw[1]) - float(filt.reference_xy_m[1])
    yaw = float(pose_xyyaw[2])
    ox, oy = filt.geom.origin_m
    h = spec.cells
    image = np.empty((3, h, h), np.uint8)
    flow = np.empty((2, h, h), np.float32)
    render(layers, f32(x0), f32(y0), f32(math.cos(yaw)), f32(math.sin(yaw)), spec.forward_m().astype(f32),
           spec.left_m().astype(f32), f32(ox), f32(oy), f32(filt.geom.resolution_m), image, flow)
    # torch's conversion runs on vector lanes; numpy's float16 cast is 20x slower
    return image, torch.from_numpy(flow).to(torch.float16).numpy()
