"""The compiled twin of :meth:`safetime_env.commitments.Commitments` 's standing-tail check.
Needs numba (the ``fast`` extra); the NumPy version is the reference (same booleans).

Version history: v0 (initial, issue 15).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["tail_clear"]


@njit(cache=True, nogil=True)
def _point_chord(px: float, py: float, x0: float, y0: float, x1: float, y1: float) -> float:
    dx, dy = x1 - x0, y1 - y0
    length2 = dx * dx + dy * dy
    wx, wy = px - x0, py - y0
    tau = 0.0
    if length2 > 0.0:
        tau = min(max((wx * dx + wy * dy) / length2, 0.0), 1.0)
    return np.hypot(wx - tau * dx, wy - tau * dy)


@njit(cache=True, nogil=True)
def tail_clear(a: np.ndarray, b: np.ndarray, clearance: np.ndarray, upto: np.ndarray) -> np.ndarray:
    """(P, T): standing at ``a[p, s]`` keeps ``clearance[p]`` from every chord ``b[p, k]
    -> b[p, k + 1]``, ``k >= s``, and from ``b[p, -1]``; only for ``s < upto[p]`` (False
    beyond: the run failed there already). A point farther than the clearance from the
    box round the rest of ``b`` needs no chord."""
    pairs, steps = a.shape[0], a.shape[1]
    out = np.zeros((pairs, steps), dtype=np.bool_)
    lo = np.empty((steps, 2))
    hi = np.empty((steps, 2))
    for p in range(pairs):
        c = clearance[p]
        # the box round b[p, k:] for every k (suffix minima and maxima)
        lo[steps - 1, 0] = hi[steps - 1, 0] = b[p, steps - 1, 0]
        lo[steps - 1, 1] = hi[steps - 1, 1] = b[p, steps - 1, 1]
        for k in range(steps - 2, -1, -1):
            lo[k, 0] = min(lo[k + 1, 0], b[p, k, 0])
            lo[k, 1] = min(lo[k + 1, 1], b[p, k, 1])
            hi[k, 0] = max(hi[k + 1, 0], b[p, k, 0])
            hi[k, 1] = max(hi[k + 1, 1], b[p, k, 1])
        for s in range(upto[p]):
            x, y = a[p, s, 0], a[p, s, 1]
            gx = max(lo[s, 0] - x, x - hi[s, 0], 0.0)
            gy = max(lo[s, 1] - y, y - hi[s, 1], 0.0)
            if gx * gx + gy * gy >= c * c:
                out[p, s] = True
                continue
            ok = True
            for k in range(s, steps):
                k1 = min(k + 1, steps - 1)
                if _point_chord(x, y, b[p, k, 0], b[p, k, 1], b[p, k1, 0], b[p, k1, 1]) < c:
                    ok = False
                    break
            out[p, s] = ok
    return out
