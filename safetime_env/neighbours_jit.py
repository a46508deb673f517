"""The compiled twin of :mod:`safetime_env.neighbours`: pair lists as the compiled kernels
(the safe-time kernel and the barrier filter) walk them. Needs numba (the ``fast`` extra).

Version history: v0 (initial: from ``_safetime_jit``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["adjacency"]


@njit(cache=True, nogil=True)
def adjacency(pairs: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Unordered pairs (P, 2) -> CSR ``(start (N + 1,), other (2P,))``: both directions,
    each robot's neighbours in the order of the list (counting sort, O(N + P))."""
    start = np.zeros(n + 1, dtype=np.intp)
    for q in range(pairs.shape[0]):
        start[pairs[q, 0] + 1] += 1
        start[pairs[q, 1] + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    fill = start[:n].copy()
    other = np.empty(start[n], dtype=np.intp)
    for q in range(pairs.shape[0]):
        i = pairs[q, 0]
        j = pairs[q, 1]
        other[fill[i]] = j
        fill[i] += 1
        other[fill[j]] = i
        fill[j] += 1
    return start, other
