"""Input checks shared by the layers of the package: one definition of a valid wall array,
real number, integer and real array, and of their errors (``ValueError`` naming the
argument).

Strict on purpose: ``True``, ``"0.1"`` and ``1j`` are not numbers here, although ``float()``
or NumPy would convert them, because a flag or a string passed as a speed is a caller's
mistake that a silent conversion would turn into a wrong experiment."""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping
from typing import Any, TypeGuard

import numpy as np

#: NumPy dtype kinds of real numbers: signed and unsigned integers, floats (not bool 'b',
#: complex 'c', strings 'U'/'S' or objects 'O').
REAL_KINDS = "iuf"


def as_walls(walls: object) -> np.ndarray:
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


def is_real(value: object) -> TypeGuard[float]:
    """A real scalar: a Python or NumPy int or float, not a bool (finite or not). (For the
    type checker a float: every one of them compares and converts as a float does.)"""
    # float first: the common case, and cheaper than the numbers.Real ABC check
    return type(value) is float or (isinstance(value, (numbers.Real, np.integer, np.floating))
                                    and not isinstance(value, (bool, np.bool_)))


def _describe(value: object) -> str:
    return f"{value!r} ({type(value).__name__})"


def as_real(name: str, value: object, *, low: float | None = None, low_open: bool = False,
            allow_inf: bool = False) -> float:
    """A real scalar (int, float, NumPy integer or float, or a 0-d array of one) -> float.

    Refused with a ValueError naming ``name``: bool, str, complex and other types; NaN;
    infinity unless ``allow_inf``; values below ``low`` (or equal to it with ``low_open``).
    """
    if type(value) is float:  # the common case first: these checks sit on hot paths
        x = value
    elif isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be a real number, got the bool {value!r}")
    elif isinstance(value, numbers.Real):
        x = float(value)
    elif isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in REAL_KINDS:
        x = float(value)
    else:
        raise ValueError(f"{name} must be a real number, got {_describe(value)}")
    if math.isnan(x) or (math.isinf(x) and not allow_inf):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if low is not None and (x < low or (low_open and x == low)):
        raise ValueError(f"{name} must be {'>' if low_open else '>='} {low:g}, got {value!r}")
    return x


def as_int(name: str, value: object, low: int) -> int:
    """An integer (Python or NumPy, not bool) ``>= low`` -> int; else a ValueError naming
    ``name`` (``3.0``, ``inf`` and ``"3"`` are refused: a count is never a float or a string)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Integral, np.integer)):
        raise ValueError(f"{name} must be an integer >= {low}, got {_describe(value)}")
    if value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


def as_real_array(name: str, value: object) -> np.ndarray:
    """A float64 array from an array-like of real numbers; a ValueError naming ``name`` for
    bool, complex, string or object data (NumPy would convert the first three silently).
    Shapes and finiteness are the caller's to check."""
    if type(value) is np.ndarray and value.dtype == np.float64:
        return value
    try:
        a = np.asarray(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of real numbers") from None
    if a.dtype.kind not in REAL_KINDS:
        raise ValueError(f"{name} must be an array of real numbers, got dtype {a.dtype}")
    return a.astype(np.float64, copy=False)


def fields_from_dict(cls: type, data: Mapping[str, Any]) -> Any:
    """``cls(**data)`` for a dataclass ``cls``; keys that are not its fields are a ValueError
    naming them (the ``from_dict`` of the parameter dataclasses)."""
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(f"unknown {cls.__name__} keys {unknown}; known: {sorted(names)}")
    return cls(**data)
