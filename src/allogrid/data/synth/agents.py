"""Moving agents and their interaction: every agent follows its own path (a lane route or a
sidewalk walk) and picks its acceleration with the Intelligent Driver Model (Treiber,
Hennecke, Helbing 2000) against the nearest obstacle ahead, of two sorts:

- another agent whose body lies on its path now:
  car-following in a lane, queueing, stopping for whatever is in the way;
- a conflict point where its path crosses or merges into another agent's path, when that
  agent is expected there first: yielding at intersections and roundabouts (first come,
  first served; an agent already in the conflict is committed and goes on).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from allogrid.data.synth.paths import STEP_M

LOOKAHEAD = np.linspace(0.0, 1.0, 21)  # fractions of each agent's lookahead distance
CROSSING_RAD = np.deg2rad(30.0)  # heading difference above which another agent is crossing
LAT_ACC_MPS2 = 2.5  # comfortable lateral acceleration: speed limit in curves


@dataclass
class Agents:
    """Per-agent arrays (N rows); ``paths`` is padded with each path's last point."""

    paths: np.ndarray  # (N, P, 2) global xy at STEP_M spacing
    n_points: np.ndarray  # (N,) int
    curve_speed: np.ndarray  # (N, P) speed limit from curvature [m/s]
    length: np.ndarray
    width: np.ndarray
    height: np.ndarray
    v0: np.ndarray  # desired speed [m/s]
    a_max: np.ndarray
    b_comf: np.ndarray
    headway_s: np.ndarray
    s0_m: np.ndarray  # jam distance
    lookahead_m: np.ndarray
    group: np.ndarray  # (N,) int: agents only interact within a group
    margin_m: np.ndarray  # (N,) clearance each keeps: a pair keeps the mean of the two
    s: np.ndarray  # (N,) arc length [m]
    v: np.ndarray  # (N,) speed [m/s]
    stop_s: np.ndarray  # (N,) arc length of a stop line (inf: none)
    stop_wait_s: np.ndarray  # (N,) how long to stand at it

    def __len__(self) -> int:
        return len(self.s)


def pack_paths(paths: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n_points = np.array([len(p) for p in paths])
    out = np.zeros((len(paths), n_points.max(), 2))
    curve = np.full((len(paths), n_points.max()), np.inf)
    for k, p in enumerate(paths):
        out[k, : len(p)] = p
        out[k, len(p):] = p[-1]
        heading = np.unwrap(np.arctan2(*np.diff(p, axis=0).T[::-1]))
        kappa = np.abs(np.gradient(heading)) / STEP_M
        # a curvature window of ~3 m: the smoothing leaves small wiggles that are no curve
        kappa = np.convolve(kappa, np.ones(7) / 7, mode="same")
        curve[k, : len(p) - 1] = np.sqrt(LAT_ACC_MPS2 / np.maximum(kappa, 1e-6))
    return out, n_points, curve


def _index(agents: Agents, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Segment index and fraction for arc lengths ``s`` (N, ...) along each agent's path."""
    last = (agents.n_points - 2).reshape((-1,) + (1,) * (s.ndim - 1))
    idx = s / STEP_M
    i0 = np.clip(np.floor(idx).astype(np.int64), 0, last)
    frac = np.clip(idx - i0, 0.0, 1.0)
    return i0, frac


def pose_at(agents: Agents, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position (N, ..., 2) and heading (N, ...) at arc lengths ``s`` (N, ...)."""
    i0, frac = _index(agents, s)
    rows = np.arange(len(agents)).reshape((-1,) + (1,) * (s.ndim - 1))
    p0, p1 = agents.paths[rows, i0], agents.paths[rows, i0 + 1]
    d = p1 - p0
    return p0 + frac[..., None] * d, np.arctan2(d[..., 1], d[..., 0])


def _circles(agents: Agents, xy: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Three discs of radius width/2 covering each body: (N, ..., 3, 2)."""
    half = np.maximum(agents.length - agents.width, 0.0) / 2
    offs = half[:, None] * np.array([-1.0, 0.0, 1.0])  # (N, 3)
    offs = offs.reshape((len(agents),) + (1,) * (yaw.ndim - 1) + (3,))
    u = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)[..., None, :]
    return xy[..., None, :] + offs[..., None] * u


def _follow_gaps(members: np.ndarray, width: np.ndarray, body: np.ndarray,
                 ahead_xy: np.ndarray, ahead_d: np.ndarray, margin: np.ndarray) -> np.ndarray:
    """gap[i, j]: distance along i's path to where it would touch j's body as it is now
    (inf: never); i, j index ``members``. Car-following, and stopping for anything in the way."""
    n = len(members)
    q = ahead_xy[members]  # (n, M, 2)
    discs = body[members]  # (n, 3, 2)
    reach = (width[members][:, None] + width[members][None, :] + margin[members][:, None] + margin[members][None, :]) / 2
    dx = q[:, :, None, None, 0] - discs[None, None, :, :, 0]
    dy = q[:, :, None, None, 1] - discs[None, None, :, :, 1]
    hit = (dx * dx + dy * dy).min(-1) < (reach * reach)[:, None, :]  # (n, M, n)
    hit[np.arange(n), :, np.arange(n)] = False
    return np.where(hit, ahead_d[members][:, :, None], np.inf).min(axis=1)


def _yield_gaps(members: np.ndarray, width: np.ndarray, v: np.ndarray, ahead_xy: np.ndarray,
                ahead_yaw: np.ndarray, ahead_d: np.ndarray, margin: np.ndarray) -> np.ndarray:
    """gap[i, j]: where i must stop to let j through a crossing or merge first (inf: i need
    not). Two paths conflict where they come within the two half-widths; at that point their
    headings differ (same-lane traffic is left to ``_follow_gaps``). The agent expected
    there later yields; one already at the conflict is committed and never yields."""
    n = len(members)
    q = ahead_xy[members]  # (n, M, 2)
    d_ahead, yaw_ahead = ahead_d[members], ahead_yaw[members]
    reach = (width[members][:, None] + width[members][None, :] + margin[members][:, None] + margin[members][None, :]) / 2
    # only pairs whose lookahead stretches can meet, each once (i < j)
    start = np.linalg.norm(q[:, None, 0] - q[None, :, 0], axis=-1)
    span = d_ahead[:, -1]
    ii, jj = np.nonzero(np.triu(start < span[:, None] + span[None, :] + reach, k=1))
    out = np.full((n, n), np.inf)
    if len(ii) == 0:
        return out
    diff = q[ii][:, :, None, :] - q[jj][:, None, :, :]  # (P, M, M, 2)
    close = (diff * diff).sum(-1) < (reach[ii, jj] ** 2)[:, None, None]
    along_i, along_j = close.any(axis=2), close.any(axis=1)  # (P, M)
    meet = along_i.any(axis=1)
    mi, mj = along_i.argmax(axis=1), along_j.argmax(axis=1)
    d_i, d_j = d_ahead[ii, mi], d_ahead[jj, mj]
    crossing = np.abs(np.angle(np.exp(1j * (yaw_ahead[ii, mi] - yaw_ahead[jj, mj])))) > CROSSING_RAD
    speed = np.maximum(v[members], 0.1)
    t_i, t_j = d_i / speed[ii], d_j / speed[jj]
    i_later = t_j < t_i  # on a tie the higher index (j) yields
    conflict = meet & crossing
    yield_i = conflict & i_later & (d_i > 0)
    yield_j = conflict & ~i_later & (d_j > 0)
    out[ii[yield_i], jj[yield_i]] = d_i[yield_i]
    out[jj[yield_j], ii[yield_j]] = d_j[yield_j]
    return out


def step(agents: Agents, dt: float) -> None:
    """Advance every agent by ``dt`` seconds (in place)."""
    xy, yaw = pose_at(agents, agents.s)
    front = np.maximum(agents.length - agents.width, 0.0) / 2
    ahead_d = agents.lookahead_m[:, None] * LOOKAHEAD[None, :]  # (N, M)
    ahead_xy, ahead_yaw = pose_at(agents, agents.s[:, None] + front[:, None] + ahead_d)
    body = _circles(agents, xy, yaw)  # (N, 3, 2)
    gap = np.full(len(agents), np.inf)
    lead_v = np.zeros(len(agents))
    for g in np.unique(agents.group):
        members = np.nonzero(agents.group == g)[0]
        follow = _follow_gaps(members, agents.width, body, ahead_xy, ahead_d, agents.margin_m)
        give_way = _yield_gaps(members, agents.width, agents.v, ahead_xy, ahead_yaw, ahead_d, agents.margin_m)
        n = len(members)
        j = follow.argmin(axis=1)
        g_follow = follow[np.arange(n), j]
        g_yield = give_way.min(axis=1)
        dyaw = yaw[members][j] - yaw[members]
        v_lead = np.maximum(agents.v[members][j] * np.cos(dyaw), 0.0)
        # a conflict point stands still: yielding means stopping before it
        gap[members] = np.minimum(g_follow, g_yield)
        lead_v[members] = np.where(g_yield < g_follow, 0.0, v_lead)
    # the end of the path and an active stop line are obstacles standing still
    end_gap = (agents.n_points - 1) * STEP_M - agents.s - agents.length / 2
    stop_gap = np.where(agents.stop_wait_s > 0, agents.stop_s - agents.s - agents.length / 2, np.inf)
    stop_gap = np.where(stop_gap < -1.0, np.inf, stop_gap)
    wall = np.minimum(end_gap, stop_gap)
    lead_v = np.where(wall < gap, 0.0, lead_v)
    gap = np.maximum(np.minimum(gap, wall), 0.1)

    i0, _ = _index(agents, agents.s[:, None] + front[:, None] + ahead_d)
    curve = agents.curve_speed[np.arange(len(agents))[:, None], i0]
    v_curve = np.sqrt(curve**2 + 2 * agents.b_comf[:, None] * ahead_d).min(axis=1)
    v0 = np.minimum(agents.v0, v_curve)

    v = agents.v
    s_star = agents.s0_m + np.maximum(0.0, v * agents.headway_s + v * (v - lead_v) / (2 * np.sqrt(agents.a_max * agents.b_comf)))
    acc = agents.a_max * (1 - (v / np.maximum(v0, 0.1)) ** 4 - (s_star / gap) ** 2)
    acc = np.clip(acc, -9.0, agents.a_max)
    v_new = np.maximum(v + acc * dt, 0.0)
    agents.s = agents.s + (v + v_new) / 2 * dt
    agents.v = v_new
    at_stop = (np.abs(agents.stop_s - agents.s - agents.length / 2) < 3.0) & (agents.v < 0.3)
    agents.stop_wait_s = np.where(at_stop, agents.stop_wait_s - dt, agents.stop_wait_s)


def simulate(agents: Agents, duration_s: float, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run the traffic; returns times (T,), arc length (T, N) and speed (T, N)."""
    n_steps = int(np.ceil(duration_s / dt)) + 1
    times = np.arange(n_steps) * dt
    s_hist = np.zeros((n_steps, len(agents)))
    v_hist = np.zeros((n_steps, len(agents)))
    for k in range(n_steps):
        s_hist[k], v_hist[k] = agents.s, agents.v
        step(agents, dt)
    return times, s_hist, v_hist
