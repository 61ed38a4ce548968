"""The four-state dynamic occupancy grid filter (the CMCDOT family; Nuss et al. 2018).

Every cell holds P(static) S, P(dynamic) D, P(free) F, P(unknown) U, summing to one, and
a velocity. Dynamic mass lives on particles (``allogrid.grids.particles``); static and
free mass live on the cells. One step, with measurement masses ``o`` (occupied) and ``f``
(free) from the inverse sensor model (``u = 1 - o - f``):

Prediction
    Particles move; one entering a cell is discounted by the cell's static mass (nothing
    drives into a wall). D- = sum of the particle weights in the cell, capped at
    ``min(max_dynamic, 1 - S)``. Static and free evidence age: S keeps ``static_keep``,
    F keeps ``free_keep``; what they lose (``u_s``, ``u_f``) joins the unknown mass, as
    does the mass particles carried away (``u_d``); ``u_0`` is the old unknown mass.
    Particles that moved in push the free and unknown mass out in proportion.

Update (each prior mass times each measurement mass goes to one posterior state, so the
result sums to one by construction: a Dempster-Shafer combination whose conflicts are
resolved by what they mean rather than renormalised away)
    free evidence f moves every mass it meets to F;
    o on aged static (``u_s``) returns to S;
    o on known-free space (``F-`` and ``u_f``) means something moved in: evidence of
      motion, ``birth_from_free`` of it becomes dynamic;
    o on unknown space goes first to the particles that predicted it, if they carry
      motion evidence (Nuss et al.'s persistent/newborn split with p_B =
      ``birth_prior``); of the rest ``birth_from_unknown`` is dynamic and the remainder
      static (walls come into view far more often than cars do);
    u keeps everything where it is.

Motion confirmation
    A cell whose confirmed particles agree on a speed above ``motion_min_speed_mps``
    (mean velocity more than ``motion_mahalanobis`` standard deviations from zero), with
    at least ``motion_min_mass`` of them, hands ``motion_transfer`` of its static mass
    per step to them: CMCDOT's use of the velocity distribution to tell static from
    dynamic. Without it, a car first seen in unknown space would stay mostly "static"
    until it had driven its own length.

New dynamic mass goes to newborn particles; survivors and newborns are resampled
systematically to a fixed count.

Ego motion: the grid is world-aligned and moves with the ego by whole cells (a shift of
the arrays, new cells unknown); particles live in continuous local coordinates and are not
touched, so nothing is smeared and no sub-cell remainder is lost.

Each part of a step is labelled for ``torch.profiler`` (``grids.measure``, ``.predict``,
``.update``, ``.motion``, ``.resample``, ``.velocity``; ``benchmarks/bench_grids.py
--stages`` prints them), and a step never waits on the device: no value travels back to
the host inside it, so on a GPU the host only queues kernels.
"""

from __future__ import annotations

import concurrent.futures
import logging
import math
import os
from dataclasses import dataclass

import numpy as np
import torch
from torch.profiler import record_function

from allogrid.grids import ground, neighbourhood, particles, sensor_model
from allogrid.grids.config import FilterConfig, GridsConfig
from allogrid.grids.geometry import GridGeometry, cell_index
from allogrid.grids.step_state import Cells, Draws

log = logging.getLogger(__name__)

EPS = 1e-6


@dataclass
class StepInfo:
    """What one step measured, for scoring: (n, n) tensors in the filter grid."""

    hits: torch.Tensor  # obstacle returns per cell
    m_occ: torch.Tensor
    m_free: torch.Tensor


def resolve_backend(name: str, device: torch.device) -> str:
    """``grids.backend``: ``auto`` is numba on the CPU and torch on CUDA; numba runs on the CPU only."""
    from allogrid.errors import AllogridError

    if name not in ("auto", "torch", "numba"):
        raise AllogridError(f"grids.backend must be auto, torch or numba, got {name!r}")
    if name == "auto":
        return "numba" if device.type == "cpu" else "torch"
    if name == "numba" and device.type != "cpu":
        raise AllogridError(f"grids.backend is 'numba', which runs on the CPU only, but the filter runs on {device}")
    return name


def _upload(points, device: torch.device) -> torch.Tensor:
    """The sweep as float32 on ``device``: the step's one host-to-device transfer (through
    pinned memory on a GPU, so that the copy does not stall the host)."""
    host = torch.from_numpy(np.ascontiguousarray(points, dtype=np.float32))
    if device.type == "cuda":
        return host.pin_memory().to(device, non_blocking=True)
    return host


_draw_threads: dict[int, concurrent.futures.ThreadPoolExecutor] = {}


def _draw_thread() -> concurrent.futures.ThreadPoolExecutor:
    """The one thread of this process that draws the CPU filters' random numbers (a child
    of a fork gets its own: the parent's thread is not there)."""
    pid = os.getpid()
    if pid not in _draw_threads:
        _draw_threads[pid] = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="allogrid-draws")
    return _draw_threads[pid]


def _shift(a: torch.Tensor, dcol: int, drow: int, fill: float) -> torch.Tensor:
    """``out[r, c] = a[r + drow, c + dcol]`` on the last two axes; ``fill`` where undefined."""
    out = torch.full_like(a, fill)
    n_r, n_c = a.shape[-2:]
    if abs(drow) >= n_r or abs(dcol) >= n_c:
        return out
    src_r = slice(max(drow, 0), n_r + min(drow, 0))
    dst_r = slice(max(-drow, 0), n_r + min(-drow, 0))
    src_c = slice(max(dcol, 0), n_c + min(dcol, 0))
    dst_c = slice(max(-dcol, 0), n_c + min(-dcol, 0))
    out[..., dst_r, dst_c] = a[..., src_r, src_c]
    return out


class DynamicGridFilter:
    """One filter run over one scene; call :meth:`step` with each frame in time order."""

    def __init__(self, cfg: GridsConfig, reference_xy_m, device="cpu", seed: int | None = None):
        self.cfg = cfg
        self.device = torch.device(device)
        res = cfg.resolution_m
        # snap the reference to the lattice so local and global cell boundaries coincide
        ref = np.floor(np.asarray(reference_xy_m, dtype=np.float64) / res) * res
        self.reference_xy_m = ref
        self.geom = GridGeometry(cfg.filter_cells, res)
        n = self.geom.n
        kw = dict(device=self.device, dtype=torch.float32)
        self.static = torch.zeros((n, n), **kw)
        self.dynamic = torch.zeros((n, n), **kw)
        self.free = torch.zeros((n, n), **kw)
        self.velocity = torch.zeros((2, n, n), **kw)
        self.velocity_mass = torch.zeros((n, n), **kw)  # mass of the particles that voted
        self.silent = torch.ones((n, n), dtype=torch.bool, device=self.device)  # no measurement last step
        self.gen = torch.Generator(device=self.device)
        self.gen.manual_seed(cfg.seed if seed is None else seed)
        self.particles = particles.Particles.empty(cfg.filter.particles, self.device)
        self._offsets = None  # cell centres relative to the grid's own origin (constant)
        self._origin = torch.zeros(2, **kw)  # the grid's corner, local metres (geom.origin_m)
        self.backend = resolve_backend(cfg.backend, self.device)
        if self.backend == "numba":
            from allogrid.grids import ordered

            self._advance = ordered.advance
        else:
            self._advance = advance
        self.steps = 0
        self._pending: concurrent.futures.Future | None = None  # the next step's draws, drawn ahead

    # -- state ---------------------------------------------------------------------
    @property
    def unknown(self) -> torch.Tensor:
        return (1.0 - self.static - self.dynamic - self.free).clamp_(min=0.0)

    def state(self) -> torch.Tensor:
        """(4, n, n): P(static), P(dynamic), P(free), P(unknown)."""
        return torch.stack([self.static, self.dynamic, self.free, self.unknown])

    def to_local(self, xy_global_m) -> np.ndarray:
        return np.asarray(xy_global_m, dtype=np.float64) - self.reference_xy_m

    def _cell_centres(self):
        if self._offsets is None:
            zero = GridGeometry(self.geom.n, self.geom.resolution_m)
            self._offsets = zero.centres(self.device)
        ox, oy = self.geom.origin_m
        return self._offsets[0] + ox, self._offsets[1] + oy

    def follow(self, ego_local_xy_m) -> None:
        """Re-centre the grid on the ego by whole cells."""
        new = self.geom.origin_for(ego_local_xy_m)
        old = self.geom.origin_cells
        dcol, drow = new[0] - old[0], new[1] - old[1]
        if self.steps == 0:
            self.geom.origin_cells = new
            return
        if dcol == 0 and drow == 0:
            return
        self.static = _shift(self.static, dcol, drow, 0.0)
        self.dynamic = _shift(self.dynamic, dcol, drow, 0.0)
        self.free = _shift(self.free, dcol, drow, 0.0)
        self.velocity = _shift(self.velocity, dcol, drow, 0.0)
        self.velocity_mass = _shift(self.velocity_mass, dcol, drow, 0.0)
        self.silent = _shift(self.silent, dcol, drow, True)
        self.geom.origin_cells = new

    # -- one step ------------------------------------------------------------------
    def step(self, points_ego, sensor_xyz_ego_m, ego_xy_m, ego_yaw_rad: float, dt_s: float) -> StepInfo:
        cfg, fc = self.cfg, self.cfg.filter
        dev = self.device
        ego_local = self.to_local(ego_xy_m)
        self.follow(ego_local)
        geom = self.geom

        # a step's random numbers depend on nothing a step computes: on the CPU with threads
        # to spare, the next step's are drawn on a thread of their own while this one runs
        # (torch's generator runs on one core, and the measurement and the serial passes
        # leave the other idle much of a step), drawn in step order, so the stream is that
        # of drawing them in place; a one-thread job (scenes run as parallel jobs) stays on
        # its one thread
        ahead = self.backend == "numba" and torch.get_num_threads() > 1
        pending, self._pending = self._pending, None
        if ahead and pending is None:
            pending = _draw_thread().submit(self._draw, self.steps > 0)
        with record_function("grids.measure"):
            pts = _upload(points_ego, dev)
            sensor = np.asarray(sensor_xyz_ego_m, dtype=np.float64)
            is_obs, is_gnd, _ = ground.classify_points(pts, sensor.tolist(), cfg.ground, cfg.sensor.max_range_m)
            # ego frame to local frame with host scalars: a small tensor built on the host
            # would be one more (synchronising) upload
            c, s = math.cos(ego_yaw_rad), math.sin(ego_yaw_rad)
            tx, ty = float(ego_local[0]), float(ego_local[1])
            xy_local = torch.stack([c * pts[:, 0] - s * pts[:, 1] + tx, s * pts[:, 0] + c * pts[:, 1] + ty], dim=1)
            sensor_local = (c * sensor[0] - s * sensor[1] + tx, s * sensor[0] + c * sensor[1] + ty)
            if self.backend == "numba":
                from allogrid.grids import sensor_kernels

                m_occ, m_free, hits = sensor_kernels.measurement_masses(
                    xy_local, is_obs, is_gnd, sensor_local, geom, cfg.sensor)
            else:
                m_occ, m_free, hits = sensor_model.measurement_masses(
                    xy_local, is_obs, is_gnd, sensor_local, geom, cfg.sensor, self._cell_centres())

        draws = pending.result() if pending is not None else self._draw(predict=self.steps > 0)
        if ahead:
            self._pending = _draw_thread().submit(self._draw, True)
        # the grid's corner as data on the device (a fill, not an upload)
        self._origin[0], self._origin[1] = geom.origin_m
        cells = Cells(self.static, self.dynamic, self.free, self.velocity, self.velocity_mass, self.silent)
        cells, self.particles = self._advance(cells, self.particles, m_occ, m_free, draws, self._origin,
                                              geom.n, geom.resolution_m, fc, dt_s)
        self.static, self.dynamic, self.free = cells.static, cells.dynamic, cells.free
        self.velocity, self.velocity_mass, self.silent = cells.velocity, cells.velocity_mass, cells.silent
        self.steps += 1
        return StepInfo(hits=hits, m_occ=m_occ, m_free=m_free)

    def _draw(self, predict: bool) -> Draws:
        """The step's random numbers, in the order the filter uses them."""
        fc, dev = self.cfg.filter, self.device
        # before the first prediction every particle weighs nothing and stands still, so a
        # zero noise moves none of them, as not predicting at all would
        motion = (torch.randn((fc.particles, 4), generator=self.gen, device=dev) if predict
                  else torch.zeros((fc.particles, 4), device=dev))
        n_birth = int(round(fc.birth_particles * fc.particles))
        birth = particles.BirthDraws.draw(n_birth, self.gen, dev, prior=fc.birth_velocity_share > 0)
        return Draws(motion, birth, particles.uniform_offset(self.gen, dev))


@dataclass
class Predicted:
    """The prediction's masses of each cell, split by where they came from (module doc)."""

    s_aged: torch.Tensor  # static mass kept
    d_pred: torch.Tensor  # dynamic mass the particles brought
    f_aged: torch.Tensor  # free mass kept
    u_s: torch.Tensor  # unknown: aged out of static
    u_f: torch.Tensor  # unknown: aged out of free
    u_0: torch.Tensor  # unknown already
    u_d: torch.Tensor  # unknown: dynamic mass carried away


@dataclass
class Updated:
    """The posterior of one step before motion confirmation, and what the particles met."""

    static: torch.Tensor
    free: torch.Tensor
    dyn_kept: torch.Tensor  # dynamic mass the existing particles keep
    born: torch.Tensor  # dynamic mass for newborn particles
    evidence: torch.Tensor  # (n, n) bool: occupancy where free space was known
    confirmed: torch.Tensor  # per particle: its prediction met a return


def advance(cells: Cells, p: particles.Particles, m_occ: torch.Tensor, m_free: torch.Tensor, draws: Draws,
            origin_m: torch.Tensor, n: int, res: float, fc: FilterConfig, dt_s: float
            ) -> tuple[Cells, particles.Particles]:
    """Prediction, update, motion confirmation, birth, resampling and the cells' velocity:
    the part of a step after the measurement, in torch (``grids.backend: torch``: on CUDA,
    and the reference of the CPU step ``allogrid.grids.ordered.advance``)."""
    with record_function("grids.predict"):
        p, flat, inside, key, pred = _predict(cells, p, draws, origin_m, n, res, fc, dt_s)
    with record_function("grids.update"):
        post = _update(pred, p, flat, inside, m_occ, m_free, n, fc)
    with record_function("grids.motion"):
        static, dynamic = _confirm_motion(post, p, flat, n, fc)
    with record_function("grids.resample"):
        p = _resample(cells, p, key, post, draws, origin_m, n, res, fc)
    silent = (m_occ <= 0) & (m_free <= 0)
    with record_function("grids.velocity"):
        velocity, velocity_mass = cell_velocity(p, m_occ > 0, origin_m, n, res, fc.velocity_min_age)
    return Cells(static, dynamic, post.free, velocity, velocity_mass, silent), p


def _predict(cells: Cells, p: particles.Particles, draws: Draws, origin_m: torch.Tensor, n: int, res: float,
             fc: FilterConfig, dt_s: float):
    """Move the particles, put them in cell order and age the cells' own masses."""
    scale = None
    if fc.silent_noise_scale != 1.0 or fc.confirmed_noise_scale != 1.0:
        # where the last measurement said nothing (a shadow), no evidence weeds
        # out the spread that the noise adds: it would only carry a hidden
        # agent's mass off it
        was, was_inside = cell_index(p.xy_m, origin_m, n, res)
        silent = particles.gather(cells.silent, was) & was_inside
        scale = torch.where(silent, fc.silent_noise_scale, 1.0)
        # a hypothesis confirmed velocity_min_age steps in a row has found its
        # motion; full noise would keep its spread wide until it is hidden
        scale = scale * torch.where(p.age >= fc.velocity_min_age, fc.confirmed_noise_scale, 1.0)
    particles.predict(p, dt_s, fc, draws.motion, scale)
    flat, inside = cell_index(p.xy_m, origin_m, n, res)
    # in cell order from here on, as the CPU step (``allogrid.grids.ordered``) keeps them
    p, flat, inside, key = particles.sort_by_cell(p, flat, inside, n)
    s_aged = cells.static * fc.static_keep
    # nothing moves into static structure: a particle predicted into a cell is
    # discounted by the static mass there (so walls do not collect dynamic mass)
    blocked = particles.gather(1.0 - s_aged, flat)
    p.weight = torch.where(inside, p.weight * blocked, torch.zeros_like(p.weight))
    d_sum = particles.cell_sum(flat, p.weight, n * n).view(n, n)
    d_cap = torch.minimum((1.0 - s_aged), torch.full_like(s_aged, fc.max_dynamic))
    cap = torch.clamp(d_cap / d_sum.clamp_min(EPS), max=1.0)
    p.weight = p.weight * particles.gather(cap, flat)
    d_pred = torch.minimum(d_sum, d_cap)

    f_aged = cells.free * fc.free_keep
    u_s = cells.static - s_aged
    u_f = cells.free - f_aged
    u_0 = (1.0 - cells.static - cells.dynamic - cells.free).clamp_min(0.0)
    u_d = (cells.dynamic - d_pred).clamp_min(0.0)
    # particles that moved in push the cell's free and unknown mass out in proportion
    squeeze = ((1.0 - s_aged - d_pred) / (1.0 - s_aged - cells.dynamic).clamp_min(EPS)).clamp(0.0, 1.0)
    f_aged, u_s, u_f, u_0 = (a * squeeze for a in (f_aged, u_s, u_f, u_0))
    return p, flat, inside, key, Predicted(s_aged, d_pred, f_aged, u_s, u_f, u_0, u_d)


def _update(pred: Predicted, p: particles.Particles, flat: torch.Tensor, inside: torch.Tensor,
            m_occ: torch.Tensor, m_free: torch.Tensor, n: int, fc: FilterConfig) -> Updated:
    """Combine the prediction with the measurement; the particles' weights, evidence and
    confirmation runs change in place."""
    o, f = m_occ, m_free
    keep = 1.0 - f
    from_free = (pred.f_aged + pred.u_f) * o
    # occupancy appearing where free space was known is evidence of motion; particles
    # whose prediction lands on it carry that evidence from now on
    evidence = from_free > fc.evidence_min_mass
    p.evidence = p.evidence | (particles.gather(evidence, flat) & inside)
    # a wrong velocity survives a few steps on an extended object (sliding along its
    # side); only a run of confirmed predictions singles out the right one
    confirmed = particles.gather(o > 0, flat) & inside
    if fc.streak_holds_unobserved:
        # no measurement neither confirms nor refutes: a hidden agent's particles
        # keep their run (and so their tight noise) until they meet evidence again
        silent = particles.gather((o <= 0) & (f <= 0), flat) & inside
        p.age = torch.where(confirmed, p.age + 1, torch.where(silent, p.age, torch.zeros_like(p.age)))
    else:
        p.age = torch.where(confirmed, p.age + 1, torch.zeros_like(p.age))
    d_evident = particles.cell_sum(flat, p.weight * p.evidence, n * n).view(n, n)
    # newly seen occupancy first goes to the particles that predicted it, if they have
    # met evidence of motion (Nuss et al.'s persistent/newborn split, p_B = birth_prior);
    # otherwise particles drifting along a wall would claim the wall's unseen parts
    share_0 = d_evident / (d_evident + fc.birth_prior * pred.u_0).clamp_min(EPS)
    share_d = d_evident / (d_evident + fc.birth_prior * pred.u_d).clamp_min(EPS)
    persistent = (share_0 * pred.u_0 + share_d * pred.u_d) * o
    from_unknown = (1.0 - share_0) * pred.u_0 * o
    born = (fc.birth_from_free * from_free + fc.birth_from_unknown * from_unknown
            + (1.0 - share_d) * pred.u_d * o)
    static = (pred.s_aged * keep + pred.u_s * o + (1.0 - fc.birth_from_free) * from_free
              + (1.0 - fc.birth_from_unknown) * from_unknown)
    free = (pred.f_aged * (1.0 - o)
            + (pred.s_aged + pred.d_pred + pred.u_s + pred.u_f + pred.u_0 + pred.u_d) * f)
    dyn_kept = pred.d_pred * keep + persistent
    # the persistent gain goes to the evident particles only
    gain_evident = (d_evident * keep + persistent) / (d_evident * keep).clamp_min(EPS)
    gain = torch.where(p.evidence, particles.gather(gain_evident, flat), particles.gather(keep, flat))
    p.weight = p.weight * gain
    if fc.streak_bonus > 0:
        # within a cell, a hypothesis confirmed for longer is likelier right: shift the
        # cell's mass towards long confirmation runs (the cell's total is unchanged)
        bonus = 1.0 + fc.streak_bonus * (p.age.clamp(max=10.0) / 10.0)
        before = particles.cell_sum(flat, p.weight, n * n)
        after = particles.cell_sum(flat, p.weight * bonus, n * n)
        p.weight = p.weight * bonus * particles.gather(before / after.clamp_min(EPS), flat)
    return Updated(static, free, dyn_kept, born, evidence, confirmed)


def _confirm_motion(post: Updated, p: particles.Particles, flat: torch.Tensor, n: int, fc: FilterConfig):
    """Static mass of a cell whose particles agree on a speed joins them: (static, dynamic)."""
    # newborns have random velocities: only particles confirmed this step vote
    w = p.weight * (post.confirmed & p.evidence)
    w_sum = particles.cell_sum(flat, w, n * n).clamp_min(EPS)
    mean_v = torch.stack([particles.cell_sum(flat, w * p.v_mps[:, k], n * n) for k in range(2)]) / w_sum
    mean_v2 = torch.stack([particles.cell_sum(flat, w * p.v_mps[:, k] ** 2, n * n) for k in range(2)]) / w_sum
    var = (mean_v2 - mean_v ** 2).clamp_min(0.0).sum(0) * 0.5 + 0.05
    speed2 = (mean_v ** 2).sum(0)
    moving = ((speed2 > fc.motion_min_speed_mps ** 2)
              & (speed2 > fc.motion_mahalanobis ** 2 * var)
              & (w_sum > fc.motion_min_mass)).view(n, n)
    handed = torch.where(moving, post.static * fc.motion_transfer, torch.zeros_like(post.static))
    ev_mass = particles.cell_sum(flat, p.weight * p.evidence, n * n).view(n, n)
    gain = particles.gather((ev_mass + handed) / ev_mass.clamp_min(EPS), flat)
    p.weight = torch.where(p.evidence, p.weight * gain, p.weight)
    return post.static - handed, post.dyn_kept + handed + post.born


def _resample(cells: Cells, p: particles.Particles, key: torch.Tensor, post: Updated, draws: Draws,
              origin_m: torch.Tensor, n: int, res: float, fc: FilterConfig) -> particles.Particles:
    """Newborns for the new dynamic mass, then systematic resampling to a fixed count."""
    prior = None
    if fc.birth_velocity_share > 0:
        # last step's confirmed cell velocities (already shifted with the grid)
        radius = int(round(fc.birth_velocity_radius_m / res))
        prior = neighbourhood.confirmed_velocity(cells.velocity, cells.velocity_mass, radius)
    newborn, newborn_cell = particles.birth(post.born, post.evidence, n, res, origin_m, fc, draws.birth, prior)
    # each cell's survivors, then its newborns: the resampled set comes out in cell order
    pool = particles.merge_by_cell(p, key, newborn, newborn_cell)
    # no host-side test of the total (a GPU synchronisation): with no dynamic mass
    # left, every resampled particle gets weight zero, which acts as an empty set
    total = pool.weight.double().sum().float()
    idx = particles.systematic_indices(pool.weight, fc.particles, draws.resample)
    p = pool.take(idx)
    p.weight = (total / fc.particles).expand(fc.particles).clone()
    return p


def cell_velocity(p: particles.Particles, observed: torch.Tensor, origin_m: torch.Tensor, n: int, res: float,
                  min_age: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(2, n, n) mean velocity of each cell's voting particles and (n, n) their mass."""
    flat, inside = cell_index(p.xy_m, origin_m, n, res)
    # the velocity of a cell is that of its hypotheses whose last ``velocity_min_age``
    # predictions were all confirmed by returns and that met evidence of motion
    # (newborns' velocities are guesses; in shadows nothing weeds out wrong ones)
    voters = inside & (p.age >= min_age) & p.evidence & particles.gather(observed, flat)
    w = torch.where(voters, p.weight, torch.zeros_like(p.weight))
    w_sum = particles.cell_sum(flat, w, n * n)
    velocity_mass = w_sum.view(n, n)
    w_sum = w_sum.clamp_min(EPS)
    velocity = torch.stack(
        [particles.cell_sum(flat, w * p.v_mps[:, k], n * n) / w_sum for k in range(2)]
    ).view(2, n, n)
    return velocity, velocity_mass
