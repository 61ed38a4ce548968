"""The filter step after the measurement on the CPU, with particles kept in cell order
(``grids.backend: numba``): the same arithmetic as ``dogm.advance``, in five compiled
passes instead of about a hundred whole-array operations and two dozen random gathers
and scatters (``allogrid.grids.ordered_kernels``):

1. prediction, the static discount and each particle's new cell, in parallel;
2. a counting sort by cell (a histogram, its prefix sum, one stable scatter of every
   field: particles move a few cells a step, so the writes are nearly sequential);
3. the cell-major update: every sum a cell needs (mass, evidence, the update, the streak
   bonus, velocity moments, the hand-over from static) over its contiguous particles,
   parallel over rows, no atomics;
4. the newborns' cells: a systematic draw over the cells, which gives each cell a
   contiguous run of newborns;
5. systematic resampling of survivors and newborns, merged cell by cell: the drawn
   indices are monotone, so a streaming pass writes the resampled set, again in cell
   order, and each cell's velocity on the way. Its float64 running sum is a chain of
   dependent adds; a cheap serial pass (``pool_total``) records it at the start of each
   of a few dozen runs of cells, from which the runs are resampled in parallel, bit for
   bit as one pass would.

``dogm.advance`` sorts its particles the same way (a stable sort by cell after the
prediction, newborns merged into their cells), so that both consume the same random
number for the same particle and a step of one matches a step of the other to float
rounding (``tests/test_grids_ordered.py``).
"""

from __future__ import annotations

import numpy as np
import torch

from allogrid.grids import jit, neighbourhood, ordered_kernels
from allogrid.grids.config import FilterConfig
from allogrid.grids.particles import Particles
from allogrid.grids.step_state import Cells

f32 = np.float32
# runs of cells resampled in parallel: enough that threads share uneven runs evenly; the
# result does not depend on it (each run resumes the serial pass's state)
RESAMPLE_BLOCKS = 64


def constants(fc: FilterConfig) -> np.ndarray:
    """The update's float32 constants, in the order ``ordered_kernels._update_cell`` reads them."""
    return np.array([fc.static_keep, fc.free_keep, fc.max_dynamic, fc.evidence_min_mass, fc.birth_prior,
                     fc.birth_from_free, fc.birth_from_unknown, fc.streak_bonus, float(fc.streak_holds_unobserved),
                     fc.motion_min_speed_mps, fc.motion_mahalanobis, fc.motion_min_mass, fc.motion_transfer],
                    dtype=np.float32)


def _flat(t: torch.Tensor) -> np.ndarray:
    return t.contiguous().numpy().reshape(-1)


def advance(cells, p, m_occ, m_free, draws, origin_m, n, res, fc: FilterConfig, dt_s: float):
    """``dogm.advance`` for CPU tensors: returns the new ``step_state.Cells`` and particles."""
    threads = jit.match_torch_threads()
    ox, oy = (f32(v) for v in origin_m.tolist())
    sorted_p, start = _predict_and_sort(cells, p, draws, ox, oy, n, f32(res), fc, dt_s, threads)
    xy, v, weight, age, evidence = sorted_p
    out = np.empty((5, n * n), np.float32)
    ordered_kernels.update(start, weight, age, evidence, v, _flat(cells.static), _flat(cells.dynamic),
                           _flat(cells.free), _flat(m_occ), _flat(m_free), constants(fc), out)
    new_p, velocity = _resample(cells, sorted_p, start, out, m_occ, draws, ox, oy, n, f32(res), fc)
    as_cells = [torch.from_numpy(a).view(n, n) for a in out[:3]]
    return (Cells(as_cells[0], as_cells[2], as_cells[1], torch.from_numpy(velocity[:2]).view(2, n, n),
                  torch.from_numpy(velocity[2]).view(n, n), (m_occ <= 0) & (m_free <= 0)),
            Particles(*(torch.from_numpy(a) for a in new_p)))


def _predict_and_sort(cells, p, draws, ox, oy, n, res, fc: FilterConfig, dt_s: float, threads: int):
    """Passes 1 and 2: the predicted particles in cell order and the (n * n + 2,) start of
    each cell's run (the last run: the particles outside the grid)."""
    xy, v, weight, age, evidence = (a.numpy() for a in (p.xy_m, p.v_mps, p.weight, p.age, p.evidence))
    key = np.empty(weight.shape[0], np.int32)  # half the bytes of int64, read twice by the sort
    s_aged = _flat(cells.static * fc.static_keep)
    ordered_kernels.predict(xy, v, weight, age, draws.motion.numpy(), _flat(cells.silent), s_aged, ox, oy, res, n,
                            f32(dt_s), f32(fc.position_noise_m), f32(fc.velocity_noise_mps),
                            f32(fc.silent_noise_scale), f32(fc.confirmed_noise_scale), f32(fc.velocity_min_age),
                            f32(fc.max_speed_mps), f32(fc.survival), key)
    out = tuple(np.empty_like(a) for a in (xy, v, weight, age, evidence))
    start = ordered_kernels.counting_sort(key, n * n + 1, threads, xy, v, weight, age, evidence, *out)
    out[3][start[n * n]:] = 0.0  # outside the grid nothing confirms a run
    return out, start


def _resample(cells, sorted_p, start, out, m_occ, draws, ox, oy, n, res, fc: FilterConfig):
    """Passes 4 and 5: the resampled particles (in cell order) and (3, n * n) velocity."""
    count = sorted_p[2].shape[0]
    n_birth = len(draws.birth)
    if n_birth > 0:
        nb_starts, born_total = ordered_kernels.newborn_starts(out[3], n_birth, float(draws.birth.offset[0]))
        newborn_weight = f32(f32(born_total) / f32(n_birth))
    else:
        nb_starts, newborn_weight = np.zeros(n * n + 1, np.int64), f32(0.0)
    bd = draws.birth
    radius = int(round(fc.birth_velocity_radius_m / float(res)))
    if fc.birth_velocity_share > 0:
        table = jit.scratch("velocity_table", (3, n + 1, n + 1), np.float64)
        ordered_kernels.velocity_table(cells.velocity.contiguous().numpy(), cells.velocity_mass.contiguous().numpy(), table)
        birth_draws = (bd.jitter.numpy(), bd.velocity.numpy(), bd.prior_noise.numpy(), bd.informed.numpy())
    else:
        table = np.zeros((3, 1, 1), np.float64)
        birth_draws = (bd.jitter.numpy(), bd.velocity.numpy(), np.zeros((0, 2), np.float32), np.zeros(0, np.float32))
    bc = np.array([fc.birth_speed_mps, fc.birth_velocity_share, fc.birth_velocity_noise_mps, fc.max_speed_mps,
                   float(fc.birth_velocity_share > 0), radius, neighbourhood.MIN_MASS], dtype=np.float32)
    total, *blocks = ordered_kernels.pool_total(start, sorted_p[2], nb_starts, newborn_weight, RESAMPLE_BLOCKS)
    spacing = max(total / count, 1e-300)
    new_p = tuple(np.empty_like(a) for a in sorted_p)
    velocity = np.empty((3, n * n), np.float32)
    ordered_kernels.resample(start, *sorted_p, nb_starts, newborn_weight, birth_draws, table, out[4],
                             _flat(m_occ > 0), spacing, float(draws.resample[0]), n, ox, oy, res, bc,
                             f32(fc.velocity_min_age), f32(f32(total) / f32(count)), tuple(blocks), new_p, velocity)
    return new_p, velocity
