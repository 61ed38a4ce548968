"""The compiled loops of the cell-ordered CPU step (``allogrid.grids.ordered``).

Particles are kept physically sorted by cell (row-major flat index; those outside the
grid last, in a sentinel bucket ``n * n``), so that every per-cell sum is a running sum
over a contiguous run of particles, written once, with no atomics, and every gather of a
cell value reads the cells in order. Floats are float32 as in the torch step; the
resampling's running sums are float64 as there, so the two choose the same particles.
"""

from __future__ import annotations

import math

import numpy as np

from allogrid.grids.jit import Parallel, numba

EPS = np.float32(1e-6)
F0, F1 = np.float32(0.0), np.float32(1.0)
# numpy's error model: a float division by zero gives inf or NaN instead of raising, which
# spares a test before every division (8x on the cell loops); none of ours divides by zero
_jit = numba.njit(cache=True, nogil=True, error_model="numpy")
_pjit = Parallel
# helpers inlined into their callers: a call passes each array with a reference count
# taken and dropped (atomics), which costs more than a cell's arithmetic
_inline = numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")


@_inline
def _cell_of(x, y, ox, oy, res, n):
    """(flat index, or ``n * n`` outside) of a local point; float32 as ``geometry.cell_index``."""
    col = math.floor((x - ox) / res)
    row = math.floor((y - oy) / res)
    if col < 0 or col >= n or row < 0 or row >= n:
        return n * n
    return int(row) * n + int(col)


@_pjit
def predict(xy, v, weight, age, noise, silent, s_aged, ox, oy, res, n, dt, pos_noise, vel_noise,
            silent_scale, confirmed_scale, min_age, max_speed, survival, key):
    """``particles.predict`` and the discount by the static mass of the cell entered, in
    place; ``key`` (N,) receives each particle's new cell (``n * n`` outside)."""
    scaled = silent_scale != F1 or confirmed_scale != F1
    for i in numba.prange(weight.shape[0]):
        scale = F1
        if scaled:
            was = _cell_of(xy[i, 0], xy[i, 1], ox, oy, res, n)
            if was < n * n and silent[was]:
                scale = silent_scale
            if age[i] >= min_age:
                scale = scale * confirmed_scale
        xy[i, 0] += v[i, 0] * dt + noise[i, 0] * scale * pos_noise
        xy[i, 1] += v[i, 1] * dt + noise[i, 1] * scale * pos_noise
        vx = v[i, 0] + noise[i, 2] * scale * vel_noise
        vy = v[i, 1] + noise[i, 3] * scale * vel_noise
        clip = min(max_speed / max(math.sqrt(vx * vx + vy * vy), EPS), F1)
        v[i, 0], v[i, 1] = vx * clip, vy * clip
        k = _cell_of(xy[i, 0], xy[i, 1], ox, oy, res, n)
        key[i] = k
        weight[i] = weight[i] * survival * (F1 - s_aged[k]) if k < n * n else F0


@_pjit
def counting_sort(key, n_buckets, parts, xy, v, weight, age, evidence, out_xy, out_v, out_weight, out_age, out_evidence):
    """Stable scatter of every field into bucket order; returns (n_buckets + 1,) starts.

    The particles are split into ``parts`` contiguous parts (one per thread): each counts its
    buckets, a prefix pass gives each part its first slot in each bucket (parts in order,
    so the scatter stays stable), and each part scatters its own particles."""
    count = key.shape[0]
    size = (count + parts - 1) // parts
    hist = np.empty((parts, n_buckets), np.int32)
    for part in numba.prange(parts):
        hist[part, :] = 0
        for i in range(part * size, min(count, (part + 1) * size)):
            hist[part, key[i]] += 1
    start = _bucket_starts(hist)
    for part in numba.prange(parts):
        for i in range(part * size, min(count, (part + 1) * size)):
            j = hist[part, key[i]]
            hist[part, key[i]] = j + 1
            out_xy[j, 0], out_xy[j, 1] = xy[i, 0], xy[i, 1]
            out_v[j, 0], out_v[j, 1] = v[i, 0], v[i, 1]
            out_weight[j], out_age[j], out_evidence[j] = weight[i], age[i], evidence[i]
    return start


@_inline
def _bucket_starts(hist):
    """(n_buckets + 1,) first slot of each bucket, and in ``hist`` each part's first slot in
    it: a prefix over bands of buckets, each band's total first (in parallel), then each
    band's prefix from the totals before it (in parallel again)."""
    parts, n_buckets = hist.shape
    bands = 64
    width = (n_buckets + bands - 1) // bands
    before = np.zeros(bands + 1, np.int64)
    for band in numba.prange(bands):
        total = 0
        for b in range(band * width, min(n_buckets, (band + 1) * width)):
            for part in range(parts):
                total += hist[part, b]
        before[band + 1] = total
    for band in range(bands):
        before[band + 1] += before[band]
    start = np.empty(n_buckets + 1, np.int64)
    for band in numba.prange(bands):
        total = before[band]
        for b in range(band * width, min(n_buckets, (band + 1) * width)):
            start[b] = total
            for part in range(parts):
                here = hist[part, b]
                hist[part, b] = total
                total += here
    start[n_buckets] = before[bands]
    return start


@_pjit
def update(start, weight, age, evidence, v, static, dynamic, free, m_occ, m_free, c, out):
    """Prediction of the cells' own mass, the update, the streak bonus and motion
    confirmation (``dogm.advance``), one cell at a time over its contiguous particles.

    ``c``: float32 constants (``ordered.constants``); ``out`` (5, n * n) float32: static,
    free, dynamic, born mass and the evidence-of-motion flag of each cell.

    One pass, parallel over rows: a cell that holds particles with their sums, one that
    holds none (most) by the same arithmetic without them. (A first pass over every cell
    as if empty did not run on vector lanes: the compiler cannot rule out that ``out``
    overlaps the inputs.)
    """
    n_cells = static.shape[0]
    rows = int(math.sqrt(n_cells) + 0.5)
    for row in numba.prange(rows):
        for cell in range(row * rows, row * rows + rows):
            if start[cell + 1] > start[cell]:
                _update_cell(cell, start[cell], start[cell + 1], weight, age, evidence, v,
                             static[cell], dynamic[cell], free[cell], m_occ[cell], m_free[cell], c, out)
            else:
                _empty_cell(cell, static[cell], dynamic[cell], free[cell], m_occ[cell], m_free[cell], c, out)


@_inline
def _predicted(s, d, fr, o, f, d_sum, c):
    """The cell's predicted masses (see ``dogm.advance``), given its particles' mass."""
    static_keep, free_keep, max_dynamic = c[0], c[1], c[2]
    s_aged = s * static_keep
    d_cap = min(F1 - s_aged, max_dynamic)
    cap = min(d_cap / max(d_sum, EPS), F1)
    d_pred = min(d_sum, d_cap)
    f_aged = fr * free_keep
    u_s, u_f = s - s_aged, fr - f_aged
    u_0 = max(F1 - s - d - fr, F0)
    u_d = max(d - d_pred, F0)
    squeeze = min(max((F1 - s_aged - d_pred) / max(F1 - s_aged - d, EPS), F0), F1)
    return s_aged, cap, d_pred, f_aged * squeeze, u_s * squeeze, u_f * squeeze, u_0 * squeeze, u_d


@_inline
def _posterior(d_evident, s_aged, d_pred, f_aged, u_s, u_f, u_0, u_d, o, f, c, out, cell):
    """The update of a cell given its evident particles' mass: writes its free mass and
    returns (static, kept dynamic, born, the evident particles' gain, the others' gain)."""
    birth_prior, from_free_share, from_unknown_share = c[4], c[5], c[6]
    keep = F1 - f
    from_free = (f_aged + u_f) * o
    share_0 = d_evident / max(d_evident + birth_prior * u_0, EPS)
    share_d = d_evident / max(d_evident + birth_prior * u_d, EPS)
    persistent = (share_0 * u_0 + share_d * u_d) * o
    from_unknown = (F1 - share_0) * u_0 * o
    born = from_free_share * from_free + from_unknown_share * from_unknown + (F1 - share_d) * u_d * o
    static_new = (s_aged * keep + u_s * o + (F1 - from_free_share) * from_free
                  + (F1 - from_unknown_share) * from_unknown)
    out[1, cell] = f_aged * (F1 - o) + (s_aged + d_pred + u_s + u_f + u_0 + u_d) * f
    gain_evident = (d_evident * keep + persistent) / max(d_evident * keep, EPS)
    return static_new, d_pred * keep + persistent, born, gain_evident, keep


@_inline
def _empty_cell(cell, s, d, fr, o, f, c, out):
    """A cell without particles: no dynamic mass predicted, none evident, nothing handed."""
    if o == F0 and f == F0 and d == F0 and c[3] >= F0 and F1 - s * c[0] >= EPS:
        # nothing measured, nothing dynamic (most cells): the general arithmetic below
        # reduces to the aged masses exactly (every other term is a product with a zero,
        # the squeeze x / x is 1), with six divisions fewer
        out[0, cell] = s * c[0]
        out[1, cell] = fr * c[1]
        out[2, cell] = F0
        out[3, cell] = F0
        out[4, cell] = F0
        return
    s_aged, _, d_pred, f_aged, u_s, u_f, u_0, u_d = _predicted(s, d, fr, o, f, F0, c)
    static_new, dyn_kept, born, _, _ = _posterior(F0, s_aged, d_pred, f_aged, u_s, u_f, u_0, u_d, o, f, c, out, cell)
    out[0, cell] = static_new
    out[2, cell] = dyn_kept + born
    out[3, cell] = born
    out[4, cell] = F1 if (f_aged + u_f) * o > c[3] else F0


@_inline
def _update_cell(cell, a, b, weight, age, evidence, v, s, d, fr, o, f, c, out):
    d_sum = F0
    for i in range(a, b):
        d_sum += weight[i]
    s_aged, cap, d_pred, f_aged, u_s, u_f, u_0, u_d = _predicted(s, d, fr, o, f, d_sum, c)
    ev_cell = (f_aged + u_f) * o > c[3]
    confirmed = o > F0
    holds = c[8] != F0 and o <= F0 and f <= F0
    d_evident = F0
    for i in range(a, b):
        weight[i] = weight[i] * cap
        evidence[i] = evidence[i] or ev_cell
        age[i] = age[i] + F1 if confirmed else (age[i] if holds else F0)
        if evidence[i]:
            d_evident += weight[i]
    static_new, dyn_kept, born, gain_evident, keep = _posterior(
        d_evident, s_aged, d_pred, f_aged, u_s, u_f, u_0, u_d, o, f, c, out, cell)
    for i in range(a, b):
        weight[i] = weight[i] * (gain_evident if evidence[i] else keep)
    if c[7] > F0:
        _streak_bonus(a, b, weight, age, c[7])
    handed = _motion(a, b, weight, evidence, v, confirmed, static_new, c)
    out[0, cell] = static_new - handed
    out[2, cell] = dyn_kept + handed + born
    out[3, cell] = born
    out[4, cell] = F1 if ev_cell else F0


@_inline
def _streak_bonus(a, b, weight, age, streak_bonus):
    """Within a cell, mass shifted towards long confirmation runs (its total unchanged)."""
    before, after = F0, F0
    for i in range(a, b):
        before += weight[i]
        after += weight[i] * (F1 + streak_bonus * (min(age[i], np.float32(10.0)) / np.float32(10.0)))
    ratio = before / max(after, EPS)
    for i in range(a, b):
        weight[i] = weight[i] * (F1 + streak_bonus * (min(age[i], np.float32(10.0)) / np.float32(10.0))) * ratio


@_inline
def _motion(a, b, weight, evidence, v, confirmed, static_new, c):
    """Motion confirmation: the static mass handed to the cell's evident particles, whose
    weights take it in place; returns it."""
    motion_min_speed, motion_mahalanobis, motion_min_mass, motion_transfer = c[9], c[10], c[11], c[12]
    w_sum, mx, my, mx2, my2 = F0, F0, F0, F0, F0
    if confirmed:
        for i in range(a, b):
            if evidence[i]:
                w = weight[i]
                w_sum += w
                mx += w * v[i, 0]
                my += w * v[i, 1]
                mx2 += w * (v[i, 0] * v[i, 0])
                my2 += w * (v[i, 1] * v[i, 1])
    w_sum = max(w_sum, EPS)
    mx, my, mx2, my2 = mx / w_sum, my / w_sum, mx2 / w_sum, my2 / w_sum
    # squares by hand: ``x ** 2`` compiles to a call of pow (20-40 ns, 40x the cell's other work)
    var = (max(mx2 - mx * mx, F0) + max(my2 - my * my, F0)) * np.float32(0.5) + np.float32(0.05)
    speed2 = mx * mx + my * my
    moving = (speed2 > motion_min_speed * motion_min_speed and speed2 > motion_mahalanobis * motion_mahalanobis * var
              and w_sum > motion_min_mass)
    handed = static_new * motion_transfer if moving else F0
    ev_mass = F0
    for i in range(a, b):
        if evidence[i]:
            ev_mass += weight[i]
    gain = (ev_mass + handed) / max(ev_mass, EPS)
    for i in range(a, b):
        if evidence[i]:
            weight[i] = weight[i] * gain
    return handed


@_jit
def newborn_starts(born, count, offset):
    """(n * n + 1,) first newborn of each cell: ``count`` systematic draws over the cells
    in proportion to ``born`` (``particles.systematic_indices``: cell c gets the draws
    from ``reached[c - 1]`` to ``reached[c]``, the last cell every draw beyond), and the
    float64 total of ``born``."""
    cells = born.shape[0]
    total = 0.0
    for k in range(cells):
        total += np.float64(born[k])
    spacing = max(total / count, 1e-300)
    starts = np.empty(cells + 1, np.int64)
    starts[0] = 0
    cum = 0.0
    for k in range(cells - 1):
        cum += np.float64(born[k])
        starts[k + 1] = min(max(math.ceil(cum / spacing - offset), 0), count)
    starts[cells] = count
    return starts, total


@_jit
def pool_total(start, weight, nb_starts, newborn_weight, blocks):
    """float64 sum of the pool's weights in pool order: each cell's survivors, then its
    newborns; the particles outside the grid last (as ``dogm.advance`` merges them).

    Also where each of ``blocks`` runs of cells of about equal work (entries plus cells)
    begins: its first cell (``blocks + 1``, the last one past the end), and the running
    sum and the count of entries before it: the state a serial pass over the pool holds
    there, from which :func:`resample` resumes each run on its own thread, bit for bit."""
    cells = nb_starts.shape[0] - 1
    entries = start[cells + 1] + nb_starts[cells]
    per_block = (entries + cells + 1) / blocks
    first_cell = np.full(blocks + 1, cells + 1, np.int64)
    cum_before = np.zeros(blocks, np.float64)
    entry_before = np.zeros(blocks, np.int64)
    first_cell[0] = 0
    cum = 0.0
    entry, b = 0, 1
    w_new = np.float64(newborn_weight)
    for cell in range(cells + 1):
        if b < blocks and entry + cell >= b * per_block:
            first_cell[b], cum_before[b], entry_before[b] = cell, cum, entry
            b += 1
        for i in range(start[cell], start[cell + 1]):
            cum += np.float64(weight[i])
        entry += start[cell + 1] - start[cell]
        if cell < cells:
            for _ in range(nb_starts[cell], nb_starts[cell + 1]):
                cum += w_new
            entry += nb_starts[cell + 1] - nb_starts[cell]
    for rest in range(b, blocks):
        cum_before[rest], entry_before[rest] = cum, entry
    return cum, first_cell, cum_before, entry_before


@_inline
def _newborn(j, cell, n, ox, oy, res, draws, table, bc):
    """Position and velocity of newborn ``j`` of ``cell`` (``particles.birth``)."""
    jitter, uniform, prior_noise, informed = draws
    birth_speed, share, spread, max_speed, use_prior, radius, min_mass = bc[0], bc[1], bc[2], bc[3], bc[4], bc[5], bc[6]
    row = cell // n
    col = cell - row * n
    x = ox + (np.float32(col) + jitter[j, 0]) * res
    y = oy + (np.float32(row) + jitter[j, 1]) * res
    speed = birth_speed * math.sqrt(uniform[j, 0])
    angle = uniform[j, 1] * np.float32(2 * math.pi)
    vx, vy = speed * math.cos(angle), speed * math.sin(angle)
    if use_prior != F0 and informed[j] < share:
        has, px, py = _prior(table, cell, n, int(radius), min_mass)
        if not has:
            return x, y, vx, vy
        nx = px + spread * prior_noise[j, 0]
        ny = py + spread * prior_noise[j, 1]
        clip = min(max_speed / max(math.sqrt(nx * nx + ny * ny), EPS), F1)
        vx, vy = nx * clip, ny * clip
    return x, y, vx, vy


@_pjit
def resample(start, xy, v, weight, age, evidence, nb_starts, newborn_weight, draws, table, ev_cell,
             observed, spacing, offset, n, ox, oy, res, bc, min_age, new_weight, blocks, out, velocity):
    """Systematic resampling of the pool (each cell's survivors, then its newborns, then
    the particles outside; ``particles.systematic_indices``): the drawn indices are
    monotone, so the survivors are read in order and the newborns are made only when
    drawn. ``out``: (xy, v, weight, age, evidence) of ``count`` particles, in cell order.
    ``velocity`` (3, n * n): each cell's voters' mean velocity and mass
    (``dogm.cell_velocity``), summed while the cell's particles are written.

    Parallel over the runs of cells ``blocks`` (``pool_total``): each resumes from the
    running sum a serial pass would hold at its first cell, and writes its own slots."""
    first_cell, cum_before, entry_before = blocks
    count = out[2].shape[0]
    entries = start[n * n + 1] + nb_starts[n * n]
    for b in numba.prange(cum_before.shape[0]):
        entry = entry_before[b]
        done = 0 if entry == 0 else _reached(cum_before[b], entry, entries, spacing, offset, count)
        _resample_cells(first_cell[b], first_cell[b + 1], cum_before[b], entry, done, entries, start, xy, v,
                        weight, age, evidence, nb_starts, newborn_weight, draws, table, ev_cell, observed,
                        spacing, offset, n, ox, oy, res, bc, min_age, new_weight, out, velocity)


@_inline
def _reached(cum, entry, entries, spacing, offset, count):
    """The draws below the running sum ``cum`` after ``entry`` entries (the last: all)."""
    return count if entry == entries else min(max(math.ceil(cum / spacing - offset), 0), count)


@_inline
def _resample_cells(c0, c1, cum, entry, done, entries, start, xy, v, weight, age, evidence, nb_starts,
                    newborn_weight, draws, table, ev_cell, observed, spacing, offset, n, ox, oy, res, bc,
                    min_age, new_weight, out, velocity):
    """Cells ``c0`` to ``c1`` of :func:`resample`, from the running sum ``cum`` after
    ``entry`` entries and ``done`` draws."""
    out_xy, out_v, out_w, out_age, out_ev = out
    count = out_w.shape[0]
    cells = n * n
    for cell in range(c0, c1):
        w_sum, sx, sy = F0, F0, F0
        vote = cell < cells and observed[cell]
        for i in range(start[cell], start[cell + 1]):
            cum += np.float64(weight[i])
            entry += 1
            end = _reached(cum, entry, entries, spacing, offset, count)
            for k in range(done, end):
                out_xy[k, 0], out_xy[k, 1], out_v[k, 0], out_v[k, 1] = xy[i, 0], xy[i, 1], v[i, 0], v[i, 1]
                out_w[k], out_age[k], out_ev[k] = new_weight, age[i], evidence[i]
                if vote and age[i] >= min_age and evidence[i]:
                    w_sum += new_weight
                    sx += new_weight * v[i, 0]
                    sy += new_weight * v[i, 1]
            done = max(done, end)
        if cell == cells:
            break
        for j in range(nb_starts[cell], nb_starts[cell + 1]):
            cum += np.float64(newborn_weight)
            entry += 1
            end = _reached(cum, entry, entries, spacing, offset, count)
            if end > done:
                x, y, vx, vy = _newborn(j, cell, n, ox, oy, res, draws, table, bc)
                born_votes = vote and min_age <= 0 and ev_cell[cell] != F0
                for k in range(done, end):
                    out_xy[k, 0], out_xy[k, 1], out_v[k, 0], out_v[k, 1] = x, y, vx, vy
                    out_w[k], out_age[k], out_ev[k] = new_weight, F0, ev_cell[cell] != F0
                    if born_votes:
                        w_sum += new_weight
                        sx += new_weight * vx
                        sy += new_weight * vy
                done = end
        velocity[2, cell] = w_sum
        w_sum = max(w_sum, EPS)
        velocity[0, cell], velocity[1, cell] = sx / w_sum, sy / w_sum


@_pjit
def velocity_table(velocity, velocity_mass, table):
    """Fills ``table`` (3, n + 1, n + 1) float64: the summed-area table of the voters'
    ``v_x m``, ``v_y m``, ``m`` (``m`` floored at zero), the sum over any square of cells in
    four reads, so that a newborn's prior (``neighbourhood.confirmed_velocity``) is looked
    up only where one is born. Running sums along the rows (parallel over rows: each row's
    is a chain of dependent adds), then down the columns (parallel over bands of columns,
    row by row: independent adds across a row, on vector lanes). ``table`` is the caller's,
    reused from step to step: a fresh one (over 32 MiB at 0.1 m, which the allocator maps
    anew each time) costs more in page faults than the sums."""
    n = velocity_mass.shape[0]
    for r in numba.prange(n + 1):
        a0, a1, a2 = 0.0, 0.0, 0.0
        table[0, r, 0], table[1, r, 0], table[2, r, 0] = 0.0, 0.0, 0.0
        for c in range(n):
            if r > 0:
                m = max(np.float64(velocity_mass[r - 1, c]), 0.0)
                a0 += np.float64(velocity[0, r - 1, c]) * m
                a1 += np.float64(velocity[1, r - 1, c]) * m
                a2 += m
            table[0, r, c + 1], table[1, r, c + 1], table[2, r, c + 1] = a0, a1, a2
    bands = 4
    width = (n + bands) // bands
    for band in numba.prange(bands * 3):
        k, part = band // bands, band % bands
        c0, c1 = 1 + part * width, min(n + 1, 1 + (part + 1) * width)
        for r in range(1, n + 1):
            for c in range(c0, c1):
                table[k, r, c] += table[k, r - 1, c]


@_inline
def _prior(table, cell, n, radius, min_mass):
    """(has, v_x, v_y): the voter-weighted mean velocity of the square around ``cell``."""
    row = cell // n
    col = cell - row * n
    r0, r1 = max(row - radius, 0), min(row + radius + 1, n)
    c0, c1 = max(col - radius, 0), min(col + radius + 1, n)
    vx = table[0, r1, c1] - table[0, r0, c1] - table[0, r1, c0] + table[0, r0, c0]
    vy = table[1, r1, c1] - table[1, r0, c1] - table[1, r1, c0] + table[1, r0, c0]
    m = table[2, r1, c1] - table[2, r0, c1] - table[2, r1, c0] + table[2, r0, c0]
    return m > min_mass, np.float32(vx / max(m, min_mass)), np.float32(vy / max(m, min_mass))
