"""The compiled twin of the ray casting in :mod:`safetime_env.sensing`: the nearest wall hit
of every ray of every robot, one loop over (robot, ray, wall) instead of the (M, R * walls)
temporaries of the NumPy version. The same floating-point operations in the same order (no
fast-math, no fused multiply-add), so both give the same bits (a test holds them to it).
Needs numba (the ``fast`` extra).

Version history: v0 (initial).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["ray_hits"]


@njit(cache=True, nogil=True, error_model="numpy")
def ray_hits(x: np.ndarray, y: np.ndarray, d0: np.ndarray, d1: np.ndarray, walls: np.ndarray,
             ray_range: float, out: np.ndarray) -> None:
    """``out[i, r]`` = distance along ray ``(d0, d1)[i, r]`` from ``(x, y)[i]`` to the nearest
    wall segment ``walls[k] = (ax, ay, ex, ey)`` (start, direction) it hits, ``/ ray_range``
    (inf: no hit). Solves ``p + t d = a + u e`` as the NumPy version does."""
    m, n_rays = d0.shape
    for i in range(m):
        for r in range(n_rays):
            best = np.inf
            for k in range(walls.shape[0]):
                ap0 = walls[k, 0] - x[i]
                ap1 = walls[k, 1] - y[i]
                e0 = walls[k, 2]
                e1 = walls[k, 3]
                denom = d0[i, r] * e1 - d1[i, r] * e0
                t = (ap0 * e1 - ap1 * e0) / denom
                u = (ap0 * d1[i, r] - ap1 * d0[i, r]) / denom
                if abs(denom) > 1e-12 and t >= 0 and u >= 0 and u <= 1 and t < best:
                    best = t
            out[i, r] = best / ray_range
