"""Unicycle kinematics: unit normalization (thesis Appendix A) and the exact open-loop arc.

The unicycle of Eq 3::

    x' = v cos(phi),   y' = v sin(phi),   phi' = omega,   |v| <= v_max, |omega| <= w_max

Appendix A maps it onto the normalized dynamics of Eq 8 (|v|, |omega| <= 1) with::

    x_n = x * w_max / v_max,   t_n = w_max * t,   phi_n = phi

so a real-unit set at horizon ``mu`` seconds is the normalized set at ``t = w_max * mu``
scaled by ``v_max / w_max`` (E6 in docs/errata.md). Commands map as ``v_n = v / v_max``,
``omega_n = omega / w_max``.

Under a constant command ``(v, omega)`` the robot runs the arc of Eq 41/52. We write it in
chord form, which is the same function but has no 0/0 at ``omega = 0`` and keeps full
relative precision for ``|omega| ~ 1e-9`` (the printed ``v / omega (sin(omega mu + phi) -
sin phi)`` loses ~``1e-16 / |omega mu|`` of relative precision to cancellation)::

    Z_f(mu) = z + v * mu * sinc(omega * mu / 2) * (cos(phi + omega mu / 2), sin(phi + omega mu / 2))

with ``sinc(x) = sin(x) / x`` (``np.sinc`` is the normalized ``sin(pi x) / (pi x)``). The
``omega = 0`` case of Eq 41/52 as printed, ``z + v (cos phi, sin phi)``, lacks the factor
``mu``; the chord form gives the correct ``z + v mu (cos phi, sin phi)``. The same chord,
divided by the duration, is the constant world-frame velocity that takes a body from one
point of the arc to another in a straight line (E9 in docs/errata.md): the physics engine is driven
with it, so the simulated body lands on the exact arc at every sub-step.

======================================  ===================================================
function                                arguments -> result
======================================  ===================================================
``normalize_length(l, v_max, w_max)``   metres -> normalized length
``denormalize_length(l, v_max, w_max)`` normalized length -> metres
``normalize_time(mu, w_max)``           seconds -> normalized time
``denormalize_time(t, w_max)``          normalized time -> seconds
``sinc(x)``                             ``sin(x) / x``, 1 at 0
``chord(phi, v, omega, mu)``            ``(dx, dy, dphi)`` of the arc after ``mu``
``arc_pose(pose, command, mu)``         pose ``[..., 3]`` after ``mu`` seconds
``arc_positions(poses, commands, mu)``  ``(N, 3), (N, 2), (K,)`` -> ``(N, K, 2)``
``chord_velocity(phi, v, omega, dt)``   ``(vx, vy)`` that lands on the arc after ``dt``
======================================  ===================================================

``v_max``, ``w_max`` must be finite and > 0 (ValueError naming them). Signs of ``v`` and
``omega`` are free (reverse driving, right turns) and horizons may be negative (the arc
run backwards). All functions are pure and broadcast with NumPy rules: a pose has a
trailing axis of 3 ``[x, y, phi]``, a command a trailing axis of 2 ``[v, omega]``, and
``mu`` broadcasts against the leading axes. Headings are not wrapped.

Version history: v0 (initial).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "normalize_length",
    "denormalize_length",
    "normalize_time",
    "denormalize_time",
    "sinc",
    "chord",
    "arc_pose",
    "arc_positions",
    "chord_velocity",
]

_EPS = np.finfo(float).eps  # np.sinc's stand-in for 0 (its sin(eps) / eps is exactly 1)


def _limit(value: ArrayLike, name: str) -> np.ndarray:
    """A speed limit: finite and > 0 (scalar or array), else ValueError naming it."""
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr) & (arr > 0)):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return arr


def _trailing(arr: ArrayLike, size: int, name: str) -> np.ndarray:
    arr = np.asarray(arr, dtype=float)
    if arr.ndim < 1 or arr.shape[-1] != size:
        raise ValueError(f"{name} must have a trailing axis of {size}, got shape {arr.shape}")
    return arr


def normalize_length(length: ArrayLike, v_max: ArrayLike, w_max: ArrayLike) -> np.ndarray:
    """Real metres -> normalized length (Appendix A: ``x_n = x * w_max / v_max``)."""
    return np.asarray(length, dtype=float) * (_limit(w_max, "w_max") / _limit(v_max, "v_max"))


def denormalize_length(length: ArrayLike, v_max: ArrayLike, w_max: ArrayLike) -> np.ndarray:
    """Normalized length -> metres (inverse of :func:`normalize_length`)."""
    return np.asarray(length, dtype=float) * (_limit(v_max, "v_max") / _limit(w_max, "w_max"))


def normalize_time(mu: ArrayLike, w_max: ArrayLike) -> np.ndarray:
    """Real seconds -> normalized time (Appendix A: ``t_n = w_max * t``)."""
    return np.asarray(mu, dtype=float) * _limit(w_max, "w_max")


def denormalize_time(t: ArrayLike, w_max: ArrayLike) -> np.ndarray:
    """Normalized time -> real seconds (inverse of :func:`normalize_time`)."""
    return np.asarray(t, dtype=float) / _limit(w_max, "w_max")


def sinc(x: ArrayLike) -> np.ndarray:
    """Unnormalized ``sin(x) / x`` with ``sinc(0) = 1``, accurate for tiny ``x``."""
    # Exactly np.sinc(x / pi) (NumPy's own steps, so bit for bit the same values) without
    # its per-call np.finfo look-up, which dominates for the small arrays of one env step.
    y = np.pi * (np.asarray(x, dtype=float) / np.pi)
    y = np.where(y != 0, y, _EPS)
    return np.sin(y) / y


def chord(phi: float | np.ndarray, v: float | np.ndarray, omega: float | np.ndarray,
          mu: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, float | np.ndarray]:
    """Displacement ``Z_f(mu) - z`` and heading change of the arc of Eq 41, in chord form.

    Returns ``(dx, dy, dphi)`` broadcast over the inputs.
    """
    half = 0.5 * omega * mu
    length = v * mu * sinc(half)
    mid = phi + half
    return length * np.cos(mid), length * np.sin(mid), omega * mu


def arc_pose(pose: ArrayLike, command: ArrayLike, mu: ArrayLike) -> np.ndarray:
    """Pose after running ``command`` open-loop for ``mu`` seconds from ``pose`` (Eq 41/52).

    ``pose[..., 3]``, ``command[..., 2]``, ``mu`` broadcastable to ``pose[..., 0]``.
    Returns ``[..., 3]``; the heading is not wrapped.
    """
    pose = _trailing(pose, 3, "pose")
    command = _trailing(command, 2, "command")
    x, y, phi = pose[..., 0], pose[..., 1], pose[..., 2]
    dx, dy, dphi = chord(phi, command[..., 0], command[..., 1], np.asarray(mu, dtype=float))
    return np.stack(np.broadcast_arrays(x + dx, y + dy, phi + dphi), axis=-1)


def arc_positions(pose: ArrayLike, command: ArrayLike, mu: ArrayLike) -> np.ndarray:
    """Positions ``Z_f(mu)`` for many horizons: ``pose (N, 3)``, ``command (N, 2)``,
    ``mu (K,)`` -> ``(N, K, 2)``."""
    pose = _trailing(pose, 3, "pose")
    command = _trailing(command, 2, "command")
    mu = np.asarray(mu, dtype=float)
    if pose.ndim != 2 or command.ndim != 2 or command.shape[0] != pose.shape[0]:
        raise ValueError(f"pose must be (N, 3) and command (N, 2), got {pose.shape}, {command.shape}")
    if mu.ndim != 1:
        raise ValueError(f"mu must be (K,), got shape {mu.shape}")
    pose, command, mu = pose[:, None, :], command[:, None, :], mu[None, :]
    dx, dy, _ = chord(pose[..., 2], command[..., 0], command[..., 1], mu)
    return np.stack((pose[..., 0] + dx, pose[..., 1] + dy), axis=-1)


def chord_velocity(phi: float | np.ndarray, v: float | np.ndarray, omega: float | np.ndarray,
                   dt: float | np.ndarray, out: tuple[np.ndarray, np.ndarray] | None = None,
                   ) -> tuple[np.ndarray, np.ndarray]:
    """World-frame velocity ``(vx, vy)`` that moves a body along the chord of one arc step.

    Integrating this constant velocity for ``dt`` seconds (together with ``omega`` for the
    heading) lands exactly on ``Z_f(dt)`` (E9 in docs/errata.md), for any sign of ``v`` and ``omega``.
    ``dt = 0`` gives the instantaneous velocity ``v (cos phi, sin phi)``; ``dt`` must be
    finite and >= 0. ``out``, optional, is a pair of arrays of the broadcast shape that
    receive ``vx`` and ``vy`` (returned), saving a copy when they are written somewhere.
    """
    if isinstance(dt, float):  # the hot path (the World's sub-step): skip array checks
        if not (math.isfinite(dt) and dt >= 0):
            raise ValueError(f"dt must be finite and >= 0, got {dt!r}")
    elif not np.all(np.isfinite(dt) & (np.asarray(dt) >= 0)):
        raise ValueError(f"dt must be finite and >= 0, got {dt!r}")
    half = 0.5 * omega * dt
    speed = v * sinc(half)
    mid = phi + half
    if out is None:
        return speed * np.cos(mid), speed * np.sin(mid)
    vx, vy = out
    return np.multiply(speed, np.cos(mid), out=vx), np.multiply(speed, np.sin(mid), out=vy)
