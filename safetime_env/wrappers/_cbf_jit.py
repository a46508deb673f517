"""The barrier filter of :mod:`safetime_env.wrappers.cbf` compiled with numba: the whole
filter (assembly and exact 2-D active-set solve) in one pass per robot.

The solver has the same candidates, feasibility test and tie rule as ``cbf._active_set``:
the minimizer of ``||x - x0||^2`` over ``a x >= b`` (x0 infeasible) is the closest
feasible candidate among the projections onto a violated row and, if none of those is
feasible, the vertices of two rows at least one of which is violated. The NumPy version
builds all ``m (m - 1) / 2`` vertices of every robot and sorts them; here each robot scans
its candidates once and tests a vertex's feasibility only if it is closer than the best
feasible one found so far. :func:`filter_commands` builds each robot's barriers and rows
exactly as ``cbf._barriers`` and ``cbf._rows`` do (same formulas, same order of
operations, same row order), so its output equals the NumPy filter's bit for bit on the
tested states. Used by ``cbf`` when numba imports (the ``fast`` extra).

Per-robot limits: ``v_max``, ``w_max`` and what derives from them (``cbf._Limits``) are
(N,) arrays; robot i's rows and box use its own values (``cbf`` repeats scalars, which
gives the scalar filter's results bit for bit).

Version history: v0 (initial); v1: per-robot limits.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from safetime_env.neighbours_jit import adjacency


@njit(cache=True, nogil=True, error_model="numpy")
def _feasible_point(a, b, s, m, px, py, tol):
    for r in range(m):
        if px * a[s, r, 0] + py * a[s, r, 1] - b[s, r] < -tol:
            return False
    return True


@njit(cache=True, nogil=True, error_model="numpy")
def _solve_one(a, b, s, m, x, y, tol, viol, an2):
    """Problem ``s`` of ``a`` (S, m_max, 2), ``b`` (S, m_max), its first ``m`` rows:
    ``(found, x, y)`` of the minimizer of ``||(x, y) - x0||^2`` (x0 = (x, y) infeasible).
    ``viol``, ``an2``: scratch of length >= m."""
    best = math.inf
    bx = 0.0
    by = 0.0
    # (1) projections onto the violated rows
    for p in range(m):
        a0 = a[s, p, 0]
        a1 = a[s, p, 1]
        n2 = a0 * a0 + a1 * a1
        an2[p] = n2
        slack = b[s, p] - (a0 * x + a1 * y)
        viol[p] = slack > 0.0 and n2 > 1e-300
        if viol[p]:
            t = slack / n2
            d2 = t * t * n2
            if d2 < best:
                px = x + t * a0
                py = y + t * a1
                if _feasible_point(a, b, s, m, px, py, tol):
                    best = d2
                    bx = px
                    by = py
    # (2) if no projection is feasible: vertices of two rows, one of them violated
    for p in range(m if best == math.inf else 0):
        ap0 = a[s, p, 0]
        ap1 = a[s, p, 1]
        bp = b[s, p]
        for q in range(p + 1, m):
            if not (viol[p] or viol[q]):
                continue
            aq0 = a[s, q, 0]
            aq1 = a[s, q, 1]
            det = ap0 * aq1 - ap1 * aq0
            if not abs(det) > 1e-12 * math.sqrt(an2[p] * an2[q]) + 1e-300:
                continue
            bq = b[s, q]
            cx = (bp * aq1 - bq * ap1) / det
            cy = (ap0 * bq - aq0 * bp) / det
            d2 = (cx - x) ** 2 + (cy - y) ** 2
            if d2 < best and _feasible_point(a, b, s, m, cx, cy, tol):
                best = d2
                bx = cx
                by = cy
    return best < math.inf, bx, by


@njit(cache=True, nogil=True, error_model="numpy")
def _push(bar, k, dx, dy, big, share):
    """Row k of the barrier table: ``d``, ``||d||``, ``h = ||d||^2 - D^2``, ``share``, ``D``."""
    dist = math.hypot(dx, dy)
    bar[k, 0] = dx
    bar[k, 1] = dy
    bar[k, 2] = dist
    bar[k, 3] = dist * dist - big * big
    bar[k, 4] = share
    bar[k, 5] = big
    return k + 1


@njit(cache=True, nogil=True, error_model="numpy")
def _body_bound(bdx, bdy, big, share, hx, hy, body_rate, dt, v_max, cos_a, sin_a, bounds):
    """One barrier's body rows (``cbf._recovery_rows``, the same operations): tighten
    ``bounds = [lower, upper]`` on ``x1 = v / v_max``. ``(bdx, bdy)`` from the obstacle to
    the robot's centre, ``big`` the centre distance to keep."""
    bdist = math.hypot(bdx, bdy)
    allow = body_rate * share * max(bdist - big, 0.0) / (dt * v_max)
    if not bdist > 1e-12:
        bounds[0] = max(bounds[0], 0.0)
        bounds[1] = min(bounds[1], 0.0)
        return
    ce = min(max(bdx / bdist * hx + bdy / bdist * hy, -1.0), 1.0)
    se = math.sqrt(1.0 - ce * ce)
    fwd = 1.0 if ce <= -cos_a else max(se * sin_a - ce * cos_a, 0.0)
    bwd = 1.0 if ce >= cos_a else max(ce * cos_a + se * sin_a, 0.0)
    if fwd > 0.0:
        bounds[1] = min(bounds[1], allow / fwd)
    if bwd > 0.0:
        bounds[0] = max(bounds[0], -allow / bwd)


@njit(cache=True, nogil=True, error_model="numpy")
def _assemble(rows, rhs, k, ra0, ra1, rc, rb, bar, kappa, tol, h_round, relaxed, bounds, slow):
    """The robot's problem in ``rows``, ``rhs`` (problem 0): the box, the binding rows of
    its ``k`` barriers by kind ((a0, a1 -+ c), kappa (a0, a1) -+ c: ``cbf._rows``; with
    ``relaxed`` a violated barrier has none), then its body rows (``cbf._recovery_rows``),
    then, for the slow band (``slow < 1``), the band's box. Returns the number of rows."""
    rows[0, 0, 0] = 1.0
    rows[0, 0, 1] = 0.0
    rows[0, 1, 0] = -1.0
    rows[0, 1, 1] = 0.0
    rows[0, 2, 0] = 0.0
    rows[0, 2, 1] = 1.0
    rows[0, 3, 0] = 0.0
    rows[0, 3, 1] = -1.0
    for r in range(4):
        rhs[0, r] = -1.0
    m = 4
    for kind in range(4):
        scale = 1.0 if kind < 2 else kappa
        sign = -1.0 if kind % 2 == 0 else 1.0
        for q in range(k):
            b = rb[q]
            if relaxed and bar[q, 3] <= -h_round:
                continue
            a0 = scale * ra0[q] if kind >= 2 else ra0[q]
            a1 = (scale * ra1[q] if kind >= 2 else ra1[q]) + sign * rc[q]
            if b > -(abs(a0) + abs(a1)) + tol:
                rows[0, m, 0] = a0
                rows[0, m, 1] = a1
                rhs[0, m] = b
                m += 1
    if bounds[0] > -1.0 + tol:
        rows[0, m, 0] = 1.0
        rows[0, m, 1] = 0.0
        rhs[0, m] = bounds[0]
        m += 1
    if -bounds[1] > -1.0 + tol:
        rows[0, m, 0] = -1.0
        rows[0, m, 1] = 0.0
        rhs[0, m] = -bounds[1]
        m += 1
    if slow < 1.0:
        rows[0, m, 0] = 1.0
        rows[0, m, 1] = 0.0
        rhs[0, m] = -slow
        rows[0, m + 1, 0] = -1.0
        rows[0, m + 1, 1] = 0.0
        rhs[0, m + 1] = -slow
        m += 2
    return m


@njit(cache=True, nogil=True, error_model="numpy")
def _meets(rows, rhs, m, x, y, tol):
    """``(x, y)`` lies in the box (within tol) and meets every row after the box."""
    if not (abs(x) <= 1.0 + tol and abs(y) <= 1.0 + tol):
        return False
    for r in range(4, m):
        if not rows[0, r, 0] * x + rows[0, r, 1] * y - rhs[0, r] >= -tol:
            return False
    return True


@njit(cache=True, nogil=True, error_model="numpy")
def filter_commands(poses, commands, radii, walls, pairs, v_max, w_max, dt, gamma, l,
                    safety_margin, wall_margin, wall_radius, search_radius, reach, kappa, tol,
                    h_round, overshoot, recovery_cap, body_rate, body_pair, body_wall, cos_a, sin_a,
                    group_lo, group_hi, slow):
    """The whole of ``cbf.barrier_filter`` after its input checks, robot by robot: the
    barriers (``cbf._barriers``), their four rows each (``cbf._rows``, same order: by row
    kind, then barrier) and the body rows of a robot outside the safe set
    (``cbf._recovery_rows``), the nominal's feasibility and, if needed, the QP; where the
    rate rows make it infeasible, the relaxed problem. ``pairs`` (P, 2): candidate
    look-ahead pairs (a cKDTree's), or the single row (-1, -1) for all pairs of robots
    ``i``, ``j`` with ``group_lo[i] <= j < group_hi[i]`` (one scene: 0 and N). ``overshoot``,
    ``recovery_cap``: of the distance rate outside the safe set; ``body_pair``,
    ``body_wall``: what the body rows keep beyond the radii; ``cos_a``, ``sin_a``: of the
    heading sweep; ``slow``: the slow band's share of ``v_max`` (``cbf._SLOW``). Per robot,
    (N,) each (``cbf._Limits``): ``v_max``, ``w_max`` (its box), ``reach`` (its look-ahead
    travel per period), ``kappa``, ``recovery_cap``, ``cos_a``, ``sin_a``. Returns
    ``(filtered (N, 2), failed (N,), clearance (N,), n_constraints, recovering (N,))``."""
    n = poses.shape[0]
    m_walls = walls.shape[0]
    filtered = commands.copy()
    failed = np.zeros(n, dtype=np.bool_)
    recovering = np.zeros(n, dtype=np.bool_)
    clearance = np.full(n, math.inf)
    px = np.empty(n)
    py = np.empty(n)
    hx = np.empty(n)
    hy = np.empty(n)
    for i in range(n):
        hx[i] = math.cos(poses[i, 2])
        hy[i] = math.sin(poses[i, 2])
        px[i] = poses[i, 0] + l * hx[i]
        py[i] = poses[i, 1] + l * hy[i]
    everyone = pairs.shape[0] == 1 and pairs[0, 0] < 0
    if everyone:
        start = np.zeros(1, dtype=np.intp)
        other = start
    else:
        start, other = adjacency(pairs, n)
    cap = n + m_walls
    bar = np.empty((cap, 6))   # per barrier of the robot: d (2), dist, h, share, D
    ra0 = np.empty(cap)        # per barrier: a0, a1, c, b
    ra1 = np.empty(cap)
    rc = np.empty(cap)
    rb = np.empty(cap)
    rcs = np.empty(cap)        # c of the slow band
    rows = np.empty((1, 8 + 4 * cap, 2))
    rhs = np.empty((1, 8 + 4 * cap))
    viol = np.zeros(8 + 4 * cap, dtype=np.bool_)
    an2 = np.zeros(8 + 4 * cap)
    bounds = np.empty(2)       # body rows: [lower, upper] on v / v_max
    n_constraints = 0
    r2 = search_radius * search_radius
    for i in range(n):
        vm = v_max[i]   # robot i's own limits: its box, its rows
        wm = w_max[i]
        v_slow = slow * vm
        k = 0
        bounds[0] = -math.inf
        bounds[1] = math.inf
        if everyone:
            lo, hi = group_lo[i], group_hi[i]
        else:
            lo, hi = start[i], start[i + 1]
        for q in range(lo, hi):
            j = q if everyone else other[q]
            if j == i:
                continue
            dx = px[i] - px[j]
            dy = py[i] - py[j]
            if everyone and not dx * dx + dy * dy <= r2:
                continue
            k = _push(bar, k, dx, dy, radii[i] + radii[j] + 2.0 * l + safety_margin, 0.5)
            if bar[k - 1, 3] <= -h_round:
                recovering[i] = True
                _body_bound(poses[i, 0] - poses[j, 0], poses[i, 1] - poses[j, 1],
                            radii[i] + radii[j] + body_pair, 0.5, hx[i], hy[i], body_rate, dt,
                            vm, cos_a[i], sin_a[i], bounds)
        for w in range(m_walls):
            ax = walls[w, 0, 0]
            ay = walls[w, 0, 1]
            abx = walls[w, 1, 0] - ax
            aby = walls[w, 1, 1] - ay
            ab2 = abx * abx + aby * aby
            relx = px[i] - ax
            rely = py[i] - ay
            t = (relx * abx + rely * aby) / ab2 if ab2 > 0 else 0.0
            t = min(max(t, 0.0), 1.0)
            dx = relx - t * abx
            dy = rely - t * aby
            big = radii[i] + l + wall_margin + wall_radius
            if math.hypot(dx, dy) < big + reach[i]:
                k = _push(bar, k, dx, dy, big, 1.0)
                if bar[k - 1, 3] <= -h_round:
                    recovering[i] = True
                    relx = poses[i, 0] - ax
                    rely = poses[i, 1] - ay
                    t = (relx * abx + rely * aby) / ab2 if ab2 > 0 else 0.0
                    t = min(max(t, 0.0), 1.0)
                    _body_bound(relx - t * abx, rely - t * aby, radii[i] + body_wall, 1.0, hx[i],
                                hy[i], body_rate, dt, vm, cos_a[i], sin_a[i], bounds)
        n_constraints += k
        degenerate = False
        for q in range(k):
            dist = bar[q, 2]
            clearance[i] = min(clearance[i], dist - math.sqrt(max(dist * dist - bar[q, 3], 0.0)))
            if dist > 1e-12:
                nx = bar[q, 0] / dist
                ny = bar[q, 1] / dist
                den = dist
            else:
                nx = 0.0
                ny = 0.0
                den = 1.0
                degenerate = True
            ne = nx * hx[i] + ny * hy[i]
            nperp = -nx * hy[i] + ny * hx[i]
            ra0[q] = vm * ne
            ra1[q] = l * wm * nperp
            rc[q] = (max(ne, 0.0) * l * wm + abs(nperp) * vm) * (0.5 * wm * dt)
            rcs[q] = (max(ne, 0.0) * l * wm + abs(nperp) * v_slow) * (0.5 * wm * dt)
            h = bar[q, 3]
            if h > -h_round:
                rb[q] = -gamma * bar[q, 4] * max(h, 0.0) / (2.0 * den)
            else:  # outside: a rate on the distance (cbf._rows)
                rb[q] = min(gamma * bar[q, 4] * ((bar[q, 5] - dist) + overshoot), bar[q, 4] * recovery_cap[i])
        x = commands[i, 0] / vm
        y = commands[i, 1] / wm
        found = False
        for relaxed in (False, True):
            if not relaxed and degenerate:
                continue  # coincident look-ahead points have no rate rows: relax at once
            m = _assemble(rows, rhs, k, ra0, ra1, rc, rb, bar, kappa[i], tol, h_round, relaxed, bounds, 1.0)
            if _meets(rows, rhs, m, x, y, tol):
                found = True  # the nominal meets every row (the box within tol): kept bit for bit
                break
            m = _assemble(rows, rhs, k, ra0, ra1, rcs, rb, bar, kappa[i], tol, h_round, relaxed, bounds, slow)
            if _meets(rows, rhs, m, x, y, tol):
                found = True
                break
            # both bands (cbf._filter_numpy): the closer solution, the full band on a tie
            ok_s, sx, sy = _solve_one(rows, rhs, 0, m, x, y, tol, viol, an2)
            m = _assemble(rows, rhs, k, ra0, ra1, rc, rb, bar, kappa[i], tol, h_round, relaxed, bounds, 1.0)
            ok_f, fx, fy = _solve_one(rows, rhs, 0, m, x, y, tol, viol, an2)
            best = math.inf
            if ok_f:
                fx = min(max(fx, -1.0), 1.0)
                fy = min(max(fy, -1.0), 1.0)
                best = (fx - x) ** 2 + (fy - y) ** 2
            if ok_s:
                sx = min(max(sx, -1.0), 1.0)
                sy = min(max(sy, -1.0), 1.0)
                if (sx - x) ** 2 + (sy - y) ** 2 < best:
                    fx = sx
                    fy = sy
                    best = 0.0
            if ok_f or ok_s:
                filtered[i, 0] = fx * vm
                filtered[i, 1] = fy * wm
                found = True
                break
        if not found:  # the defined fallback: stop (only if the solver failed)
            filtered[i, 0] = 0.0
            filtered[i, 1] = 0.0
            failed[i] = True
    return filtered, failed, clearance, n_constraints, recovering
