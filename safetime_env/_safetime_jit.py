"""The certified safe-time kernel of :mod:`safetime_env.safetime`, compiled with numba.

Same mathematics, same certificates, same stopping rules as the NumPy kernel there (read
its module docstring: one-sided Lipschitz and support-function steps, certified starts,
rounding slack); this module only changes the *schedule*. The NumPy kernel runs all pairs
in lock-step over flat arrays, so at small N its cost is the ~100 NumPy calls per
iteration, not the arithmetic. Here each robot takes its candidate pairs (neighbours and
walls together) in the order of their certified start times and marches them one by one,
so a pair whose start is above the robot's best value so far is never evaluated (sorted:
the rest cannot lower the minimum of Eq 48 either; pairs that tie it still run, so the
limiter is the smallest index attaining the minimum, as in the NumPy kernel).

A pair's value is the same function of its inputs as in the NumPy kernel (the same
formulas in the same order; only the last bits of ``sin``/``cos``/``hypot`` may differ
between the two libraries), so the two backends agree to rounding; the tests check that
they agree and that both are never late against a brute-force oracle.

Optional: numba is in the ``fast`` extra, not a core dependency. :mod:`safetime_env.
safetime` uses this module when numba imports and falls back to NumPy otherwise. Compiled
code is cached on disk (``cache=True``), so only the first process compiles (~5 s); the
caller passes C-contiguous float64 arrays and plain scalars, so there is one signature.

Per-robot limits: ``v_max``, ``w_max`` are ``(N,)`` arrays; a pair ``(i, j)`` marches
robot i's command against j's set, built from ``v_max[j]``, ``w_max[j]`` (the caller
repeats scalar limits, which gives the scalar results bit for bit).

Plans: the kernel takes every robot's path as a plan (safetime._Arcs: ``plans``,
``arc_times``, ``arc_length``; a command is one infinite arc, bit for bit the previous
results) and the arcs' start poses (:func:`_start_poses`, the formula of
plans.arc_start_poses, called by safetime apart from the kernel, which then compiles
faster); a pair clips its steps to its arc's end and moves on to the next arc there, a
free step (safetime's *Plans* section).

Own margin: ``own_margin`` (N,) grows robot i's contact distances, ``rho_ij = r_i + r_j +
margin + own_margin[i]`` and the wall clearance ``r_i + wall_radius + margin +
own_margin[i]``, for robot i's pairs only (the pair (j, i) uses ``own_margin[j]``); every
bound of robot i's pairs (disc-bound filter, starts, circle bounds, wall pruning, the march)
uses the grown values, and the caller's neighbour radius grows by ``max(own_margin)``. The
caller passes zeros by default: ``x + 0.0`` is ``x``, so the results are as before bit for
bit.

Own time shift: ``own_time_shift`` (N,) takes the neighbour j's set, for robot i's pairs,
at ``tau = mu + own_time_shift[i]`` (the path stays at mu): the disc radius ``v_max[j] tau``,
the axes and their rates at ``w_max[j] tau`` and the t* test in the march; the disc-bound
filter, the disc-bound start and the circle bound with the gap lowered by ``v_max[j]
own_time_shift[i]`` (a start below 0 is clipped to 0, where a violated start stops at 0);
the caller's neighbour radius grows by ``v_max.max() * max(own_time_shift)``; the walls and
the pair (j, i) are unaffected; the report's axes at ``times[i] + own_time_shift[i]``
(safetime's *Own time shift* section). Zeros (the default) are the previous results bit for
bit: ``x + 0.0`` is ``x``, ``x - 0.0`` is ``x``.

Version history: v0 (initial); v1: per-robot limits (``v_max``, ``w_max`` arrays); v2:
plans (piecewise-arc paths, issue 15); v3: ``own_margin`` (one more (N,) float array in
``_kernel``'s signature); v4: ``own_wall_margin`` (one more (N,) array after
``own_margin``: the walls' own margin); v5: ``own_time_shift`` (one more (N,) float array
after ``own_wall_margin``; ``_robot_pair`` takes the pair's shift last).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from .neighbours_jit import adjacency
from .safetime import ABS_SLACK, MAX_CIRCLE, NEWTON_STEPS, REL_SLACK

_SQRT2 = math.sqrt(2.0)
_EPS = float(np.finfo(np.float64).eps)
_HALF_PI = 0.5 * math.pi

_JIT: dict[str, Any] = dict(cache=True, nogil=True, error_model="numpy")


@njit(**_JIT)
def _taylor_root(g0, g1, g2):
    # first s > 0 with g0 + g1 s - g2 s^2 / 2 = 0, g2 >= 0; 0 where g0 <= 0; inf if none
    if not g0 > 0.0:
        return 0.0
    disc = math.sqrt(g1 * g1 + 2.0 * g2 * g0)
    if g1 < 0.0:
        return 2.0 * g0 / (disc - g1)
    if g2 == 0.0:
        return math.inf
    return (g1 + disc) / g2


@njit(**_JIT)
def _ellipse_gap(ux, uy, a, b):
    # certified lower bound n.p - h_E(n) of dist((ux, uy), E(a, b)) and its normal (signed)
    px = abs(ux)
    py = abs(uy)
    a2 = a * a
    b2 = b * b
    ax = a * px
    by = b * py
    xa = px / a2
    yb = py / b2
    lam = math.hypot(px, py) * (math.sqrt(xa * px + yb * py) - 1.0) / math.hypot(xa, yb)
    lo = max(max(by - b2, ax - a2), 0.0)
    lo = max(math.hypot(ax, by) - a2, lo)
    if lam < lo:  # as np.maximum: a nan (degenerate ellipse) propagates to the radial normal
        lam = lo
    floor = -0.999 * b2
    for _ in range(NEWTON_STEPS):
        A = a2 + lam
        B = b2 + lam
        tx = ax / A
        ty = by / B
        tx *= tx
        ty *= ty
        S = tx + ty
        lam = lam + S * (math.sqrt(S) - 1.0) / (tx / A + ty / B)
        lam = lam if not lam < floor else floor
    nx = px / (a2 + lam)
    ny = py / (b2 + lam)
    nn = math.hypot(nx, ny)
    nx /= nn
    ny /= nn
    if not math.isfinite(nx + ny):  # degenerate ellipse, point at the centre: radial normal
        pn = math.hypot(px, py)
        if pn > 0.0:
            nx = px / pn
            ny = py / pn
        else:
            nx = 1.0
            ny = 0.0
    gap = nx * px + ny * py - math.sqrt(a2 * nx * nx + b2 * ny * ny)
    return gap, math.copysign(nx, ux), math.copysign(ny, uy)


@njit(**_JIT)
def _advance(mu, step, t_end, F, tol, horizon, best):
    """One certified step of a pair (safetime._march_plan): ``(finished, value)``; the value
    is ``mu + step`` (clipped to the arc's end ``t_end`` and the horizon) when the gap is
    below ``tol`` or the horizon is reached, ``inf`` when the pair can no longer lower its
    robot's minimum (a tie still runs: the limiter rule), else the new ``mu`` to continue
    from."""
    new_mu = min(min(mu + step, t_end), horizon)
    if F < tol or new_mu >= horizon:
        return True, new_mu
    if new_mu > best:
        return True, math.inf
    return False, new_mu


@njit(**_JIT)
def _arc_index(times, i, mu, k):
    """The arc of robot i that runs at ``mu`` (the first from ``k`` on whose end is ``> mu``;
    the last arc's end is inf)."""
    while times[i, k + 1] <= mu:
        k += 1
    return k


@njit(**_JIT)
def _start_poses(poses, plans, arc_times):
    """The pose at the start of every arc (plans.arc_start_poses: the chord form, headings
    and positions summed arc after arc; NaN once the start time is not finite)."""
    n, k = plans.shape[0], plans.shape[1]
    out = np.empty((n, k, 3))
    eps = _EPS
    for i in range(n):
        x = poses[i, 0]
        y = poses[i, 1]
        phi = poses[i, 2]
        for a in range(k):
            if not math.isfinite(arc_times[i, a]):
                x = y = phi = math.nan
            out[i, a, 0] = x
            out[i, a, 1] = y
            out[i, a, 2] = phi
            if a + 1 < k:
                v = plans[i, a, 0]
                w = plans[i, a, 1]
                d = plans[i, a, 2]
                half = 0.5 * w * d
                z = math.pi * (half / math.pi)  # unicycle.sinc's steps
                if z == 0.0:
                    z = eps
                ln = v * d * (math.sin(z) / z)
                mid = phi + half
                x = x + ln * math.cos(mid)
                y = y + ln * math.sin(mid)
                phi = phi + w * d
    return out


@njit(**_JIT)
def _first_reach(arc_times, arc_length, plans, i, vj, gap):
    """The first ``mu`` with ``length(mu) + vj mu >= gap`` along robot i's plan
    (safetime._first_reach; one arc: ``gap / (|v| + vj)``)."""
    k = 0
    while math.isfinite(arc_times[i, k + 1]) and arc_length[i, k + 1] + vj * arc_times[i, k + 1] < gap:
        k += 1
    tk = arc_times[i, k]
    return tk + (gap - arc_length[i, k] - vj * tk) / (abs(plans[i, k, 0]) + vj)


@njit(**_JIT)
def _robot_arc(i, k, xj, yj, cj, sj, phij, vj, plans, arc_poses):
    """Robot i's arc k in j's frame (safetime._robot_switch): ``(ux0, uy0, cpsi, spsi, v,
    w, sp, kap, ild)``."""
    dx = arc_poses[i, k, 0] - xj
    dy = arc_poses[i, k, 1] - yj
    psi = arc_poses[i, k, 2] - phij
    v = plans[i, k, 0]
    w = plans[i, k, 1]
    sp = abs(v)
    return (cj * dx + sj * dy, -sj * dx + cj * dy, math.cos(psi), math.sin(psi), v, w, sp, abs(v * w),
            1.0 / (sp + vj))


@njit(**_JIT)
def _robot_pair(ux0, uy0, cpsi, spsi, v, w, rho, sp, kap, ild, mu, best,
                v_max, w_max, horizon, t_star, tol, max_iter, i, xj, yj, cj, sj, phij, plans, times, arc_poses,
                tsh):
    """March one robot pair from its certified start ``mu`` (``v_max``, ``w_max``: the
    neighbour's own limits; ``xj, yj, cj, sj, phij``: its pose). Robot i runs its plan
    (``plans``, ``times``, ``arc_poses`` as safetime._Arcs; arc 0's rows are the
    arguments): steps are clipped to the arc's end, where the pair moves to the next arc
    (not counted in the budget). ``tsh``: robot i's own time shift, j's set is taken at
    ``tau = mu + tsh`` (safetime._robot_evaluator: the disc radius, the axes and their
    rates and the t* test at tau; the path, the arc ends and the horizon at mu). Returns
    ``(value, iters)``; value ``inf`` when dropped (its certified mu reached ``best``)."""
    ts = t_star / w_max
    lip_e = _SQRT2 * v_max
    unit = v_max / w_max
    k = 0
    t_arc = 0.0
    t_end = times[i, 1]
    if mu >= t_end:  # starts past its first arc
        k = _arc_index(times, i, mu, 0)
        ux0, uy0, cpsi, spsi, v, w, sp, kap, ild = _robot_arc(i, k, xj, yj, cj, sj, phij, v_max, plans, arc_poses)
        t_arc = times[i, k]
        t_end = times[i, k + 1]
    it = 0
    sw = 0
    while True:
        it += 1
        lm = mu - t_arc  # the arc's own time; j's set at mu
        half = 0.5 * w * lm
        sh = math.sin(half)
        ch = math.cos(half)
        ln = v * lm * (sh / half if half != 0.0 else 1.0)
        c2 = 1.0 - 2.0 * sh * sh
        s2 = 2.0 * sh * ch
        ux = ux0 + ln * (cpsi * ch - spsi * sh)
        uy = uy0 + ln * (spsi * ch + cpsi * sh)
        ex = cpsi * c2 - spsi * s2
        ey = spsi * c2 + cpsi * s2
        d = math.sqrt(ux * ux + uy * uy)
        tau = mu + tsh  # j's time (own time shift; + 0.0 is mu)
        F = d - v_max * tau - rho
        step = 0.0
        if F > 0.0:
            g1 = v * (ux * ex + uy * ey) / d - v_max
            step = max(F * ild, _taylor_root(F, g1, kap))
        if tau < ts:
            # the corrected axes and their rates at t = w_max tau (safetime._ellipse_axes_and_rates)
            t = tau * w_max
            if t <= _HALF_PI:
                sq = math.sin(0.5 * t)
                al = 2.0 * sq * sq
                dal = math.sin(t)
            else:
                al = t - _HALF_PI + 1.0
                dal = 1.0
            an = math.sqrt(max(2.0 * (t - al) * (t + al), 0.0))
            if an > 0.0:
                ap0 = min(2.0 * (t - al * dal) / an * (1.0 + 1e-9), _SQRT2)
            else:
                ap0 = _SQRT2
            bp0 = _SQRT2 * dal
            gap, nx, ny = _ellipse_gap(ux, uy, an * unit, _SQRT2 * al * unit)
            fE = gap - rho
            gp = v * (nx * ex + ny * ey)
            nx2 = nx * nx
            ny2 = ny * ny
            c0 = v_max * math.sqrt(ap0 * ap0 * nx2 + bp0 * bp0 * ny2)
            win = min(min(_taylor_root(fE, gp - c0, kap), horizon - mu), t_end - mu)
            t1 = t + win * w_max
            if t1 > t_star:   # safetime._window_rate_sup
                A1 = max(ap0, 1.0)
                B1 = _SQRT2
            else:
                A1 = ap0
                B1 = min(_SQRT2 * math.sin(min(t1, _HALF_PI)) * (1.0 + 1e-12), _SQRT2)
            c1 = v_max * math.sqrt(A1 * A1 * nx2 + B1 * B1 * ny2)
            sE = max(min(_taylor_root(fE, gp - c1, kap), win), max(fE, 0.0) / (sp + lip_e))
            F = max(F, fE)
            step = max(step, sE)
        done, mu = _advance(mu, step, t_end, F, tol, horizon, best)
        if done:
            return mu, it
        if mu >= t_end:  # the arc's end: the next arc, a free step
            sw += 1
            k = _arc_index(times, i, mu, k)
            ux0, uy0, cpsi, spsi, v, w, sp, kap, ild = _robot_arc(i, k, xj, yj, cj, sj, phij, v_max, plans,
                                                                  arc_poses)
            t_arc = times[i, k]
            t_end = times[i, k + 1]
        if it - sw >= max_iter:
            return mu, it  # budget exhausted: the last certified mu


@njit(**_JIT)
def _wall_arc(i, k, Ax, Ay, plans, arc_poses):
    """Robot i's arc k against a wall whose first end is ``(Ax, Ay)`` (safetime._wall_switch):
    ``(rx, ry, cphi, sphi, v, hw, sp, kap)``."""
    phi = arc_poses[i, k, 2]
    v = plans[i, k, 0]
    w = plans[i, k, 1]
    return (arc_poses[i, k, 0] - Ax, arc_poses[i, k, 1] - Ay, math.cos(phi), math.sin(phi), v, 0.5 * w, abs(v),
            abs(v * w))


@njit(**_JIT)
def _wall_pair(rx, ry, cphi, sphi, v, hw, clear, sp, kap, Dx, Dy, il2, mu, best, horizon,
               tol, max_iter, i, Ax, Ay, plans, times, arc_poses):
    """March one robot-wall pair (safetime._wall_evaluate) along robot i's plan (arc 0's
    rows are the arguments; the wall's first end is ``(Ax, Ay)``), as :func:`_robot_pair`;
    returns ``(value, iters)``."""
    k = 0
    t_arc = 0.0
    t_end = times[i, 1]
    if mu >= t_end:  # starts past its first arc
        k = _arc_index(times, i, mu, 0)
        rx, ry, cphi, sphi, v, hw, sp, kap = _wall_arc(i, k, Ax, Ay, plans, arc_poses)
        t_arc = times[i, k]
        t_end = times[i, k + 1]
    it = 0
    sw = 0
    while True:
        it += 1
        lm = mu - t_arc  # the arc's own time
        half = hw * lm
        sh = math.sin(half)
        ch = math.cos(half)
        ln = v * lm * (sh / half if half != 0.0 else 1.0)
        hx = cphi * ch - sphi * sh
        hy = sphi * ch + cphi * sh
        ex = hx * ch - hy * sh
        ey = hy * ch + hx * sh
        px = rx + ln * hx
        py = ry + ln * hy
        t = min(max((px * Dx + py * Dy) * il2, 0.0), 1.0)
        qx = px - t * Dx
        qy = py - t * Dy
        d = math.sqrt(qx * qx + qy * qy)
        F = d - clear
        step = 0.0
        if F > 0.0:
            g1 = v * (qx * ex + qy * ey) / d
            step = max(F / sp, _taylor_root(F, g1, kap))
        done, mu = _advance(mu, step, t_end, F, tol, horizon, best)
        if done:
            return mu, it
        if mu >= t_end:  # the arc's end: the next arc, a free step
            sw += 1
            k = _arc_index(times, i, mu, k)
            rx, ry, cphi, sphi, v, hw, sp, kap = _wall_arc(i, k, Ax, Ay, plans, arc_poses)
            t_arc = times[i, k]
            t_end = times[i, k + 1]
        if it - sw >= max_iter:
            return mu, it  # budget exhausted: the last certified mu


@njit(**_JIT)
def _kernel(poses, plans, arc_times, arc_length, arc_poses, speed, radii, own_margin, own_wall_margin,
            own_time_shift, v_max, w_max, horizon, walls,
            margin, wall_margin, tol, max_iter, t_star, pairs, group_lo, group_hi):
    """All safe times; ``v_max``, ``w_max`` (N,): robot j's limits make j's set;
    ``own_margin`` (N,): robot i's contact distances to every neighbour's set grow by
    ``own_margin[i]``, its wall clearance by ``own_wall_margin[i]``, for robot i's safe time
    only; ``own_time_shift`` (N,): robot i's pairs take j's set at ``mu + own_time_shift[i]``
    (not its walls). Robot i runs
    its plan: ``plans`` (N, K, 3), ``arc_times``, ``arc_length`` (N, K + 1), ``arc_poses`` (N,
    K, 3), ``speed`` (N,) as safetime._Arcs (every last arc infinite; a command is one
    infinite arc; the start poses from :func:`_start_poses`, a separate call: compiled
    apart, the kernel compiles faster). ``pairs``
    (P, 2): the candidate neighbour pairs (unordered, e.g.
    from a cKDTree), or the single row ``(-1, -1)``: test all pairs of robots ``i`` and
    ``j`` with ``group_lo[i] <= j < group_hi[i]`` (independent scenes of a vector env are
    groups of consecutive robots; one scene: 0 and N). Returns ``(times, limiter,
    wall, axes, n_pairs, n_iter)``, ``axes`` (N, 2) the corrected semi-axes of the limiting
    neighbour's ellipse at ``times`` (reachability.reachable_ellipse; NaN unless limited by
    a robot)."""
    n = poses.shape[0]
    m = walls.shape[0]
    times = np.full(n, horizon)
    limiter = np.full(n, -1, dtype=np.intp)
    wall = np.full(n, -1, dtype=np.intp)
    axes = np.full((n, 2), np.nan)
    n_pairs = 0
    n_iter = 0
    everyone = pairs.shape[0] == 1 and pairs[0, 0] < 0
    if everyone:
        pair_start = np.zeros(1, dtype=np.intp)
        pair_other = pair_start
    else:
        pair_start, pair_other = adjacency(pairs, n)
    # per-wall constants (safetime._certified_walls)
    wAx = np.empty(m)
    wAy = np.empty(m)
    wDx = np.empty(m)
    wDy = np.empty(m)
    wil2 = np.empty(m)
    wsize = np.empty(m)
    for k in range(m):
        wAx[k] = walls[k, 0, 0]
        wAy[k] = walls[k, 0, 1]
        wDx[k] = walls[k, 1, 0] - wAx[k]
        wDy[k] = walls[k, 1, 1] - wAy[k]
        len2 = wDx[k] * wDx[k] + wDy[k] * wDy[k]
        wil2[k] = 1.0 / len2 if len2 > 0.0 else 0.0
        wsize[k] = max(max(abs(walls[k, 0, 0]), abs(walls[k, 0, 1])),
                       max(abs(walls[k, 1, 0]), abs(walls[k, 1, 1])))
    cphis = np.empty(n)
    sphis = np.empty(n)
    sizes = np.empty(n)
    for i in range(n):
        cphis[i] = math.cos(poses[i, 2])
        sphis[i] = math.sin(poses[i, 2])
        # (robot i's own path starts at arc_poses[i, 0]: its pose, or the point own_offset
        # ahead of it; the rounding slack covers both)
        sizes[i] = max(max(abs(poses[i, 0]), abs(poses[i, 1])),
                       max(abs(arc_poses[i, 0, 0]), abs(arc_poses[i, 0, 1])))
    cap = n + m
    start = np.empty(cap)
    kind = np.empty(cap, dtype=np.intp)   # j >= 0: robot j; -1 - k: wall k
    order = np.empty(cap, dtype=np.intp)
    cand = np.empty((cap, 5))             # per candidate: the march's inputs
    for i in range(n):
        xi = arc_poses[i, 0, 0]  # robot i's own path (== poses[i] without an own offset)
        yi = arc_poses[i, 0, 1]
        phi = arc_poses[i, 0, 2]
        cphi = math.cos(phi)
        sphi = math.sin(phi)
        v = plans[i, 0, 0]  # the first arc; the disc bounds with the plan's speed
        w = plans[i, 0, 1]
        sp = abs(v)
        kap = abs(v * w)
        smax = speed[i]
        t_first = arc_times[i, 1]
        size_i = sizes[i]
        om = own_margin[i]  # robot i's own margin: its rho_ij (0: bit for bit as before)
        tsh = own_time_shift[i]  # robot i's own time shift: j's set at mu + tsh (0: as before)
        Rj = v / w
        use_circle = abs(Rj) <= MAX_CIRCLE
        c = 0
        # robot candidates: the disc bound T0 = (d0 - rho) / (|v_i| + v_max[j]) below L;
        # start at the larger of T0 and the circle bound (safetime._certified_robots)
        if everyone:
            lo, hi = group_lo[i], group_hi[i]
        else:
            lo, hi = pair_start[i], pair_start[i + 1]
        for q in range(lo, hi):
            j = q if everyone else pair_other[q]
            if j == i:
                continue
            dx = xi - poses[j, 0]
            dy = yi - poses[j, 1]
            rho = radii[i] + radii[j] + margin + om
            d0 = math.sqrt(dx * dx + dy * dy)
            vj = v_max[j]
            # own time shift: j's disc at mu has radius vj (mu + tsh), so the disc-bound
            # filter and start (and the circle bound) see the gap lowered by vj tsh
            # (safetime._march_robot_pairs); a negative start is clipped to 0 below
            lag = vj * tsh
            if not d0 - rho - lag < (smax + vj) * horizon:
                continue
            rho += ABS_SLACK + REL_SLACK * max(size_i, sizes[j])
            t0 = _first_reach(arc_times, arc_length, plans, i, vj, d0 - rho - lag)
            cj = cphis[j]
            sj = sphis[j]
            ux = cj * dx + sj * dy
            uy = -sj * dx + cj * dy
            psi = phi - poses[j, 2]
            cpsi = math.cos(psi)
            spsi = math.sin(psi)
            if use_circle:
                cx = ux - Rj * spsi
                cy = uy + Rj * cpsi
                tcirc = (math.sqrt(cx * cx + cy * cy) - abs(Rj) - rho - lag) / vj
            else:
                tcirc = 0.0
            kind[c] = j
            start[c] = min(max(max(t0, min(tcirc, t_first)), 0.0), horizon)
            cand[c, 0] = ux
            cand[c, 1] = uy
            cand[c, 2] = cpsi
            cand[c, 3] = spsi
            cand[c, 4] = rho
            c += 1
        # wall candidates: within reach of the path, and of its circle (safetime._certified_walls)
        circ = abs(w) > 0.0 and sp <= MAX_CIRCLE * abs(w) and t_first >= horizon
        R = v / w if circ else 0.0
        aR = abs(R)
        clear0 = radii[i] + wall_margin + own_wall_margin[i]
        for k in range(m):
            rx = xi - wAx[k]
            ry = yi - wAy[k]
            tt = min(max((rx * wDx[k] + ry * wDy[k]) * wil2[k], 0.0), 1.0)
            qx = rx - tt * wDx[k]
            qy = ry - tt * wDy[k]
            d0 = math.sqrt(qx * qx + qy * qy)
            clear = clear0 + (ABS_SLACK + REL_SLACK * max(size_i, wsize[k]))
            gap0 = d0 - clear  # the march's clearance, slack included (as in safetime.py)
            if not (gap0 < smax * horizon or gap0 <= 0.0):
                continue
            if circ:
                cxr = rx - R * sphi
                cyr = ry + R * cphi
                tc = min(max((cxr * wDx[k] + cyr * wDy[k]) * wil2[k], 0.0), 1.0)
                ux = cxr - tc * wDx[k]
                uy = cyr - tc * wDy[k]
                dmin = math.sqrt(ux * ux + uy * uy)
                ux = cxr - wDx[k]
                uy = cyr - wDy[k]
                dmax = math.sqrt(max(cxr * cxr + cyr * cyr, ux * ux + uy * uy))
                big = 1e-9 + 2e-12 * (size_i + wsize[k] + aR)
                if max(dmin - aR, aR - dmax) > clear0 + big:
                    continue
            kind[c] = -1 - k
            start[c] = min(max(_first_reach(arc_times, arc_length, plans, i, 0.0, d0 - clear), 0.0), horizon)
            cand[c, 0] = rx
            cand[c, 1] = ry
            cand[c, 4] = clear
            c += 1
        n_pairs += c
        # the candidates by certified start (insertion sort, stable: few per robot)
        for q in range(c):
            order[q] = q
            r = q
            while r > 0 and start[order[r - 1]] > start[q]:
                order[r] = order[r - 1]
                r -= 1
            order[r] = q
        best = horizon
        robot_best = math.inf
        wall_best = math.inf
        lim = -1
        lim_wall = -1
        for r in range(c):
            q = order[r]
            mu0 = start[q]
            if mu0 > best or mu0 >= horizon:
                break  # sorted: no later pair can lower (or tie) the minimum of Eq 48
            j = kind[q]
            if j >= 0:
                val, it = _robot_pair(cand[q, 0], cand[q, 1], cand[q, 2], cand[q, 3], v, w,
                                      cand[q, 4], sp, kap, 1.0 / (sp + v_max[j]), mu0, best, v_max[j],
                                      w_max[j], horizon, t_star, tol, max_iter, i, poses[j, 0], poses[j, 1],
                                      cphis[j], sphis[j], poses[j, 2], plans, arc_times, arc_poses, tsh)
                if val < robot_best or (val == robot_best and j < lim):
                    robot_best = val
                    lim = j
            else:
                k = -1 - j
                val, it = _wall_pair(cand[q, 0], cand[q, 1], cphi, sphi, v, 0.5 * w, cand[q, 4],
                                     sp, kap, wDx[k], wDy[k], wil2[k], mu0, best, horizon, tol,
                                     max_iter, i, wAx[k], wAy[k], plans, arc_times, arc_poses)
                if val < wall_best or (val == wall_best and k < lim_wall):
                    wall_best = val
                    lim_wall = k
            n_iter = max(n_iter, it)
            best = min(best, val)
        times[i] = best
        if robot_best <= wall_best and robot_best < horizon:
            limiter[i] = lim
            unit = v_max[lim] / w_max[lim]   # the limiting neighbour's own set, at its time
            t = (best + tsh) * w_max[lim]   # reachability._axes, in metres
            al = 1.0 - math.cos(t) if t <= _HALF_PI else t - _HALF_PI + 1.0
            if t <= t_star:
                axes[i, 0] = math.sqrt(max(2.0 * (t * t - al * al), 0.0)) * unit
                axes[i, 1] = _SQRT2 * al * unit
            else:
                axes[i, 0] = t * unit
                axes[i, 1] = t * unit
        elif wall_best < robot_best and wall_best < horizon:
            limiter[i] = -2
            wall[i] = lim_wall
    return times, limiter, wall, axes, n_pairs, n_iter
