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

Version history: v0 (initial).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from safetime_env._safetime_jit import _adjacency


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
    """Row k of the barrier table: ``d``, ``||d||``, ``h = ||d||^2 - D^2``, ``share``."""
    dist = math.hypot(dx, dy)
    bar[k, 0] = dx
    bar[k, 1] = dy
    bar[k, 2] = dist
    bar[k, 3] = dist * dist - big * big
    bar[k, 4] = share
    return k + 1


@njit(cache=True, nogil=True, error_model="numpy")
def filter_commands(poses, commands, radii, walls, pairs, v_max, w_max, dt, gamma, l,
                    safety_margin, wall_margin, wall_radius, search_radius, reach, kappa, tol,
                    h_round):
    """The whole of ``cbf.barrier_filter`` after its input checks, robot by robot: the
    barriers (``cbf._barriers``), their four rows each (``cbf._rows``, same order: by row
    kind, then barrier), the nominal's feasibility and, if needed, the QP. ``pairs``
    (P, 2): candidate look-ahead pairs (a cKDTree's), or the single row (-1, -1) for all.
    Returns ``(filtered (N, 2), failed (N,), clearance (N,), n_constraints)``."""
    n = poses.shape[0]
    m_walls = walls.shape[0]
    filtered = commands.copy()
    failed = np.zeros(n, dtype=np.bool_)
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
        start, other = _adjacency(pairs, n)
    cap = n + m_walls
    bar = np.empty((cap, 5))   # per barrier of the robot: d (2), dist, h, share
    ra0 = np.empty(cap)        # per barrier: a0, a1, c, b
    ra1 = np.empty(cap)
    rc = np.empty(cap)
    rb = np.empty(cap)
    rows = np.empty((1, 4 + 4 * cap, 2))
    rhs = np.empty((1, 4 + 4 * cap))
    viol = np.zeros(4 + 4 * cap, dtype=np.bool_)
    an2 = np.zeros(4 + 4 * cap)
    n_constraints = 0
    r2 = search_radius * search_radius
    for i in range(n):
        k = 0
        if everyone:
            lo, hi = 0, n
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
            if math.hypot(dx, dy) < big + reach:
                k = _push(bar, k, dx, dy, big, 1.0)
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
            ra0[q] = v_max * ne
            ra1[q] = l * w_max * nperp
            rc[q] = (max(ne, 0.0) * l * w_max + abs(nperp) * v_max) * (0.5 * w_max * dt)
            h = bar[q, 3]
            if h > -h_round:
                h = max(h, 0.0)
            rb[q] = -gamma * bar[q, 4] * h / (2.0 * den)
        # the box, then the binding rows by kind: (a0, a1 -+ c), kappa (a0, a1) -+ c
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
                a0 = scale * ra0[q] if kind >= 2 else ra0[q]
                a1 = (scale * ra1[q] if kind >= 2 else ra1[q]) + sign * rc[q]
                if rb[q] > -(abs(a0) + abs(a1)) + tol:
                    rows[0, m, 0] = a0
                    rows[0, m, 1] = a1
                    rhs[0, m] = rb[q]
                    m += 1
        x = commands[i, 0] / v_max
        y = commands[i, 1] / w_max
        keep = not degenerate and abs(x) <= 1.0 + tol and abs(y) <= 1.0 + tol
        r = 4
        while keep and r < m:
            keep = rows[0, r, 0] * x + rows[0, r, 1] * y - rhs[0, r] >= -tol
            r += 1
        if keep:
            continue  # the nominal meets every row (the box within tol): kept bit for bit
        if degenerate:
            found = False
        else:
            found, x, y = _solve_one(rows, rhs, 0, m, x, y, tol, viol, an2)
        if found:
            filtered[i, 0] = min(max(x, -1.0), 1.0) * v_max
            filtered[i, 1] = min(max(y, -1.0), 1.0) * w_max
        else:  # the defined fallback: stop
            filtered[i, 0] = 0.0
            filtered[i, 1] = 0.0
            failed[i] = True
    return filtered, failed, clearance, n_constraints
