"""Which robot pairs a kernel looks at: the pair finding shared by the safe-time kernel and
the barrier filter (both implementations of each).

A kernel either tests every pair of a scene (small teams: a loop over all pairs costs less
than building a tree) or takes the pairs a cKDTree finds within a radius. Several
independent scenes (the copies of a vector env) can share one call: robots ``k S ... (k +
1) S - 1`` form scene ``k`` (``S`` the scene size) and pairs never cross scenes. Each scene
gets exactly the pairs, in exactly the order, it would get alone, so that a batched call
computes what the single scenes compute, bit for bit.

===========================  ==================================================================
name                         meaning
===========================  ==================================================================
``BRUTE_FORCE_N``            scenes up to this size test all their pairs (compiled kernels)
``ALL_PAIRS``                the compiled kernels' flag for "all pairs of each robot's scene"
``tree_pairs(points, r)``    unordered pairs ``(P, 2)`` of points within ``r``, a cKDTree's
``scene_pairs(...)``         ``(pairs, lo, hi)`` for a compiled kernel: ``ALL_PAIRS`` with each
                             robot's scene ``[lo, hi)``, or the trees' pairs of every scene
``scene_tree_pairs(...)``    every scene's ``cKDTree.query_pairs`` (the NumPy kernels' pairs)
``check_scene_size(s, n)``   a validated scene size (``None``: one scene of all ``n``)
===========================  ==================================================================

Version history: v0 (initial: from ``safetime``'s private helpers, and scenes).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["BRUTE_FORCE_N", "ALL_PAIRS", "tree_pairs", "scene_pairs", "scene_tree_pairs", "check_scene_size"]

BRUTE_FORCE_N = 64
ALL_PAIRS = np.full((1, 2), -1, dtype=np.intp)
ALL_PAIRS.setflags(write=False)


def tree_pairs(points: np.ndarray, radius: float) -> np.ndarray:
    """Unordered pairs (P, 2) of ``points`` within ``radius`` (exact), as the compiled kernels
    take them: a sliding-midpoint cKDTree without node compaction is cheaper to build."""
    tree = cKDTree(points, balanced_tree=False, compact_nodes=False)
    pairs = tree.query_pairs(radius, output_type="ndarray").astype(np.intp, copy=False)
    return pairs if pairs.shape[0] else np.zeros((0, 2), dtype=np.intp)


def check_scene_size(scene_size: object, n: int) -> int:
    """``scene_size`` validated against a team of ``n`` robots (``None``: one scene of n)."""
    if scene_size is None:
        return n
    if isinstance(scene_size, bool) or not isinstance(scene_size, (int, np.integer)) or scene_size < 1:
        raise ValueError(f"scene_size must be None or a positive integer, got {scene_size!r}")
    if n % int(scene_size):
        raise ValueError(f"scene_size {scene_size} does not divide the {n} robots into whole scenes")
    return int(scene_size)


def scene_pairs(points: np.ndarray, radius: float, scene_size: int,
                brute_force_n: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What a compiled kernel loops over for ``points`` (N, 2) in scenes of ``scene_size``:
    ``(ALL_PAIRS, lo, hi)`` (robot ``i`` meets every ``j`` in ``[lo[i], hi[i])``, its scene)
    for scenes of at most ``brute_force_n`` robots, else ``(pairs, lo, hi)`` with the pairs
    each scene's own tree finds within ``radius``, offset to global indices
    (``brute_force_n=None``: ``BRUTE_FORCE_N``)."""
    n = points.shape[0]
    if brute_force_n is None:
        brute_force_n = BRUTE_FORCE_N
    lo = (np.arange(n, dtype=np.intp) // scene_size) * scene_size
    hi = lo + scene_size
    if scene_size <= brute_force_n:
        return ALL_PAIRS, lo, hi
    found = [tree_pairs(points[k:k + scene_size], radius) + k for k in range(0, n, scene_size)]
    return np.concatenate(found).astype(np.intp, copy=False), lo, hi


def scene_tree_pairs(points: np.ndarray, radius: float, scene_size: int) -> np.ndarray:
    """``cKDTree.query_pairs`` of each scene on its own (the NumPy kernels' order), offset."""
    n = points.shape[0]
    if scene_size == n:
        return cKDTree(points).query_pairs(radius, output_type="ndarray")
    found = [cKDTree(points[k:k + scene_size]).query_pairs(radius, output_type="ndarray") + k
             for k in range(0, n, scene_size)]
    return np.concatenate(found) if found else np.zeros((0, 2), dtype=np.intp)
