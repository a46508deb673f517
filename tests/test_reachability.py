"""Tests of safetime_env.reachability: the exact reachable set (Eq 10-12), conv(R), K(t)
(Prop. 1), Theorem 1 corrected (E1 in docs/errata.md) and as printed, areas (Eq 21-24), Jaccard
distances (Eq 13, 20, 39), the sampler, the point-to-ellipse distance and the membership
test for ellipse ∩ disc (E5) with inflation (E3), plus the figure script."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.path import Path as MplPath
from scipy.integrate import quad
from scipy.spatial import ConvexHull, cKDTree

from safetime_env import reachability as rs
from safetime_env.reachability import T_STAR, alpha
from safetime_env.unicycle import arc_pose

from scripts import script

HALF_PI = 0.5 * np.pi
# Normalized horizons: tiny, below/at/above pi/2, around T_STAR, around the t ~ 2.034 where
# C_a starts to cross the y axis, pi (C_b vanishes), and large.
TIMES = [1e-3, 0.05, 0.3, 0.8, 1.2, HALF_PI - 1e-9, HALF_PI, HALF_PI + 1e-9, 1.7, 1.9,
         T_STAR - 1e-9, T_STAR, T_STAR + 1e-9, 2.03, 2.04, 2.5, np.pi - 1e-9, np.pi, 3.3, 5.0,
         12.0, 25.0, 60.0]
SMALL_TIMES = [0.05, 0.3, 0.8, 1.2, HALF_PI, 1.7, 1.9, T_STAR - 1e-6]


def _tol(t):
    """Rounding-level tolerance for positions at horizon t (normalized)."""
    return 1e-12 * max(t, 1.0)


def _dist_to_polyline(points, poly, chunk=2048):
    """Distance from points (M, 2) to the edges of the closed polygon (P, 2)."""
    a = poly
    d = np.roll(poly, -1, axis=0) - a
    dd = np.maximum((d * d).sum(1), 1e-300)
    out = np.empty(len(points))
    for i in range(0, len(points), chunk):
        r = points[i:i + chunk, None, :] - a[None]
        lam = np.clip((r * d).sum(-1) / dd, 0.0, 1.0)
        out[i:i + chunk] = np.min(np.linalg.norm(r - lam[..., None] * d, axis=-1), axis=1)
    return out


def _sagitta(t, n):
    """Bound on how far the true boundary of R(t) bulges past the chords of boundary(t, n):
    every curve of Eq 10 has speed x curvature <= 1 per unit parameter and parameter steps
    <= (pi/2) / (n - 1), so a chord misses by at most  max(t, 3) * step^2 / 8."""
    step = HALF_PI / (n - 1)
    return max(t, 3.0) * step**2 / 8 + 1e-12


# ----------------------------------------------------------------- corrected Theorem 1
@pytest.mark.parametrize("t", TIMES)
def test_corrected_set_contains_every_sampled_position_normalized(t):
    rng = np.random.default_rng(int(1e6 * t) % 2**32)
    pts = rs.sample_reachable(rng, t, 3000)
    a, b = rs.ellipse_axes(t)
    assert np.all(rs.ellipse_distance(pts, a, b) <= _tol(t))  # the ellipse alone
    assert np.all(np.hypot(*pts.T) <= t + _tol(t))  # the disc alone
    assert np.all(rs.in_reachable_set(pts, t, inflate=_tol(t)))  # ellipse ∩ disc (E5)


@pytest.mark.parametrize("t", TIMES)
def test_corrected_set_contains_the_exact_boundary(t):
    poly = rs.boundary(t, 300)
    assert np.all(rs.in_reachable_set(poly, t, inflate=_tol(t)))
    # The corners (±sqrt(t^2 - alpha^2), ±alpha) of K(t) touch the ellipse (contact points,
    # Lemma 2) for t <= T_STAR: the ellipse is tight there.
    al = float(alpha(t))
    if t <= T_STAR:
        corner = np.array([np.sqrt(t * t - al * al), al])
        a, b = rs.ellipse_axes(t)
        assert (corner[0] / a) ** 2 + (corner[1] / b) ** 2 == pytest.approx(1.0, abs=1e-9)


def _real_unit_replay(rng, mu, v_max, w_max, n):
    """Sample normalized controls, replay them in real units through unicycle.arc_pose."""
    t = w_max * mu
    _, cmds, durs = rs.sample_reachable(rng, t, n, return_controls=True)
    pose = np.zeros((n, 3))
    for k in range(cmds.shape[1]):
        pose = arc_pose(pose, cmds[:, k] * [v_max, w_max], durs[:, k] / w_max)
    return pose[:, :2]


def test_corrected_set_contains_samples_in_real_units_robot_and_world_frame():
    rng = np.random.default_rng(11)
    limits = [(0.254, 2 * np.pi), (0.3, 2 * np.pi), (1.5, 0.5), (0.05, 4.0), (2.0, 2.0)]
    for v_max, w_max in limits:
        for mu in [0.0, 1e-3, 0.05, 0.2, 0.31, 0.5, 1.0, 3.0]:
            pts = _real_unit_replay(rng, mu, v_max, w_max, 600)
            tol = 1e-12 * max(v_max * mu, v_max / w_max)
            a, b = rs.reachable_ellipse(mu, v_max, w_max)
            assert np.all(rs.ellipse_distance(pts, a, b) <= tol), (v_max, w_max, mu)
            assert np.all(rs.in_reachable_set(pts, mu, v_max, w_max, inflate=tol)), (v_max, w_max, mu)
            # world frame (Eq 9): the robot at a random pose; the same motion, rotated and moved
            pose = np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-4, 4)])
            c, s = np.cos(pose[2]), np.sin(pose[2])
            world = pts @ np.array([[c, s], [-s, c]]) + pose[:2]
            assert np.all(rs.in_reachable_set(world, mu, v_max, w_max, pose=pose, inflate=10 * tol))


# -------------------------------------------------------- Theorem 1 as printed (E1)
@pytest.mark.parametrize("t", SMALL_TIMES)
def test_printed_theorem1_misses_reachable_positions(t):
    """Erratum E1. Lemma 3 gives B = (1 - A (t^2 - alpha^2)) / alpha^2; at the optimum
    A = 1 / (2 (t^2 - alpha^2)) that is B = 1 / (2 alpha^2), not the printed 1 / alpha^2.
    With the printed B the lateral semi-axis is alpha, so the corners of K(t) are outside
    (A x^2 + B y^2 = 3/2 there) and so is the reachable point (x, alpha(t)) at the top of
    R(t): for t >= pi/2 the quarter turn then straight, (1, alpha), for t < pi/2 the pure
    turn, (sin t, 1 - cos t). For 0 < t < T_STAR a positive fraction of sampled reachable
    positions (here ~25% of the default mixture, ~1.3-2.6% of generic random controls) and
    7.5-11% of the area of R(t) lie outside the printed ellipse."""
    al = float(alpha(t))
    if t >= HALF_PI:
        p = arc_pose(arc_pose([0.0, 0.0, 0.0], [1.0, 1.0], HALF_PI), [1.0, 0.0], t - HALF_PI)[:2]
        np.testing.assert_allclose(p, [1.0, al], atol=1e-14)
    else:
        p = arc_pose([0.0, 0.0, 0.0], [1.0, 1.0], t)[:2]
        np.testing.assert_allclose(p, [np.sin(t), al], atol=1e-15)
    a_p, b_p = rs.thesis_ellipse_axes(t)
    assert (p[0] / a_p) ** 2 + (p[1] / b_p) ** 2 > 1.0 + 0.1  # clearly outside the printed one
    assert not rs.in_reachable_set(p, t, thesis=True)
    assert rs.in_reachable_set(p, t)  # inside the corrected set
    a_c, b_c = rs.ellipse_axes(t)
    corner = np.array([np.sqrt(t * t - al * al), al])
    assert (corner[0] / a_p) ** 2 + (corner[1] / b_p) ** 2 == pytest.approx(1.5)
    assert rs.ellipse_distance(corner, a_p, b_p) > 0
    assert rs.ellipse_distance(corner, a_c, b_c) == 0.0

    rng = np.random.default_rng(5)
    frac_mix = np.mean(~rs.in_reachable_set(rs.sample_reachable(rng, t, 4000), t, thesis=True))
    frac_gen = np.mean(~rs.in_reachable_set(rs.sample_reachable(rng, t, 4000, families=False),
                                            t, thesis=True))
    assert 0.15 < frac_mix < 0.4
    assert 0.005 < frac_gen < 0.05
    region = rs.boundary(t, 400)
    inside = rs.intersect_polygons(region, rs.ellipse_polygon(t, 2000, thesis=True))
    area_out = 1.0 - rs.polygon_area(inside) / rs.polygon_area(region)
    assert 0.05 < area_out < 0.12


def test_printed_and_corrected_agree_after_t_star():
    t = np.array([T_STAR + 1e-9, 2.5, 7.0, 100.0])
    rng = np.random.default_rng(3)
    for ti in t:
        pts = rs.sample_reachable(rng, ti, 1000)
        assert np.all(rs.in_reachable_set(pts, ti, thesis=True, inflate=_tol(ti)))
    np.testing.assert_array_equal(np.stack(rs.thesis_ellipse_axes(t)), np.stack(rs.ellipse_axes(t)))


def test_corrected_ellipse_is_continuous_at_t_star_and_printed_is_not():
    for h in [1e-4, 1e-7, 1e-10]:
        for side in (-h, h):
            a, b = rs.ellipse_axes(T_STAR + side)
            assert abs(a - T_STAR) < 20 * h and abs(b - T_STAR) < 20 * h
    a, b = rs.ellipse_axes(T_STAR)
    assert a == pytest.approx(T_STAR, rel=1e-12) and b == pytest.approx(T_STAR, rel=1e-12)
    assert float(alpha(T_STAR)) == pytest.approx(T_STAR / np.sqrt(2), rel=1e-14)
    # the printed lateral axis jumps from alpha(T*) = T*/sqrt 2 to T*
    _, b_below = rs.thesis_ellipse_axes(T_STAR - 1e-9)
    _, b_above = rs.thesis_ellipse_axes(T_STAR + 1e-9)
    assert b_below == pytest.approx(T_STAR / np.sqrt(2), rel=1e-8)
    assert b_above - b_below > 0.25 * T_STAR
    # T_STAR is the root of t^2 + 4 (1 - pi/2) t + 2 (1 - pi/2)^2 (Theorem 1 proof)
    assert T_STAR**2 + 4 * (1 - HALF_PI) * T_STAR + 2 * (1 - HALF_PI) ** 2 == pytest.approx(0, abs=1e-14)


def test_corrected_ellipse_is_the_minimum_area_one_through_the_corners():
    """Among axis-aligned centred ellipses through the corners of K(t) (Lemma 3's
    constraint A (t^2 - alpha^2) + B alpha^2 = 1, B >= A), the corrected one has the
    largest A * B, i.e. the least area; the printed one violates the constraint."""
    for t in [0.2, 1.0, HALF_PI, 1.8, T_STAR - 1e-3]:
        al = float(alpha(t))
        a, b = rs.ellipse_axes(t)
        A, B = 1 / a**2, 1 / b**2
        assert A * (t * t - al * al) + B * al * al == pytest.approx(1.0, rel=1e-12)
        grid = np.linspace(1e-6, 1 / (t * t - al * al) - 1e-6, 20001)
        Bg = (1 - grid * (t * t - al * al)) / al**2
        ok = Bg >= grid
        assert np.all(grid[ok] * Bg[ok] <= A * B * (1 + 1e-9))
        ap, bp = rs.thesis_ellipse_axes(t)
        assert (t * t - al * al) / ap**2 + al * al / bp**2 == pytest.approx(1.5)


# ---------------------------------------------------------------- the exact boundary
@pytest.mark.parametrize("t", [0.05, 0.7, 1.5, HALF_PI, 1.8, 2.0, 2.034, 2.2, 3.0, np.pi, 4.0, 12.0])
def test_boundary_encloses_samples_and_is_tight(t):
    n = 400
    poly = rs.boundary(t, n)
    assert np.allclose(poly[0], [t, 0.0])
    assert rs.polygon_area(poly) > 0
    x, y = poly[:, 0], poly[:, 1]
    assert np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)) > 0  # counter-clockwise
    # symmetric about both axes (Definition 8): the reflected vertex sets coincide
    tree = cKDTree(poly)
    for mirror in ([-1, 1], [1, -1]):
        assert tree.query(poly * mirror)[0].max() < 1e-12 * max(t, 1)
    rng = np.random.default_rng(int(100 * t))
    pts = rs.sample_reachable(rng, t, 6000)
    inside = MplPath(np.vstack((poly, poly[:1]))).contains_points(pts)
    if not inside.all():
        assert _dist_to_polyline(pts[~inside], poly).max() <= _sagitta(t, n)
    # tight: samples come near every vertex, also in the non-convex dents at the y axis,
    # and the hull of the samples covers almost all of the hull of the polygon
    if t <= 4.0:
        assert cKDTree(pts).query(poly)[0].max() < 0.1 * t
    assert ConvexHull(pts).volume > 0.9 * rs.polygon_area(rs.convex_hull(t, n))
    assert rs.polygon_area(poly) <= rs.area_conv(t) * (1 + 1e-12)


@pytest.mark.parametrize("t", [0.4, 1.2, 1.8, 2.0, 2.6, 5.0])
def test_boundary_curves_are_endpoints_of_the_time_optimal_controls(t):
    """Eq 10 against the dynamics: C_c = arc q then straight (CS), C_a = reverse arc u,
    forward quarter turn, straight (C|CS), C_b = reverse arc w, forward arc t - w (C|C),
    replayed with unicycle.arc_pose. Every first-quadrant vertex of boundary(t) lies on
    one of these curves and every curve point in the closed first quadrant lies on the
    polygon (to the chord sagitta)."""
    m = 800
    z = np.zeros((m, 3))
    curves = []
    q = np.linspace(0, min(t, HALF_PI), m)
    curves.append(arc_pose(arc_pose(z, [1.0, 1.0], q), [1.0, 0.0], t - q)[:, :2])
    if t > HALF_PI:
        u = np.linspace(0, min(t - HALF_PI, HALF_PI), m)
        p = arc_pose(arc_pose(arc_pose(z, [-1.0, 1.0], u), [1.0, 1.0], HALF_PI), [1.0, 0.0], t - HALF_PI - u)
        curves.append(p[:, :2])
    if t < np.pi:
        w = np.linspace(max(0.0, t - HALF_PI), t / 2, m)
        curves.append(arc_pose(arc_pose(z, [-1.0, 1.0], w), [1.0, 1.0], t - w)[:, :2])
    dense = np.concatenate(curves)
    dense = dense[(dense[:, 0] >= 0) & (dense[:, 1] >= 0)]
    poly = rs.boundary(t, 200)
    assert _dist_to_polyline(dense, poly).max() <= _sagitta(t, 200)
    quad_v = poly[(poly[:, 0] >= 0) & (poly[:, 1] >= 0)]
    # within one dense-sample spacing: the curves' speeds are t - q, 2 + d and 2
    assert cKDTree(dense).query(quad_v)[0].max() < (2 + t) * HALF_PI / (m - 1)


# ------------------------------------------------------------- areas, Jaccard, nesting
@pytest.mark.parametrize("t", [0.1, 0.9, 1.5, HALF_PI, 1.6, 2.0, 3.0, 5.0, 12.0, 25.0])
def test_areas_match_numerical_integration_and_polygons(t):
    al = float(alpha(t))
    # Eq 22 (first quadrant; the integrand of Eq 21 in the parameter q of C_c)
    upper = min(t, HALF_PI)
    eq22, _ = quad(lambda q: (t - q) * np.sin(q) * np.cos(q) + (t - q) ** 2 * np.cos(q) ** 2, 0, upper,
                   epsabs=1e-13, epsrel=1e-13)
    # Eq 21 directly: int p_x dp_y along C_c
    eq21, _ = quad(lambda q: (np.sin(q) + (t - q) * np.cos(q)) * (t - q) * np.cos(q), 0, upper,
                   epsabs=1e-13, epsrel=1e-13)
    assert float(rs.area_conv(t, quadrant=True)) == pytest.approx(eq22, rel=1e-11)
    assert eq21 == pytest.approx(eq22, rel=1e-11)
    if t >= HALF_PI:  # Eq 23 as printed
        eq23 = (12 * np.pi * (t * t - 1) + t * (48 - 6 * np.pi**2) + np.pi**3) / 48
        assert float(rs.area_conv(t, quadrant=True)) == pytest.approx(eq23, rel=1e-13)
    k_int, _ = quad(lambda y: np.sqrt(t * t - y * y), 0, al, epsabs=1e-13, epsrel=1e-13)
    assert float(rs.area_k(t, quadrant=True)) == pytest.approx(k_int, rel=1e-11)
    # full areas = 4 x the first quadrant; against polygon areas (inscribed: O(1/n^2) low)
    assert float(rs.area_conv(t)) == pytest.approx(4 * eq22, rel=1e-11)
    assert rs.polygon_area(rs.convex_hull(t, 1500)) == pytest.approx(float(rs.area_conv(t)), rel=2e-5)
    assert rs.polygon_area(rs.k_set(t, 1500)) == pytest.approx(float(rs.area_k(t)), rel=2e-5)
    a, b = rs.ellipse_axes(t)
    assert float(rs.area_ellipse(t)) == pytest.approx(np.pi * a * b, rel=1e-14)
    assert rs.polygon_area(rs.ellipse_polygon(t, 3000)) == pytest.approx(float(rs.area_ellipse(t)), rel=2e-5)


def test_area_conv_small_t_branch_is_accurate_and_continuous():
    t = np.array([1e-6, 1e-3, 0.2, 0.49, 0.51, 1.0])
    series = []
    for ti in t:
        ref, _ = quad(lambda q, ti=ti: (ti - q) * np.sin(q) * np.cos(q) + (ti - q) ** 2 * np.cos(q) ** 2, 0, ti,
                      epsabs=0, epsrel=1e-13)
        series.append(ref)
    np.testing.assert_allclose(rs.area_conv(t, quadrant=True), series, rtol=1e-10)
    below, above = rs.area_conv(np.array([HALF_PI - 1e-12, HALF_PI + 1e-12]))
    assert below == pytest.approx(above, rel=1e-10)
    assert float(rs.area_conv(0.0)) == 0.0 and float(rs.area_k(0.0)) == 0.0


@pytest.mark.parametrize("t", [0.3, 1.0, HALF_PI, 1.9, 2.0, 5.0, 12.0, 25.0])
def test_jaccard_closed_forms_match_polygons(t):
    hull, kset, ell = rs.convex_hull(t, 250), rs.k_set(t, 250), rs.ellipse_polygon(t, 500)
    assert rs.jaccard(hull, kset) == pytest.approx(float(rs.jaccard_conv_k(t)), abs=5e-5)  # Eq 20
    assert rs.jaccard(kset, ell) == pytest.approx(float(rs.jaccard_k_ellipse(t)), abs=5e-5)  # Eq 39
    # Jaccard of the non-convex R(t) against its hull (same vertices), both ways round
    region = rs.boundary(t, 250)
    d = rs.jaccard(region, hull)
    assert d == pytest.approx(rs.jaccard(hull, region), abs=1e-12)
    assert d == pytest.approx(1 - rs.polygon_area(region) / rs.polygon_area(hull), abs=1e-9)


def test_jaccard_generic_cases():
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    assert rs.jaccard(sq, sq) == pytest.approx(0.0, abs=1e-15)
    assert rs.jaccard(sq, sq + [0.5, 0]) == pytest.approx(1 - 0.5 / 1.5)
    assert rs.jaccard(sq, (sq + [0.5, 0.5])[::-1]) == pytest.approx(1 - 0.25 / 1.75)  # clockwise too
    assert rs.jaccard(sq, sq + [3, 0]) == 1.0
    notch = np.array([[0, 0], [2, 0], [2, 2], [1, 1], [0, 2]], float)
    with pytest.raises(ValueError, match="convex"):
        rs.jaccard(notch, notch + 0.1)
    with pytest.raises(ValueError, match="poly_a"):
        rs.jaccard(np.zeros((2, 2)), sq)


def test_jaccard_limits_vanish_as_t_grows():
    """Proposition 1 (Eq 15/28) and Theorem 2 (Eq 40): both distances -> 0, and so does
    d_J(conv R, ellipse) (triangle inequality)."""
    t = np.geomspace(4.0, 1e5, 60)
    j1, j2 = rs.jaccard_conv_k(t), rs.jaccard_k_ellipse(t)
    assert np.all(np.diff(j1) < 0) and np.all(np.diff(j2) < 0)
    assert j1[-1] < 1e-4 and j2[-1] < 1e-6
    j_total = 1 - rs.area_conv(t) / rs.area_ellipse(t)
    assert np.all(j_total <= j1 + j2 + 1e-15) and j_total[-1] < 1e-4
    # asymptotics of Eq 26/27: both areas ~ pi t^2 (full)
    assert float(rs.area_conv(1e6)) / (np.pi * 1e12) == pytest.approx(1.0, rel=1e-5)


@pytest.mark.parametrize("t", TIMES[1:])
def test_nesting_conv_in_k_in_ellipse(t):
    """conv(R) ⊆ K (Prop. 1) ⊆ corrected ellipse (Thm 1); and R ⊆ K by sampling."""
    hull = rs.convex_hull(t, 300)
    al = float(alpha(t))
    assert np.all(np.hypot(*hull.T) <= t * (1 + 1e-12))
    assert np.all(np.abs(hull[:, 1]) <= al * (1 + 1e-12))
    a, b = rs.ellipse_axes(t)
    assert np.all(rs.ellipse_distance(rs.k_set(t, 300), a, b) <= _tol(t))
    assert rs.area_conv(t) <= rs.area_k(t) <= rs.area_ellipse(t) * (1 + 1e-12)


# ------------------------------------------------------------- reachable_ellipse, units
def test_reachable_ellipse_broadcasts_and_units():
    v_max, w_max = 0.254, 2 * np.pi
    mu = np.linspace(0, 2, 12).reshape(3, 4)
    a, b = rs.reachable_ellipse(mu, v_max, w_max)
    assert a.shape == b.shape == (3, 4)
    na, nb = rs.ellipse_axes(w_max * mu)
    np.testing.assert_allclose(a, na * v_max / w_max, rtol=1e-15)
    np.testing.assert_allclose(b, nb * v_max / w_max, rtol=1e-15)
    assert rs.reachable_ellipse(0.0, v_max, w_max) == (0.0, 0.0)
    # E6: with the GRITSBot numbers the ellipse is the disc of radius v mu after ~0.31 s
    mu_star = T_STAR / w_max
    assert 0.31 < mu_star < 0.311
    late = np.array([mu_star + 1e-9, 0.4, 1.0, 2.0])
    a, b = rs.reachable_ellipse(late, v_max, w_max)
    np.testing.assert_allclose(a, v_max * late, rtol=1e-14)
    np.testing.assert_allclose(b, v_max * late, rtol=1e-14)
    a, b = rs.reachable_ellipse(np.array([0.05, 0.2, 0.3]), v_max, w_max)
    assert np.all(a > v_max * np.array([0.05, 0.2, 0.3])) and np.all(b < a)  # E5: beyond the disc
    a, b = rs.reachable_ellipse(np.inf, v_max, w_max)
    assert a == np.inf and b == np.inf


@pytest.mark.parametrize("kwargs, name", [
    (dict(mu=-0.1, v_max=1.0, w_max=1.0), "mu"),
    (dict(mu=np.nan, v_max=1.0, w_max=1.0), "mu"),
    (dict(mu=1.0, v_max=0.0, w_max=1.0), "v_max"),
    (dict(mu=1.0, v_max=1.0, w_max=-2.0), "w_max"),
])
def test_bad_inputs_name_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=name):
        rs.reachable_ellipse(**kwargs)
    with pytest.raises(ValueError, match=name):
        rs.in_reachable_set(np.zeros(2), **kwargs)


def test_other_bad_inputs():
    with pytest.raises(ValueError, match="t"):
        rs.ellipse_axes(-1.0)
    with pytest.raises(ValueError, match="t"):
        rs.boundary(0.0)
    with pytest.raises(ValueError, match="n"):
        rs.boundary(1.0, n=1)
    with pytest.raises(ValueError, match="inflate"):
        rs.in_reachable_set(np.zeros(2), 1.0, inflate=-0.1)
    with pytest.raises(ValueError, match="points"):
        rs.in_reachable_set(np.zeros(3), 1.0)
    with pytest.raises(ValueError, match="pose"):
        rs.in_reachable_set(np.zeros(2), 1.0, pose=np.zeros(2))
    with pytest.raises(ValueError, match="rng"):
        rs.sample_reachable(np.random.RandomState(0), 1.0, 10)
    with pytest.raises(ValueError, match="b"):
        rs.ellipse_distance(np.zeros(2), 1.0, -1.0)


# ------------------------------------------------------------------------- the sampler
def test_sample_reachable_controls_are_admissible_and_replay():
    rng = np.random.default_rng(21)
    t = rng.uniform(0, 6, 2000)
    pts, cmds, durs = rs.sample_reachable(rng, t, 2000, segments=5, return_controls=True)
    assert pts.shape == (2000, 2) and cmds.shape == (2000, 5, 2) and durs.shape == (2000, 5)
    assert np.all(np.abs(cmds) <= 1.0) and np.all(durs >= 0)
    np.testing.assert_allclose(durs.sum(1), t, rtol=1e-12, atol=1e-15)
    assert np.all(np.hypot(*pts.T) <= t + 1e-12)
    pose = np.zeros((2000, 3))
    for k in range(5):
        pose = arc_pose(pose, cmds[:, k], durs[:, k])
    np.testing.assert_array_equal(pose[:, :2], pts)
    # forward and reverse, left and right, bang-bang and straight all occur
    v, w = cmds[..., 0][durs > 0], cmds[..., 1][durs > 0]
    assert np.any(v == 1) and np.any(v == -1) and np.any(w == 1) and np.any(w == -1) and np.any(w == 0)
    assert np.any((np.abs(v) < 1) & (v != 0))
    # the time-optimal families of the boundary are there: full speed for the whole t, with
    # a cusp (C|C, C|CS: v flips sign between consecutive pieces) and arc then straight (CS)
    full = np.all((durs == 0) | (np.abs(cmds[..., 0]) == 1), axis=1)
    flips = np.any((cmds[:, :-1, 0] * cmds[:, 1:, 0] == -1) & (durs[:, :-1] > 0) & (durs[:, 1:] > 0), axis=1)
    cs = ((np.abs(cmds[:, 0, 1]) == 1) & (cmds[:, 1, 1] == 0) & (cmds[:, 0, 0] == cmds[:, 1, 0])
          & (durs[:, 2:] == 0).all(1))
    assert np.sum(full & flips) > 420 and np.sum(full & cs) > 150  # ~520 and ~250 expected
    # reproducible from the Generator
    again = rs.sample_reachable(np.random.default_rng(5), 1.0, 50)
    np.testing.assert_array_equal(again, rs.sample_reachable(np.random.default_rng(5), 1.0, 50))
    assert rs.sample_reachable(rng, 0.0, 10).tolist() == [[0.0, 0.0]] * 10


# ------------------------------------------------------------ distance and membership
def _brute_ellipse_distance(points, a, b, m=100_000):
    """Distance to the densely sampled boundary (an upper bound, exact to the sagitta),
    0 inside."""
    th = np.linspace(0, 2 * np.pi, m, endpoint=False)
    curve = np.column_stack((a * np.cos(th), b * np.sin(th)))
    out = np.empty(len(points))
    for i, p in enumerate(points):
        out[i] = np.sqrt(np.min(((curve - p) ** 2).sum(1)))
    inside = (points[:, 0] / a) ** 2 + (points[:, 1] / b) ** 2 <= 1
    out[inside] = 0.0
    return out


@pytest.mark.parametrize("a, b", [(1.0, 1.0), (2.0, 0.5), (0.5, 2.0), (3.0, 0.01), (1.0, 1e-4)])
def test_ellipse_distance_matches_brute_force(a, b):
    rng = np.random.default_rng(31)
    pts = rng.normal(size=(150, 2)) * [a, b] * rng.choice([0.5, 1.2, 3.0, 30.0], (150, 1))
    pts[:10] = [[a * 1.5, 0], [0, b * 1.5], [a * 0.5, 0], [0, 0], [a, 0], [0, b], [-a * 2, 0],
                [0, -b * 3], [a * 1.0001, 1e-9], [1e-9, b * 1.0001]]
    d = rs.ellipse_distance(pts, a, b)
    ref = _brute_ellipse_distance(pts, a, b)
    h = 2 * np.pi * max(a, b) / 100_000  # spacing of the samples (speed <= max(a, b))
    sag = h**2 * max(a, b) / min(a, b) ** 2 / 8  # chord sagitta, curvature <= max/min^2
    eps = 1e-12 * max(a, b)
    assert np.all(d <= ref + eps)  # never more than to a point of the ellipse
    # the nearest sample is within h/2 along the curve of the true nearest point
    assert np.all(ref <= np.sqrt((d + sag) ** 2 + (h / 2) ** 2) + eps)
    far = ref > 0.1 * min(a, b)
    assert np.all(ref[far] - d[far] <= (h / 2) ** 2 / (2 * d[far]) + sag + eps)
    assert np.all(d[:1] == pytest.approx(0.5 * a)) and d[1] == pytest.approx(0.5 * b)
    assert d[2] == 0 and d[3] == 0 and d[4] == 0 and d[5] == 0


def test_ellipse_distance_degenerate_and_broadcast():
    p = np.array([[3.0, 4.0], [0.5, 0.0], [2.0, 1.0], [-0.3, 0.2]])
    np.testing.assert_allclose(rs.ellipse_distance(p, 0.0, 0.0), [5.0, 0.5, np.sqrt(5), np.hypot(0.3, 0.2)])
    np.testing.assert_allclose(rs.ellipse_distance(p, 1.0, 0.0), [np.hypot(2, 4), 0.0, np.sqrt(2), 0.2])
    np.testing.assert_allclose(rs.ellipse_distance(p, 0.0, 1.0), [np.hypot(3, 3), 0.5, 2.0, 0.3])
    np.testing.assert_allclose(rs.ellipse_distance(p, 2.0, 2.0), [3.0, 0.0, np.sqrt(5) - 2, 0.0], atol=1e-15)
    # broadcasting: points (N, K, 2) against axes (K,)
    rng = np.random.default_rng(2)
    pts = rng.normal(size=(5, 7, 2))
    a, b = rng.uniform(0.1, 2, 7), rng.uniform(0.1, 2, 7)
    d = rs.ellipse_distance(pts, a, b)
    assert d.shape == (5, 7)
    for j in range(7):
        np.testing.assert_array_equal(d[:, j], rs.ellipse_distance(pts[:, j], a[j], b[j]))
    # thin ellipse (b < 1e-13 a): within b of the segment distance, never above it
    dt = rs.ellipse_distance(pts[0], 1.0, 1e-15)
    ds = rs.ellipse_distance(pts[0], 1.0, 0.0)
    assert np.all((dt <= ds) & (dt >= ds - 1e-15))


def test_in_reachable_set_world_frame_equals_robot_frame_and_broadcasts():
    rng = np.random.default_rng(41)
    v_max, w_max = 0.3, 2 * np.pi
    n, k = 6, 9
    poses = np.column_stack((rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), rng.uniform(-4, 4, n)))
    mu = np.linspace(0, 1.2, k)
    world = poses[:, None, :2] + rng.normal(scale=0.25, size=(n, k, 2))
    got = rs.in_reachable_set(world, mu, v_max, w_max, pose=poses[:, None, :], inflate=0.02)
    assert got.shape == (n, k) and got.dtype == bool
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    rel = world - poses[:, None, :2]
    local = np.stack((c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1]), axis=-1)
    np.testing.assert_array_equal(got, rs.in_reachable_set(local, mu, v_max, w_max, inflate=0.02))
    assert got.any() and not got.all()  # the case is not trivial
    # the robot's own position is always in its set, far points never
    assert np.all(rs.in_reachable_set(poses[:, :2], 0.0, v_max, w_max, pose=poses))
    far = poses[:, :2] + 10.0
    assert not np.any(rs.in_reachable_set(far, 1.0, v_max, w_max, pose=poses, inflate=0.1))


def test_in_reachable_set_inflation_is_sound_and_disc_cuts_the_ellipse():
    """Every point within `inflate` of ellipse ∩ disc (measured on a dense polygon of the
    intersection, which lies inside the true set, so the measured distance is an upper
    bound) is reported inside; and the answer is exactly (d_ellipse <= r) & (|p| <= t + r)."""
    rng = np.random.default_rng(51)
    for t in [0.2, 1.0, 1.8]:
        a, b = rs.ellipse_axes(t)
        assert a > t  # E5: the ellipse sticks out of the disc along the heading
        ang = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
        disc = t * np.column_stack((np.cos(ang), np.sin(ang)))
        inter = rs.intersect_polygons(rs.ellipse_polygon(t, 2000), disc)
        r = 0.1 * t
        pts = rng.uniform(-1.3, 1.3, (1500, 2)) * [a, b + r]
        # a point beyond the corner where the ellipse crosses the circle, on the bisector
        # of the two outward normals: within r of each set, farther than r from both
        y2 = (1 - t * t / a**2) / (1 / b**2 - 1 / a**2)
        c = np.array([np.sqrt(t * t - y2), np.sqrt(y2)])
        n_e = c / [a**2, b**2]
        n_e /= np.linalg.norm(n_e)
        n_d = c / t
        u = (n_e + n_d) / np.linalg.norm(n_e + n_d)
        lo, hi = 0.0, 2.0 * r  # largest step along u that stays within 0.999 r of both sets
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            q = c + mid * u
            ok = max(float(rs.ellipse_distance(q, a, b)), np.hypot(*q) - t) <= 0.999 * r
            lo, hi = (mid, hi) if ok else (lo, mid)
        corner = c + lo * u
        pts = np.vstack((corner, pts))
        d_inter = _dist_to_polyline(pts, inter)
        inside_poly = MplPath(np.vstack((inter, inter[:1]))).contains_points(pts)
        d_inter[inside_poly] = 0.0
        got = rs.in_reachable_set(pts, t, inflate=r)
        assert np.all(got[d_inter <= r])  # sound
        expected = (rs.ellipse_distance(pts, a, b) <= r) & (np.hypot(*pts.T) <= t + r)
        np.testing.assert_array_equal(got, expected)
        assert got[0]
        if t < 1.5:  # the crossing angle is 79 deg at t = 0.2, 35 deg at 1.0, only 4 deg at 1.8
            assert d_inter[0] > 1.01 * r  # conservative near the ellipse/disc crossing
        # the disc matters: points inside the ellipse but outside the disc are excluded
        tip = np.array([0.5 * (t + a), 0.0])
        assert rs.ellipse_distance(tip, a, b) == 0 and not rs.in_reachable_set(tip, t)
        assert rs.in_reachable_set(tip, t, thesis=True)


# ------------------------------------------------------------------------ the figures
def test_figure_script_writes_non_trivial_pngs(tmp_path):
    with script("examples/reachable_sets.py") as module:
        paths = module.main(["--out", str(tmp_path / "figs"), "--samples", "300", "--dpi", "40",
                             "--resolution", "60"])
    assert len(paths) == 2
    import matplotlib.image as mpimg

    for p in paths:
        p = Path(p)
        assert p.exists() and p.suffix == ".png" and p.stat().st_size > 10_000
        img = mpimg.imread(p)
        assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
        assert img[..., :3].std() > 0.05  # not a blank canvas
        colours = np.unique((img[..., :3] * 15).round().reshape(-1, 3), axis=0)
        assert len(colours) > 20  # several curves in several colours
