"""The compiled twin of :meth:`safetime_env.commitments.Commitments` 's standing-tail check.
Needs numba (the ``fast`` extra); the NumPy version is the reference (same booleans).

Version history: v0 (initial, issue 15).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["tail_clear"]


@njit(cache=True, nogil=True)
def tail_clear(a: np.ndarray, b: np.ndarray, clearance: np.ndarray, upto: np.ndarray) -> np.ndarray:
    """(P, T): standing at ``a[p, s]`` keeps ``clearance[p]`` from ``b[p, k]`` for every
    ``k >= s``; only for ``s < upto[p]`` (False beyond: the run failed there already)."""
    pairs, steps = a.shape[0], a.shape[1]
    out = np.zeros((pairs, steps), dtype=np.bool_)
    for p in range(pairs):
        c2 = clearance[p] * clearance[p]
        for s in range(upto[p]):
            x, y = a[p, s, 0], a[p, s, 1]
            ok = True
            for k in range(s, steps):
                dx = x - b[p, k, 0]
                dy = y - b[p, k, 1]
                if dx * dx + dy * dy < c2:
                    ok = False
                    break
            out[p, s] = ok
    return out
