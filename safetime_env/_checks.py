"""Input checks shared by the layers that take wall segments (the safe-time kernel, the
barrier filter, the world): one definition of a valid wall array and of its errors."""

from __future__ import annotations

import numpy as np


def as_walls(walls) -> np.ndarray:
    """``None`` or an ``(M, 2, 2)`` array of finite segment end points -> a float
    ``(M, 2, 2)`` array (``None`` and empty inputs give ``(0, 2, 2)``); else ValueError
    naming ``walls``."""
    if walls is None:
        return np.zeros((0, 2, 2))
    try:
        w = np.asarray(walls, dtype=float)
    except (TypeError, ValueError):
        raise ValueError("walls must be None or an (M, 2, 2) array of numbers") from None
    if w.size == 0:
        w = w.reshape(0, 2, 2)
    if w.ndim != 3 or w.shape[1:] != (2, 2):
        raise ValueError(f"walls must be None or have shape (M, 2, 2), got {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ValueError("walls must be finite (no NaN or inf)")
    return w
