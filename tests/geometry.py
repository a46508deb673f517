"""Shared test geometry: an independent point-to-segment distance (the reference the
barrier-filter, patrol and safe-time tests measure clearances with)."""

from __future__ import annotations

import numpy as np


def segment_distance(points, walls):
    """points (..., 2), walls (M, 2, 2) -> (..., M) distances to each segment."""
    a = walls[:, 0]
    ab = walls[:, 1] - a
    rel = points[..., None, :] - a
    t = np.clip(np.sum(rel * ab, -1) / np.sum(ab * ab, -1), 0.0, 1.0)
    d = rel - t[..., None] * ab
    return np.hypot(d[..., 0], d[..., 1])
