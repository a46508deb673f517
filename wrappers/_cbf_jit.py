"""The exact 2-D active-set solver of :mod:`safetime_env.wrappers.cbf`, compiled with numba.

Same candidates, same feasibility test, same tie rule as ``cbf._active_set`` (read it):
the minimizer of ``||x - x0||^2`` over ``a x >= b`` (x0 infeasible) is the closest
feasible candidate among the projections onto a violated row and, if none of those is
feasible, the vertices of two rows at least one of which is violated. The NumPy version
builds all ``m (m - 1) / 2`` vertices of every robot and sorts them; here each robot scans
its candidates once and tests a vertex's feasibility only if it is closer than the best
feasible one found so far. Used by ``cbf`` when numba imports (the ``fast`` extra).

Version history: v0 (initial).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, error_model="numpy")
def _feasible_point(a, b, s, m, px, py, tol):
    for r in range(m):
        if px * a[s, r, 0] + py * a[s, r, 1] - b[s, r] < -tol:
            return False
    return True


@njit(cache=True, nogil=True, error_model="numpy")
def active_set(a, b, x0, counts, tol):
    """a (S, m, 2), b (S, m) padded rows, x0 (S, 2), counts (S,) rows in use -> (x, found)."""
    n_prob = a.shape[0]
    out = np.zeros((n_prob, 2))
    found = np.zeros(n_prob, dtype=np.bool_)
    viol = np.zeros(a.shape[1], dtype=np.bool_)
    an2 = np.zeros(a.shape[1])
    for s in range(n_prob):
        m = counts[s]
        x = x0[s, 0]
        y = x0[s, 1]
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
        if best < math.inf:
            out[s, 0] = bx
            out[s, 1] = by
            found[s] = True
    return out, found
