"""Plans: a robot's open-loop path as a sequence of unicycle arcs (one concept, the plan as data).

A plan for N robots is a float ``(N, K, 3)`` array; row ``k`` of robot i is ``(v_k,
omega_k, duration_k)``: the command ``(v_k, omega_k)`` run for ``duration_k`` seconds, the
arcs one after another from the robot's pose at the packet's stamp (the exact arc of
:func:`safetime_env.unicycle.chord`). Durations are ``>= 0`` and finite or ``inf``; an arc
after an ``inf`` one is never reached. After the plan's total duration the robot stands
still (``v = omega = 0``). A single command ``(N, 2)`` ``[v, omega]`` is the plan ``(N, 1,
3)`` with duration ``inf`` (:func:`single_arc`).

=========================================  ==================================================
function                                   arguments -> result
=========================================  ==================================================
``as_plans(commands, n=None)``             ``(N, 2)`` or ``(N, K, 3)`` -> checked float
                                           ``(N, K, 3)`` (ValueError naming ``commands``)
``single_arc(commands)``                   ``(N, 2)`` -> ``(N, 1, 3)``, duration ``inf``
``padded(plans, width)``                   ``(..., K, 3)`` -> ``(..., max(K, width), 3)``:
                                           zero-duration arcs appended
``arc_start_times(plans)``                 ``(N, K + 1)``: arc k starts at column k; the
                                           last column is the total duration (maybe inf)
``arc_start_poses(poses, plans)``          ``(N, K + 1, 3)``: the pose at the start of each
                                           arc and (column K) at the end of the plan
``poses_along(poses, plans, t)``           ``t (...)`` seconds since the stamp, ``>= 0`` ->
                                           ``(..., N, 3)``
=========================================  ==================================================

Boundary times are the float cumulative sums of the durations (:func:`arc_start_times`);
the start pose of arc ``k + 1`` is arc k's pose after ``duration_k`` (exact chord form), so
the path is continuous. A start pose that is never reached (at or after an ``inf`` arc) is
NaN. Headings are not wrapped. Example::

    >>> import numpy as np
    >>> from safetime_env.plans import arc_start_poses, as_plans, poses_along
    >>> plan = as_plans([[[0.2, 0.0, 1.0], [0.0, np.pi / 2, 1.0]]])   # 0.2 m straight, quarter turn
    >>> arc_start_poses([[0.0, 0.0, 0.0]], plan)[0, 2].round(3).tolist()
    [0.2, 0.0, 1.571]
    >>> poses_along([[0.0, 0.0, 0.0]], plan, np.array([0.5, 10.0]))[:, 0, 0].round(3).tolist()
    [0.1, 0.2]

Used by the safe-time kernel (:mod:`safetime_env.safetime`: ``commands`` may be plans).

Version history: v0 (initial, issue 15).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ._checks import as_real_array
from .unicycle import chord

__all__ = ["as_plans", "single_arc", "padded", "arc_start_times", "arc_start_poses", "poses_along",
           "poses_along_each"]


def as_plans(commands: object, n: int | None = None, name: str = "commands") -> np.ndarray:
    """``(N, 2)`` commands or ``(N, K, 3)`` plans -> a float ``(N, K, 3)`` array (a copy;
    ``(N, 2)`` input as :func:`single_arc`). ``n``: the number of robots it must have.

    ValueError naming ``name`` (default ``commands``): not an array of real numbers (bool, complex, strings),
    another shape, ``K = 0``, ``v`` or ``omega`` not finite, a duration NaN or negative.
    """
    a = np.array(as_real_array(name, commands))  # (a copy: callers may write into it)
    if a.ndim == 2 and (a.shape[1] == 2 or a.size == 0):
        a = single_arc(a.reshape(-1, 2))
    if a.ndim != 3 or a.shape[2] != 3 or a.shape[1] < 1:
        raise ValueError(f"{name} must have shape (N, 2) [v, omega] or (N, K, 3) [v, omega, duration] "
                         f"with K >= 1, got {a.shape}")
    if n is not None and a.shape[0] != n:
        raise ValueError(f"{name} must have one row per pose: {a.shape[0]} != {n}")
    if not np.all(np.isfinite(a[..., :2])):
        raise ValueError(f"{name}: v and omega must be finite (no NaN or inf)")
    d = a[..., 2]
    if np.any(np.isnan(d)):
        raise ValueError(f"{name}: durations must not be NaN")
    if np.any(d < 0.0):
        raise ValueError(f"{name}: durations must be >= 0 (finite or inf)")
    return a


def single_arc(commands: ArrayLike) -> np.ndarray:
    """``(N, 2)`` commands ``[v, omega]`` -> the plans ``(N, 1, 3)`` that run them forever."""
    c = np.asarray(commands, dtype=float)
    if c.ndim != 2 or c.shape[1] != 2:
        raise ValueError(f"commands must have shape (N, 2), got {c.shape}")
    out = np.empty((c.shape[0], 1, 3))
    out[:, 0, :2] = c
    out[:, 0, 2] = np.inf
    return out


def padded(plans: np.ndarray, width: int) -> np.ndarray:
    """``(..., K, 3)`` plans padded to ``width`` arcs with zero-duration arcs (never active,
    so the same plans); returned as they are when ``K >= width``."""
    if plans.shape[-2] >= width:
        return plans
    out = np.zeros((*plans.shape[:-2], width, 3))
    out[..., :plans.shape[-2], :] = plans
    return out


def arc_start_times(plans: np.ndarray) -> np.ndarray:
    """``(N, K + 1)``: column k the time (s since the stamp) at which arc k starts, column K
    the plan's total duration (``inf`` at and after an ``inf`` arc)."""
    n, k = plans.shape[:2]
    out = np.zeros((n, k + 1))
    np.cumsum(plans[:, :, 2], axis=1, out=out[:, 1:])
    return out


def arc_start_poses(poses: ArrayLike, plans: np.ndarray) -> np.ndarray:
    """``(N, K + 1, 3)``: column 0 is ``poses`` itself, column ``k + 1`` the pose after arc
    k (its start pose after ``duration_k``, exact chord form); NaN from the first ``inf``
    arc on (those poses are never reached)."""
    p = np.asarray(poses, dtype=float)
    n, k = plans.shape[:2]
    v, w, d = plans[:, :, 0], plans[:, :, 1], plans[:, :, 2]
    out = np.empty((n, k + 1, 3))
    out[:, 0] = p
    with np.errstate(invalid="ignore"):
        # the headings first (phi_{k+1} = phi_k + omega_k d_k: a running sum from phi_0),
        # then every chord at once from its start heading, summed up the same way
        out[:, 1:, 2] = w * d
        np.cumsum(out[:, :, 2], axis=1, out=out[:, :, 2])
        out[:, 1:, 0], out[:, 1:, 1], _ = chord(out[:, :k, 2], v, w, d)
        np.cumsum(out[:, :, 0], axis=1, out=out[:, :, 0])
        np.cumsum(out[:, :, 1], axis=1, out=out[:, :, 1])
    out[:, 1:][~np.isfinite(np.cumsum(d, axis=1))] = np.nan
    return out


def poses_along(poses: ArrayLike, plans: np.ndarray, t: ArrayLike) -> np.ndarray:
    """Poses at times ``t`` (seconds since the stamp, any shape, ``>= 0``): ``(..., N, 3)``.
    After the plan's total duration, its final pose."""
    tt = np.asarray(t, dtype=float)
    if not np.all(tt >= 0.0):
        raise ValueError("t must be >= 0 (seconds since the stamp)")
    starts = arc_start_times(plans)
    start_poses = arc_start_poses(poses, plans)
    n, k = plans.shape[:2]
    tb = tt[..., None]                                        # (..., 1)
    # the last arc started by t (zero-duration arcs share a start: the last of them)
    idx = np.maximum(np.sum(starts[:, :k] <= tb[..., None], axis=-1) - 1, 0)   # (..., N)
    rows = np.arange(n)
    s = starts[rows, idx]
    local = np.minimum(tb - s, plans[rows, idx, 2])
    p0 = start_poses[rows, idx]
    dx, dy, dphi = chord(p0[..., 2], plans[rows, idx, 0], plans[rows, idx, 1], local)
    return np.stack((p0[..., 0] + dx, p0[..., 1] + dy, p0[..., 2] + dphi), axis=-1)


def poses_along_each(poses: ArrayLike, plans: np.ndarray, t: ArrayLike) -> np.ndarray:
    """Poses at per-robot times ``t`` (N, T) (seconds since the stamp, ``>= 0``): (N, T, 3);
    robot i's row at its own times ``t[i]`` (the renderer's open-loop paths, each to its own
    safe time). After the plan's total duration, its final pose."""
    tt = np.asarray(t, dtype=float)
    n, k = plans.shape[:2]
    if tt.ndim != 2 or tt.shape[0] != n:
        raise ValueError(f"t must have shape ({n}, T), got {tt.shape}")
    if not np.all(tt >= 0.0):
        raise ValueError("t must be >= 0 (seconds since the stamp)")
    starts = arc_start_times(plans)
    start_poses = arc_start_poses(poses, plans)
    idx = np.maximum(np.sum(starts[:, None, :k] <= tt[..., None], axis=-1) - 1, 0)  # (N, T)
    rows = np.arange(n)[:, None]
    local = np.minimum(tt - starts[rows, idx], plans[rows, idx, 2])
    p0 = start_poses[rows, idx]
    dx, dy, dphi = chord(p0[..., 2], plans[rows, idx, 0], plans[rows, idx, 1], local)
    return np.stack((p0[..., 0] + dx, p0[..., 1] + dy, p0[..., 2] + dphi), axis=-1)
