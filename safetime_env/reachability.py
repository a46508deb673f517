"""Reachable sets of the unicycle and the sets that enclose them (thesis chapter 3).

What it is: the exact boundary of the reachable set R(t) of the unicycle of Eq 8 (the
Reeds-Shepp set of positions, forward and reverse driving), its convex hull, the
simplification K(t) of Proposition 1, the minimum-area ellipse of K(t) (Theorem 1,
**corrected**, E1 in docs/errata.md), their areas and Jaccard distances, a sampler of reachable
positions, and the membership / distance tests that the safe-time kernel uses for the
tighter set ``ellipse ∩ disc`` (E5 in docs/errata.md), with sound inflation by a radius (E3).

Units: everything is normalized (Eq 8, ``|v|, |omega| <= 1``, time ``t``) unless the
function takes ``v_max, w_max``; then horizons ``mu`` are seconds and lengths metres, and
the set at ``mu`` is the normalized set at ``t = w_max * mu`` scaled by ``v_max / w_max``
(Appendix A, E6 in docs/errata.md; :mod:`safetime_env.unicycle`). All sets are in the robot frame
(robot at the origin heading along +x) unless a ``pose`` is given (Eq 9).

=================================  ==========================================================
function                           returns
=================================  ==========================================================
``alpha(t)``                       half-height of K(t) (Eq 14 / Lemma 3)
``ellipse_axes(t)``                corrected Theorem 1 semi-axes ``(a, b)``, normalized
``thesis_ellipse_axes(t)``         Theorem 1 as printed (B = 1/alpha^2): unsound, baseline only
``reachable_ellipse(mu, v, w)``    corrected semi-axes in metres, broadcasts over ``mu``
``thesis_reachable_ellipse``       printed semi-axes in metres (unsound)
``boundary(t, n)``                 (P, 2) closed CCW polygon of the boundary of R(t), Eq 10-12
``convex_hull(t, n)``              (P, 2) CCW polygon of conv(R(t)) (Definition 9)
``k_set(t, n)``                    (P, 2) CCW polygon of K(t) (Proposition 1, Eq 14)
``ellipse_polygon(t, n, thesis)``  (n, 2) CCW polygon of the (corrected or printed) ellipse
``area_conv(t, quadrant)``         area of conv(R(t)), Eq 23 (and its t <= pi/2 analogue)
``area_k(t, quadrant)``            area of K(t), Eq 24
``area_ellipse(t, quadrant)``      area ``pi a b`` of the ellipse
``polygon_area(poly)``             shoelace area of a simple polygon
``jaccard_conv_k(t)``              d_J(conv R(t), K(t)), Eq 20
``jaccard_k_ellipse(t)``           d_J(K(t), ellipse), Eq 39
``jaccard(poly_a, poly_b)``        d_J of two polygons, one of them convex, Eq 13
``intersect_polygons(pa, pb)``     polygon of their intersection (one convex)
``sample_reachable(rng, t, n)``    (n, 2) endpoints of random admissible controls
``ellipse_distance(p, a, b)``      Euclidean distance from points to a centred ellipse (0 inside)
``in_reachable_set(p, mu, ...)``   is ``p`` within ``inflate`` of ellipse ∩ disc (or printed ellipse)
=================================  ==========================================================

Formulas (normalized, first quadrant, mirrored by the symmetry of Definition 8):

* boundary of R(t), Eq 10-12: ``C_c`` (turn ``q``, then straight ``s = t - q``)
  ``p = (sin q + s cos q, 1 - cos q + s sin q)``, ``q in [0, min(t, pi/2)]``;
  ``C_a`` (reverse arc ``u``, forward quarter turn, straight ``d = t - pi/2 - u``)
  ``p = (cos u - (2 + d) sin u, sin u + (2 + d) cos u - 1)``;
  ``C_b`` (reverse arc ``w``, cusp, forward arc ``t - w``)
  ``p = (sin t - 2 sin w, 2 cos w - cos t - 1)``; all clipped to the closed first quadrant.
* ``alpha(t) = 1 - cos t`` (t <= pi/2), ``t - pi/2 + 1`` after (Eq 14);
  ``K(t) = {|p| <= t, |p_y| <= alpha(t)}``.
* corrected Theorem 1 (E1): for ``t <= T_STAR``, ``H = diag(1 / (2 (t^2 - alpha^2)),
  1 / (2 alpha^2))``, i.e. ``a = sqrt(2 (t^2 - alpha^2))``, ``b = sqrt(2) alpha``; for
  ``t > T_STAR`` the disc ``a = b = t``. ``T_STAR = (1 + 1/sqrt 2)(pi - 2)`` is where
  ``alpha = t / sqrt 2`` and both branches equal ``t``.
* areas (Eq 21-24 are printed **per quadrant**; the functions here return the full area,
  4 times that, unless ``quadrant=True``): ``A_conv/4 = (12 pi (t^2 - 1) + t (48 - 6 pi^2)
  + pi^3) / 48`` for ``t >= pi/2`` (Eq 23), ``t^3/6 + t/2 - sin(2t)/4`` for ``t <= pi/2``
  (Eq 22 with the upper limit ``q = t``); ``A_K/4 = (t^2/2)(asin(alpha/t) +
  sin(2 asin(alpha/t))/2)`` (Eq 24); ``A_ellipse = pi a b``.
* Jaccard distance ``d_J(X, Y) = 1 - A(X ∩ Y) / A(X ∪ Y)`` (Eq 13); for nested sets
  ``1 - A(inner) / A(outer)`` (Eq 20, 39).

Erratum E1: eliminating lambda in Lemma 3 gives ``B = (1 - A(t^2 - alpha^2)) / alpha^2``;
at the optimum ``A = 1/(2(t^2 - alpha^2))`` this is ``B = 1/(2 alpha^2)``, not the printed
``1/alpha^2``. With the printed B the lateral semi-axis is ``alpha``: the corners
``(±sqrt(t^2 - alpha^2), ±alpha)`` of K(t) lie outside it, and so do reachable points such
as ``(1, alpha)`` (quarter turn, then straight) or ``(sin t, 1 - cos t)`` (pure turn,
t < pi/2). The printed ellipse is also discontinuous at ``T_STAR``, and Eq 39 (which
assumes K ⊆ ellipse) does not hold for it below ``T_STAR``; above ``T_STAR`` both are the
disc, so the limits of Theorem 2 are unaffected. Eq 10-28 other than Theorem 1 check out
numerically (see ``tests/test_reachability.py``); Eq 22/23 are stated for t > pi/2 only.

Erratum E5: for ``t < T_STAR`` the ellipse reaches beyond the disc of radius ``t`` along
the heading (``a > t``); the disc contains R(t) too, so :func:`in_reachable_set` tests
the intersection. Inflation by ``inflate`` (robot radii, tracking error, E3) uses the
exact point-to-ellipse distance: "within ``inflate`` of the ellipse and within
``inflate`` of the disc", a superset of "within ``inflate`` of ellipse ∩ disc", hence
sound; growing the semi-axes by ``inflate`` would not be. (K(t) = disc ∩ slab
``|p_y| <= alpha`` is inside the ellipse, so it would be tighter still at equal cost.)

Size (about 640 lines, one concept): the corrected ellipse, its proof-carrying helpers and
the printed one it corrects; a third of the module is derivation and proof in docstrings.

Version history: v0 (initial).
"""

from __future__ import annotations

from typing import Literal, overload

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import brentq
from scipy.spatial import ConvexHull

from .unicycle import arc_pose, denormalize_length, normalize_time

__all__ = [
    "T_STAR",
    "alpha",
    "ellipse_axes",
    "thesis_ellipse_axes",
    "reachable_ellipse",
    "thesis_reachable_ellipse",
    "boundary",
    "convex_hull",
    "k_set",
    "ellipse_polygon",
    "polygon_area",
    "area_conv",
    "area_k",
    "area_ellipse",
    "jaccard_conv_k",
    "jaccard_k_ellipse",
    "jaccard",
    "intersect_polygons",
    "sample_reachable",
    "ellipse_distance",
    "in_reachable_set",
]

#: Normalized time after which the minimum-area ellipse of K(t) is the disc of radius t
#: (Theorem 1): the root of t^2 + 4(1 - pi/2) t + 2(1 - pi/2)^2 = 0, i.e. alpha(t) = t / sqrt 2.
T_STAR = (1.0 + 1.0 / np.sqrt(2.0)) * (np.pi - 2.0)

_HALF_PI = 0.5 * np.pi
#: Bisection steps of :func:`ellipse_distance`. The root bracket shrinks by 2^-k; the
#: distance error is below 2 (a/b) |p| 2^-k (a >= b), so 110 steps reach rounding level
#: for every aspect ratio up to 1e13 (thinner ellipses take the segment bound), far
#: beyond ``a/b ~ 1.2 / t`` of the small-t ellipse. Once the bracket is one ulp wide
#: further steps change nothing. Cost: ~0.15 s per 1e5 points on one core.
_ELLIPSE_ITERATIONS = 110


# --------------------------------------------------------------------------- validation
def _times(t: ArrayLike, name: str = "t", allow_inf: bool = True) -> np.ndarray:
    """``t`` as a float array, every entry >= 0 (and finite unless ``allow_inf``)."""
    arr = np.asarray(t, dtype=float)
    bad = np.isnan(arr) | (arr < 0) | (~np.isfinite(arr) & (not allow_inf))
    if np.any(bad):
        raise ValueError(f"{name} must be >= 0{'' if allow_inf else ' and finite'}, got {t!r}")
    return arr


def _positive(value: ArrayLike, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr) & (arr > 0)):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return arr


def _scalar_time(t: ArrayLike, name: str = "t") -> float:
    arr = np.asarray(t, dtype=float)
    if arr.ndim != 0 or not np.isfinite(arr) or arr <= 0:
        raise ValueError(f"{name} must be a finite scalar > 0, got {t!r}")
    return float(arr)


def _count(n: object, name: str, minimum: int) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {n!r}")
    return int(n)


def _polygon(poly: ArrayLike, name: str) -> np.ndarray:
    arr = np.asarray(poly, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 3 or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a finite (P, 2) array with P >= 3, got shape {arr.shape}")
    return arr


# ------------------------------------------------------------------- Theorem 1 and K(t)
def alpha(t: ArrayLike) -> np.ndarray:
    """Half-height of K(t) (Eq 14): ``1 - cos t`` for ``t <= pi/2``, ``t - pi/2 + 1`` after.

    It is the largest ``|p_y|`` over R(t) (Eq 19). Normalized; broadcasts over ``t``.
    """
    t = np.asarray(t, dtype=float)
    return np.where(t <= _HALF_PI, 1.0 - np.cos(np.minimum(t, _HALF_PI)), t - _HALF_PI + 1.0)


def _axes(t: ArrayLike, printed: bool) -> tuple[np.ndarray, np.ndarray]:
    t = _times(t)
    al = alpha(t)
    small = t <= T_STAR
    with np.errstate(invalid="ignore"):  # t = inf: inf - inf in the unused branch
        a_small = np.sqrt(np.maximum(2.0 * (t * t - al * al), 0.0))
    a = np.where(small, a_small, t)
    b = np.where(small, al if printed else np.sqrt(2.0) * al, t)
    return a, b


def ellipse_axes(t: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Semi-axes ``(a, b)`` (along heading, lateral) of the corrected minimum-area ellipse
    of K(t), normalized units; broadcasts over ``t >= 0`` (``inf`` allowed); ``t = 0``
    gives ``(0, 0)``.

    For ``t <= T_STAR``: ``H = diag(1/(2(t^2 - alpha^2)), 1/(2 alpha^2))`` (E1), so
    ``a = sqrt(2 (t^2 - alpha^2))`` and ``b = sqrt(2) alpha``; for ``t > T_STAR`` the disc
    ``a = b = t`` (Eq 38). Both branches equal ``t`` at ``T_STAR``; ``a >= b`` always.
    """
    return _axes(t, printed=False)


def thesis_ellipse_axes(t: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Theorem 1 **exactly as printed** (Eq 36-38, B = 1/alpha^2): lateral semi-axis ``alpha``.

    Unsound (E1 in docs/errata.md): it excludes reachable points such as ``(1, alpha)``. Kept only as
    the baseline of the thesis's method. It is also discontinuous at ``T_STAR``
    (``b`` jumps from ``T_STAR / sqrt 2`` to ``T_STAR``).
    """
    return _axes(t, printed=True)


def _real_axes(mu: ArrayLike, v_max: ArrayLike, w_max: ArrayLike, printed: bool) -> tuple[np.ndarray, np.ndarray]:
    mu = _times(mu, "mu")
    v_max = _positive(v_max, "v_max")
    w_max = _positive(w_max, "w_max")
    a, b = _axes(normalize_time(mu, w_max), printed)
    return denormalize_length(a, v_max, w_max), denormalize_length(b, v_max, w_max)


def reachable_ellipse(mu: ArrayLike, v_max: ArrayLike, w_max: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Semi-axes in metres ``(a, b)`` (along heading, lateral) of the corrected ellipse
    enclosing the reachable set after ``mu`` seconds (E1, E6). Broadcasts over ``mu``
    (and over array ``v_max``/``w_max``); ``mu = 0`` gives ``(0, 0)``; ``mu`` must be >= 0,
    ``v_max``, ``w_max`` finite and > 0."""
    return _real_axes(mu, v_max, w_max, printed=False)


def thesis_reachable_ellipse(mu: ArrayLike, v_max: ArrayLike, w_max: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Real-unit version of :func:`thesis_ellipse_axes` (unsound; baseline only)."""
    return _real_axes(mu, v_max, w_max, printed=True)


# ----------------------------------------------------------------- polygons of the sets
def _quadrant_boundary(t: float, n: int) -> np.ndarray:
    """First-quadrant boundary of R(t) from ``(t, 0)`` to the y axis (Eq 10-12), ordered
    counter-clockwise: C_c, then C_a (t > pi/2), then C_b (t < pi), each clipped at x = 0."""
    pieces = []
    # C_c: p_y grows with q (dp/dq = (t - q)(-sin q, cos q)), ends at the top (., alpha).
    q = np.linspace(0.0, min(t, _HALF_PI), n)
    s = t - q
    pieces.append(np.column_stack((np.sin(q) + s * np.cos(q), 1.0 - np.cos(q) + s * np.sin(q))))
    if t > _HALF_PI:
        # C_a: p_x decreases strictly in u (dp_x/du = -(2 + d) cos u), so one crossing of x = 0.
        def px(u: float) -> float:
            return np.cos(u) - (2.0 + t - _HALF_PI - u) * np.sin(u)

        u_hi = min(t - _HALF_PI, _HALF_PI)
        u_end = brentq(px, 0.0, u_hi, xtol=1e-15) if px(u_hi) < 0.0 else u_hi
        u = np.linspace(0.0, u_end, n)[1:]
        d = t - _HALF_PI - u
        cu, su = np.cos(u), np.sin(u)
        pc = np.column_stack((cu - (2.0 + d) * su, su + (2.0 + d) * cu - 1.0))
        if u_end < u_hi:
            pc[-1, 0] = 0.0  # exactly on the axis, not 1e-17 beside it
        pieces.append(pc)
    if t < np.pi:
        # C_b: w in S_b = [max(0, t - pi/2), t/2); p_x = sin t - 2 sin w is zero at asin(sin t / 2).
        w_start = max(0.0, t - _HALF_PI)
        w_end = float(np.arcsin(0.5 * np.sin(t)))
        if w_end > w_start:
            w = np.linspace(w_start, w_end, n)[1:]
            pb = np.column_stack((np.sin(t) - 2.0 * np.sin(w), 2.0 * np.cos(w) - np.cos(t) - 1.0))
            pb[-1, 0] = 0.0
            pieces.append(pb)
    return np.concatenate(pieces)


def boundary(t: float, n: int = 200) -> np.ndarray:
    """Exact boundary of R(t) (Eq 10-12) as a closed counter-clockwise polygon ``(P, 2)``.

    Normalized units, robot at the origin heading along +x. ``t`` a scalar > 0; ``n``
    points per boundary curve per quadrant (C_c, C_a, C_b as present). The first vertex is
    ``(t, 0)``; the first vertex is not repeated at the end. Vertices lie on the true
    boundary (they are endpoints of the controls C S, C|C S and C|C), so the polygon is
    inscribed: reachable points may lie outside it by the sagitta of a chord, O(1/n^2).
    """
    t = _scalar_time(t)
    n = _count(n, "n", 2)
    quadrant = _quadrant_boundary(t, n)
    top = np.concatenate((quadrant, (quadrant[::-1] * (-1.0, 1.0))[1:]))  # (t,0) -> (-t,0)
    bottom = (top[::-1] * (1.0, -1.0))[1:-1]  # (-t,0) -> (t,0), endpoints already in top
    return np.concatenate((top, bottom))


def convex_hull(t: float, n: int = 200) -> np.ndarray:
    """Polygon ``(P, 2)`` of conv(R(t)) (Definition 9): the convex hull (scipy ConvexHull)
    of :func:`boundary`, counter-clockwise. Normalized units; ``t`` scalar > 0."""
    pts = boundary(t, n)
    hull = ConvexHull(pts)
    return pts[hull.vertices]  # 2-D hull vertices come counter-clockwise


def k_set(t: float, n: int = 200) -> np.ndarray:
    """Polygon ``(2n, 2)`` of K(t) (Proposition 1, Eq 14): the disc of radius ``t`` cut by
    ``|p_y| <= alpha(t)``, counter-clockwise; ``n`` vertices on each of its two arcs
    (the straight top and bottom edges join them). Normalized units; ``t`` scalar > 0."""
    t = _scalar_time(t)
    n = _count(n, "n", 2)
    theta = float(np.arcsin(min(float(alpha(t)) / t, 1.0)))
    ang = np.linspace(-theta, theta, n)
    ang = np.concatenate((ang, np.pi + ang))
    return t * np.column_stack((np.cos(ang), np.sin(ang)))


def ellipse_polygon(t: float, n: int = 400, thesis: bool = False) -> np.ndarray:
    """Polygon ``(n, 2)`` of the corrected (or, with ``thesis=True``, the printed) Theorem 1
    ellipse, counter-clockwise, vertices on the ellipse. Normalized; ``t`` scalar > 0."""
    t = _scalar_time(t)
    n = _count(n, "n", 3)
    a, b = (thesis_ellipse_axes if thesis else ellipse_axes)(t)
    ang = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return np.column_stack((a * np.cos(ang), b * np.sin(ang)))


def polygon_area(poly: ArrayLike) -> float:
    """Area of a simple polygon ``(P, 2)`` (shoelace formula), >= 0 whatever the orientation."""
    p = _polygon(poly, "poly")
    x, y = p[:, 0], p[:, 1]
    return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


# ------------------------------------------------------------------------------- areas
def _x_minus_sin(x: ArrayLike) -> np.ndarray:
    """``x - sin x`` without cancellation for small ``x`` (odd Taylor series up to x^17)."""
    x = np.asarray(x, dtype=float)
    x2 = x * x
    term = x * x2 / 6.0
    series = term.copy()
    for k in range(2, 9):  # terms x^(2k+1)/(2k+1)!, alternating
        term = -term * x2 / ((2 * k) * (2 * k + 1))
        series = series + term
    return np.where(np.abs(x) < 0.5, series, x - np.sin(x))


def area_conv(t: ArrayLike, quadrant: bool = False) -> np.ndarray:
    """Area of conv(R(t)), normalized. Full area by default; ``quadrant=True`` gives the
    first-quadrant area, which is what Eq 21-23 print (full = 4x).

    ``t >= pi/2``: Eq 23, ``(12 pi (t^2 - 1) + t (48 - 6 pi^2) + pi^3) / 48`` per quadrant.
    ``t < pi/2`` (not in the thesis): Eq 22 with the curve C_c ending at ``q = t`` instead
    of ``pi/2``, i.e. ``t^3/6 + (2t - sin 2t)/4``. The two agree at ``pi/2``. Broadcasts.
    """
    t = _times(t)
    big = (12.0 * np.pi * (t * t - 1.0) + t * (48.0 - 6.0 * np.pi**2) + np.pi**3) / 48.0
    small = t**3 / 6.0 + 0.25 * _x_minus_sin(2.0 * np.minimum(t, _HALF_PI))
    area = np.where(t >= _HALF_PI, big, small)
    return area if quadrant else 4.0 * area


def area_k(t: ArrayLike, quadrant: bool = False) -> np.ndarray:
    """Area of K(t) (Eq 24), normalized, any ``t >= 0``. Full area by default;
    ``quadrant=True`` gives the first-quadrant value that Eq 24 prints (full = 4x).
    Per quadrant: ``(t^2/2)(asin(alpha/t) + sin(2 asin(alpha/t))/2)``. Broadcasts."""
    t = _times(t)
    with np.errstate(invalid="ignore", divide="ignore"):
        theta = np.arcsin(np.clip(alpha(t) / t, 0.0, 1.0))
    area = np.where(t > 0, 0.5 * t * t * (theta + 0.5 * np.sin(2.0 * theta)), 0.0)
    return area if quadrant else 4.0 * area


def area_ellipse(t: ArrayLike, quadrant: bool = False, thesis: bool = False) -> np.ndarray:
    """Area ``pi a b`` of the corrected (``thesis=True``: printed) ellipse, normalized.
    Full area by default, ``quadrant=True`` a quarter of it. Broadcasts over ``t``."""
    a, b = (thesis_ellipse_axes if thesis else ellipse_axes)(t)
    area = np.pi * a * b
    return 0.25 * area if quadrant else area


def jaccard_conv_k(t: ArrayLike) -> np.ndarray:
    """Jaccard distance d_J(conv R(t), K(t)) = 1 - A(conv R) / A(K) (Eq 20; conv R ⊆ K by
    Proposition 1). Any ``t > 0``; tends to 0 as t grows (Eq 28). Broadcasts."""
    t = _times(t)
    if np.any(t <= 0):
        raise ValueError(f"t must be > 0, got {t!r}")
    return 1.0 - area_conv(t) / area_k(t)


def jaccard_k_ellipse(t: ArrayLike) -> np.ndarray:
    """Jaccard distance d_J(K(t), corrected ellipse) = 1 - A(K) / A(ellipse) (Eq 39; K is
    inside the corrected ellipse, not inside the printed one). Any ``t > 0``; tends to 0
    as t grows (Eq 40). Broadcasts."""
    t = _times(t)
    if np.any(t <= 0):
        raise ValueError(f"t must be > 0, got {t!r}")
    return 1.0 - area_k(t) / area_ellipse(t)


def _is_convex(poly: np.ndarray) -> bool:
    d = np.roll(poly, -1, axis=0) - poly
    cross = d[:, 0] * np.roll(d[:, 1], -1) - d[:, 1] * np.roll(d[:, 0], -1)
    scale = np.max(np.abs(cross)) if cross.size else 0.0
    tol = 1e-12 * max(scale, np.finfo(float).tiny)
    return bool(np.all(cross >= -tol) or np.all(cross <= tol))


def _clip(subject: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman: ``subject`` (any simple polygon) clipped by the convex,
    counter-clockwise ``clip``; each clip edge is processed vectorized over the subject."""
    out = subject
    for p, q in zip(clip, np.roll(clip, -1, axis=0)):
        if out.shape[0] == 0:
            break
        e = q - p
        side = e[0] * (out[:, 1] - p[1]) - e[1] * (out[:, 0] - p[0])  # >= 0: inside
        nxt = np.roll(out, -1, axis=0)
        side_n = np.roll(side, -1)
        inside, inside_n = side >= 0, side_n >= 0
        crosses = inside != inside_n
        with np.errstate(invalid="ignore", divide="ignore"):
            lam = np.where(crosses, side / (side - side_n), 0.0)
        hit = out + lam[:, None] * (nxt - out)
        # For edge out[i] -> out[i+1]: emit the crossing point (if any), then out[i+1] if inside.
        cand = np.stack((hit, nxt), axis=1).reshape(-1, 2)
        keep = np.stack((crosses, inside_n), axis=1).reshape(-1)
        out = cand[keep]
    return out


def intersect_polygons(poly_a: ArrayLike, poly_b: ArrayLike) -> np.ndarray:
    """Polygon ``(Q, 2)`` of ``X ∩ Y`` for two simple polygons ``(P, 2)``, at least one of
    them convex (Sutherland-Hodgman clip of the other by the convex one, made counter-
    clockwise). ``Q`` may be 0 (disjoint). ValueError if neither polygon is convex."""
    a = _polygon(poly_a, "poly_a")
    b = _polygon(poly_b, "poly_b")
    if _is_convex(b):
        subject, clip = a, b
    elif _is_convex(a):
        subject, clip = b, a
    else:
        raise ValueError("poly_a or poly_b must be convex; neither is")
    x, y = clip[:, 0], clip[:, 1]
    if np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)) < 0:
        clip = clip[::-1]  # counter-clockwise
    return _clip(subject, clip)


def jaccard(poly_a: ArrayLike, poly_b: ArrayLike) -> float:
    """Jaccard distance (Eq 13) ``1 - A(X ∩ Y) / A(X ∪ Y)`` of two simple polygons ``(P, 2)``,
    at least one of them convex (see :func:`intersect_polygons`)."""
    inter = intersect_polygons(poly_a, poly_b)
    area_i = polygon_area(inter) if inter.shape[0] >= 3 else 0.0
    union = polygon_area(poly_a) + polygon_area(poly_b) - area_i
    if union <= 0:
        raise ValueError("poly_a and poly_b both have zero area")
    return float(1.0 - area_i / union)


# ---------------------------------------------------------------------------- sampling
#: Control families of :func:`sample_reachable` (index = kind code).
_KINDS = ("random", "C", "CS", "C|C", "C|CS")


@overload
def sample_reachable(rng: np.random.Generator, t: ArrayLike, n: int, segments: int = ..., families: bool = ...,
                     return_controls: Literal[False] = ...) -> np.ndarray: ...
@overload
def sample_reachable(rng: np.random.Generator, t: ArrayLike, n: int, segments: int = ..., families: bool = ...,
                     *, return_controls: Literal[True]) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...
def sample_reachable(rng: np.random.Generator, t: ArrayLike, n: int, segments: int = 4, families: bool = True,
                     return_controls: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Endpoints of ``n`` random admissible controls run from the origin, heading +x, for
    normalized time ``t`` (scalar or broadcastable to ``(n,)``, >= 0).

    Half of the samples (all of them if ``families=False``) are generic piecewise-constant
    controls with ``segments`` pieces
    of random durations (uniform on the simplex): each piece's ``v`` is ±1 (bang-bang)
    with probability 1/2, otherwise uniform in [-1, 1]; its ``omega`` is ±1 w.p. 1/3, 0
    w.p. 1/6, otherwise uniform in [-1, 1]. The other half are, in equal shares, the
    time-optimal families that make the boundary (Definition 7, Eq 10), full speed for the
    whole of ``t``, random signs (forward/reverse, left/right) and random switch times:
    ``C`` (one arc), ``CS`` (arc, straight: C_c), ``C|C`` (arc, cusp, arc: C_b) and
    ``C|CS`` (arc, cusp, arc of at most pi/2, straight: C_a).

    ``rng`` must be a ``np.random.Generator``. Returns ``(n, 2)`` positions; with
    ``return_controls=True`` also ``commands (n, S, 2)`` ``[v, omega]`` and ``durations
    (n, S)``, ``S = max(segments, 3)``, so that a test can replay them (e.g. in real units).
    """
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    n = _count(n, "n", 0)
    segments = _count(segments, "segments", 1)
    t = np.broadcast_to(_times(t, allow_inf=False), (n,)).astype(float)
    S = max(segments, 3)
    commands = np.zeros((n, S, 2))
    durations = np.zeros((n, S))

    if families:
        kind = np.where(rng.random(n) < 0.5, 0, rng.integers(1, len(_KINDS), n))
    else:
        kind = np.zeros(n, dtype=int)

    # Generic piecewise-constant controls on `segments` pieces.
    split = rng.dirichlet(np.ones(segments), n) * t[:, None]
    bang_v = rng.random((n, segments)) < 0.5
    v = np.where(bang_v, rng.choice((-1.0, 1.0), (n, segments)), rng.uniform(-1, 1, (n, segments)))
    u = rng.random((n, segments))
    w = np.where(u < 1 / 3, rng.choice((-1.0, 1.0), (n, segments)),
                 np.where(u < 0.5, 0.0, rng.uniform(-1, 1, (n, segments))))
    gen = kind == 0
    durations[gen, :segments] = split[gen]
    commands[gen, :segments, 0] = v[gen]
    commands[gen, :segments, 1] = w[gen]

    # Time-optimal families at full speed; sign of the first v, turn direction random.
    sv = rng.choice((-1.0, 1.0), n)
    sw = rng.choice((-1.0, 1.0), n)
    sw2 = rng.choice((-1.0, 1.0), n)
    first = rng.random(n) * t
    rest = t - first
    quarter = np.minimum(rest, _HALF_PI * rng.random(n) ** 0.25)  # favour the full quarter turn
    fam = np.zeros((n, 3, 3))  # (v, omega, duration) for 3 pieces
    c = kind == 1
    fam[c, 0] = np.column_stack((sv, sw, t))[c]
    cs = kind == 2
    fam[cs, 0] = np.column_stack((sv, sw, first))[cs]
    fam[cs, 1] = np.column_stack((sv, np.zeros(n), rest))[cs]
    cc = kind == 3
    fam[cc, 0] = np.column_stack((sv, sw, first))[cc]
    fam[cc, 1] = np.column_stack((-sv, sw2, rest))[cc]
    ccs = kind == 4
    fam[ccs, 0] = np.column_stack((sv, sw, first))[ccs]
    fam[ccs, 1] = np.column_stack((-sv, sw2, quarter))[ccs]
    fam[ccs, 2] = np.column_stack((-sv, np.zeros(n), rest - quarter))[ccs]
    famk = ~gen
    commands[famk, :3] = fam[famk, :, :2]
    durations[famk, :3] = fam[famk, :, 2]

    pose = np.zeros((n, 3))
    for k in range(S):  # loop over the few pieces, vectorized over the samples
        pose = arc_pose(pose, commands[:, k], durations[:, k])
    points = pose[:, :2]
    if return_controls:
        return points, commands, durations
    return points


# ------------------------------------------------------------------ distance, membership
def ellipse_distance(points: ArrayLike, a: ArrayLike, b: ArrayLike, iterations: int = _ELLIPSE_ITERATIONS,
                     ) -> np.ndarray:
    """Euclidean distance from ``points (..., 2)`` to the filled, centred, axis-aligned
    ellipse ``(x/a)^2 + (y/b)^2 <= 1``; 0 inside. ``a``, ``b`` >= 0 broadcast against
    ``points[..., 0]``; either order (a < b is fine); ``b = 0`` (or ``a = 0``) is the
    segment, both 0 the point, an infinite axis a slab/plane.

    Eberly's robust algorithm ("Distance from a point to an ellipse, an ellipsoid, or a
    hyperellipsoid"): in the first quadrant with ``e0 >= e1``, scaled ``z = y / e``, the
    closest point is ``x_i = r_i y_i / (s + r_i)`` (``r = ((e0/e1)^2, 1)``) where ``s``
    is the root of ``(r0 z0 / (s + r0))^2 + (z1 / (s + 1))^2 = 1`` bracketed in
    ``[z1 - 1, hypot(r0 z0, z1) - 1]``; the root is found by a fixed number of vectorized
    bisection steps (``iterations``), so the result is exact to rounding (relative error
    ~1e-15 of ``max(|p|, a)``, see ``_ELLIPSE_ITERATIONS``). Returns ``points.shape[:-1]``
    broadcast with ``a``, ``b``.
    """
    p = np.asarray(points, dtype=float)
    if p.ndim < 1 or p.shape[-1] != 2:
        raise ValueError(f"points must have a trailing axis of 2, got shape {p.shape}")
    if np.any(np.isnan(p)):
        raise ValueError("points must not contain NaN")
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    for name, arr in (("a", a), ("b", b)):
        if np.any(np.isnan(arr) | (arr < 0)):
            raise ValueError(f"{name} must be >= 0, got {arr!r}")
    iterations = _count(iterations, "iterations", 1)

    y0, y1, a, b = np.broadcast_arrays(np.abs(p[..., 0]), np.abs(p[..., 1]), a, b)
    swap = b > a
    e0 = np.where(swap, b, a)  # major semi-axis
    e1 = np.where(swap, a, b)
    u0 = np.where(swap, y1, y0)
    u1 = np.where(swap, y0, y1)

    # Degenerate or extreme cases. An ellipse with e1 <= 1e-13 e0 lies within e1 of the
    # segment [-e0, e0] and contains it, so max(d_segment - e1, 0) is a lower bound
    # (sound for "within inflate") that is off by at most e1 (relative 1e-13); it also
    # keeps the bisection's aspect ratio below the range that `iterations` resolves.
    thin = e1 <= 1e-13 * e0
    d_thin = np.maximum(np.hypot(np.maximum(u0 - e0, 0.0), u1) - e1, 0.0)
    d_point = np.hypot(u0, u1)
    slab = np.isinf(e0) & np.isfinite(e1)
    d_slab = np.maximum(u1 - e1, 0.0)
    regular = ~thin & np.isfinite(e0) & (e1 > 0)

    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        e0r = np.where(regular, e0, 1.0)
        e1r = np.where(regular, e1, 1.0)
        z0, z1 = u0 / e0r, u1 / e1r
        g = z0 * z0 + z1 * z1 - 1.0
        outside = regular & (g > 0)
        r0 = (e0r / e1r) ** 2
        n0 = r0 * z0
        s0 = np.where(outside, z1 - 1.0, 0.0)
        s1 = np.where(outside, np.hypot(n0, z1) - 1.0, 0.0)
        for _ in range(iterations):
            s = 0.5 * (s0 + s1)
            ra, rb = n0 / (s + r0), z1 / (s + 1.0)
            above = ra * ra + rb * rb > 1.0  # root is to the right of s
            s0 = np.where(above, s, s0)
            s1 = np.where(above, s1, s)
        s = 0.5 * (s0 + s1)
        x0 = r0 * u0 / (s + r0)
        x1 = u1 / (s + 1.0)
        d_reg = np.where(outside, np.hypot(x0 - u0, x1 - u1), 0.0)

    d = np.where(regular, d_reg, 0.0)
    d = np.where(thin & np.isfinite(e0), d_thin, d)
    d = np.where((e0 == 0) & (e1 == 0), d_point, d)
    d = np.where(slab, d_slab, d)
    return np.where(np.isinf(e1), 0.0, d)


def in_reachable_set(points: ArrayLike, mu: ArrayLike, v_max: ArrayLike = 1.0, w_max: ArrayLike = 1.0,
                     pose: ArrayLike | None = None, inflate: ArrayLike = 0.0, thesis: bool = False) -> np.ndarray:
    """Whether ``points (..., 2)`` are within ``inflate`` of the set enclosing everything a
    unicycle can reach in ``mu`` (E5 in docs/errata.md, E3).

    The set is the corrected Theorem 1 ellipse intersected with the disc of radius
    ``v_max * mu`` (both contain R, E5); ``thesis=True`` uses the printed ellipse alone
    (unsound; for figures and ablations). ``inflate >= 0`` (robot radii, margins; scalar
    or broadcastable): the test is ``dist(p, ellipse) <= inflate and |p| <= v_max mu +
    inflate`` with the exact :func:`ellipse_distance`: the intersection of the two
    inflated sets contains the inflated intersection, so the answer is never a false
    "no". Defaults ``v_max = w_max = 1`` make ``mu`` the normalized time.

    ``pose`` None: ``points`` are in the robot frame (robot at the origin, heading +x).
    ``pose (..., 3)`` ``[x, y, phi]``: ``points`` are in the world frame and the set is
    rotated by ``phi`` and moved to ``(x, y)`` (Eq 9). ``points``, ``mu``, ``pose``,
    ``inflate`` broadcast (NumPy rules on the leading axes). Returns a bool array.
    """
    p = np.asarray(points, dtype=float)
    if p.ndim < 1 or p.shape[-1] != 2:
        raise ValueError(f"points must have a trailing axis of 2, got shape {p.shape}")
    inflate = np.asarray(inflate, dtype=float)
    if not np.all(np.isfinite(inflate) & (inflate >= 0)):
        raise ValueError(f"inflate must be finite and >= 0, got {inflate!r}")
    if pose is not None:
        pose = np.asarray(pose, dtype=float)
        if pose.ndim < 1 or pose.shape[-1] != 3:
            raise ValueError(f"pose must have a trailing axis of 3, got shape {pose.shape}")
        dx, dy = p[..., 0] - pose[..., 0], p[..., 1] - pose[..., 1]
        c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
        p = np.stack((c * dx + s * dy, c * dy - s * dx), axis=-1)  # R(-phi) (p - z)
    a, b = _real_axes(mu, v_max, w_max, printed=thesis)
    inside = ellipse_distance(p, a, b) <= inflate
    if not thesis:
        radius = np.asarray(v_max, dtype=float) * np.asarray(mu, dtype=float)
        inside = inside & (np.hypot(p[..., 0], p[..., 1]) <= radius + inflate)
    return inside
