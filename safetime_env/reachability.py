"""Reachable sets of the unicycle and their minimum-area ellipses (thesis chapter 3).

Everything is in normalized units (Eq 8, |v|, |omega| <= 1) unless a function takes
``v_max, w_max``; see :mod:`safetime_env.unicycle` for the map (Appendix A, DESIGN E6).

=====================  ===============================================================
``alpha(t)``           half-height of K(t) (Eq 14 / Lemma 3)
``ellipse_axes(t)``    semi-axes of the minimum-area ellipse of K(t), Theorem 1
                       **corrected** (DESIGN E1): ``(sqrt(2(t^2 - alpha^2)), sqrt(2) alpha)``
                       for t <= T_STAR, the disc ``(t, t)`` after
``thesis_ellipse_axes``Theorem 1 exactly as printed (B = 1/alpha^2): unsound, for ablations
``reachable_ellipse``  semi-axes in metres for horizons ``mu`` in seconds
=====================  ===============================================================

Erratum E1: eliminating lambda in Lemma 3 gives ``B = (1 - A(t^2 - alpha^2)) / alpha^2``;
at the optimum ``A = 1/(2(t^2 - alpha^2))`` this is ``B = 1/(2 alpha^2)``, not the printed
``1/alpha^2``. With the printed B the lateral semi-axis is ``alpha`` and the reachable
point ``(1, alpha)`` (quarter turn, then straight) lies outside the ellipse.

Version history: v0 (initial).
"""

from __future__ import annotations

import numpy as np

from .unicycle import denormalize_length, normalize_time

__all__ = [
    "T_STAR",
    "alpha",
    "ellipse_axes",
    "thesis_ellipse_axes",
    "reachable_ellipse",
    "thesis_reachable_ellipse",
]

#: Normalized time after which the minimum-area ellipse of K(t) is the disc of radius t
#: (Theorem 1): the root of t^2 + 4(1 - pi/2) t + 2(1 - pi/2)^2 = 0, i.e. alpha(t) = t / sqrt 2.
T_STAR = (1.0 + 1.0 / np.sqrt(2.0)) * (np.pi - 2.0)


def alpha(t):
    """Half-height of K(t) (Eq 14): ``1 - cos t`` for ``t <= pi/2``, ``t - pi/2 + 1`` after."""
    t = np.asarray(t, dtype=float)
    return np.where(t <= 0.5 * np.pi, 1.0 - np.cos(np.minimum(t, 0.5 * np.pi)), t - 0.5 * np.pi + 1.0)


def ellipse_axes(t):
    """Semi-axes ``(a, b)`` (along heading, lateral) of the corrected minimum-area ellipse
    of K(t), normalized units; broadcasts over ``t >= 0``; ``t = 0`` gives ``(0, 0)``.

    For ``t <= T_STAR``: ``H = diag(1/(2(t^2 - alpha^2)), 1/(2 alpha^2))`` (E1), so
    ``a = sqrt(2 (t^2 - alpha^2))`` and ``b = sqrt(2) alpha``; for ``t > T_STAR`` the disc.
    Both branches equal ``t`` at ``T_STAR``.
    """
    t = np.asarray(t, dtype=float)
    al = alpha(t)
    small = t <= T_STAR
    a = np.where(small, np.sqrt(np.maximum(2.0 * (t * t - al * al), 0.0)), t)
    b = np.where(small, np.sqrt(2.0) * al, t)
    return a, b


def thesis_ellipse_axes(t):
    """Theorem 1 **exactly as printed** (B = 1/alpha^2): lateral semi-axis ``alpha``.

    Unsound (DESIGN E1): it excludes reachable points such as ``(1, alpha)``. Kept only as
    the baseline of the thesis's method. It is also discontinuous at ``T_STAR``.
    """
    t = np.asarray(t, dtype=float)
    al = alpha(t)
    small = t <= T_STAR
    a = np.where(small, np.sqrt(np.maximum(2.0 * (t * t - al * al), 0.0)), t)
    b = np.where(small, al, t)
    return a, b


def reachable_ellipse(mu, v_max: float, w_max: float):
    """Semi-axes in metres ``(a, b)`` (along heading, lateral) of the corrected ellipse
    enclosing the reachable set after ``mu`` seconds (E1, E6). Broadcasts over ``mu``;
    ``mu = 0`` gives ``(0, 0)``."""
    a, b = ellipse_axes(normalize_time(mu, w_max))
    return denormalize_length(a, v_max, w_max), denormalize_length(b, v_max, w_max)


def thesis_reachable_ellipse(mu, v_max: float, w_max: float):
    """Real-unit version of :func:`thesis_ellipse_axes` (unsound; baseline only)."""
    a, b = thesis_ellipse_axes(normalize_time(mu, w_max))
    return denormalize_length(a, v_max, w_max), denormalize_length(b, v_max, w_max)
