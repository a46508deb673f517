"""Tests of the certified safe-time kernel (safetime_env.safetime) and of the thesis baseline.

The reference for "never late" is brute force: the exact distance (bisection to machine
precision, written here independently of the kernel) from the open-loop arc to the same
set, ellipse ∩ disc (superset test, E3), on a dense grid of horizons.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from safetime_env import backend as backend_module
from safetime_env import safetime as kernel
from safetime_env.reachability import (
    T_STAR,
    alpha,
    ellipse_axes,
    reachable_ellipse,
    thesis_reachable_ellipse,
)
from safetime_env.safetime import SafeTimeReport, safe_times, safe_times_detailed
from safetime_env.unicycle import arc_pose, arc_positions

from scripts import script

VM, WM, H = 0.254, 2.0 * np.pi, 2.0
KW = dict(v_max=VM, w_max=WM, horizon=H)
UNIT = VM / WM


@pytest.fixture(autouse=True, params=kernel.BACKENDS)
def backend(request, monkeypatch):
    """Every test here runs on both implementations of the certified kernel (numba is
    installed by ``make test``; without it the "numba" runs fail, they are not skipped)."""
    monkeypatch.setattr(backend_module, "_DEFAULT", request.param)
    return request.param


# ----------------------------------------------------------------------------- references


def ellipse_dist(ux, uy, a, b, iters=110):
    """Exact distance from points to filled, centred, axis-aligned ellipses (0 inside):
    bisection on the Lagrange multiplier of the closest point (monotone, robust)."""
    px, py, a, b = (np.asarray(v, dtype=float) for v in np.broadcast_arrays(np.abs(ux),
                                                                          np.abs(uy), a, b))
    out = np.zeros(px.shape)
    deg = (a <= 0) | (b <= 0)
    out[deg] = np.hypot(np.maximum(px[deg] - a[deg], 0), np.maximum(py[deg] - b[deg], 0))
    with np.errstate(divide="ignore", invalid="ignore"):
        outside = ~deg & ((px / a) ** 2 + (py / b) ** 2 > 1.0)
    x, y, A, B = px[outside], py[outside], a[outside], b[outside]
    lo, hi = np.zeros(x.shape), np.hypot(A * x, B * y)
    for _ in range(iters):
        lam = 0.5 * (lo + hi)
        pos = (A * x / (A * A + lam)) ** 2 + (B * y / (B * B + lam)) ** 2 > 1.0
        lo = np.where(pos, lam, lo)
        hi = np.where(pos, hi, lam)
    lam = 0.5 * (lo + hi)
    out[outside] = np.hypot(x - A * A * x / (A * A + lam), y - B * B * y / (B * B + lam))
    return out


def pair_f(pose_i, cmd_i, pose_j, rho, mus, vm_j=VM, wm_j=WM):
    """f(mu) = max(dist to E_j(mu), dist to D_j(mu)) - rho along i's arc (exact); j's set
    from j's limits ``vm_j``, ``wm_j``."""
    p = arc_positions(np.asarray(pose_i, float)[None], np.asarray(cmd_i, float)[None], mus)[0]
    d = p - np.asarray(pose_j[:2], float)
    c, s = np.cos(pose_j[2]), np.sin(pose_j[2])
    ux, uy = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
    dD = np.maximum(np.hypot(ux, uy) - vm_j * mus, 0.0)
    f = dD - rho
    near = dD <= rho + 1e-6          # elsewhere f > 0 whatever dE is
    if near.any():
        a, b = reachable_ellipse(mus[near], vm_j, wm_j)
        f[near] = np.maximum(ellipse_dist(ux[near], uy[near], a, b), dD[near]) - rho
    return f


def wall_gap(pose, cmd, seg, clearance, mus):
    p = arc_positions(np.asarray(pose, float)[None], np.asarray(cmd, float)[None], mus)[0]
    A, D = seg[0], seg[1] - seg[0]
    l2 = D @ D
    t = np.clip(((p - A) @ D) / l2, 0.0, 1.0) if l2 > 0 else np.zeros(len(p))
    return np.hypot(*(p - A - t[:, None] * D).T) - clearance


def first_entry(g, mus):
    idx = np.flatnonzero(g <= 0.0)
    return mus[idx[0]] if idx.size else np.inf


def random_scene(rng, n, side=1.0, walls=0):
    poses = np.column_stack((rng.uniform(0, side, (n, 2)), rng.uniform(-np.pi, np.pi, n)))
    cmds = np.column_stack((rng.uniform(-VM, VM, n), rng.uniform(-WM, WM, n)))
    # a few special commands: stationary, straight, spinning on the spot
    special = rng.random(n)
    cmds[special < 0.1, 0] = 0.0
    cmds[(special >= 0.1) & (special < 0.2), 1] = 0.0
    radii = rng.uniform(0.01, 0.07, n)
    segs = rng.uniform(-0.2, side + 0.2, (walls, 2, 2))
    return poses, cmds, radii, segs


def check_certified(poses, cmds, radii, margin, walls, times, mus_step=1e-4):
    """Every pair and wall: the exact gap is >= 0 on [0, s_i) (dense grid) and s_i is not
    after the grid's first entry. Returns per robot (s_i, brute-force first entry)."""
    n = len(poses)
    out = []
    for i in range(n):
        s = times[i]
        mus = np.arange(0.0, H + 0.5 * mus_step, mus_step)
        first = H
        for j in range(n):
            if j == i:
                continue
            f = pair_f(poses[i], cmds[i], poses[j], radii[i] + radii[j] + margin, mus)
            assert np.all(f[mus < s] > -1e-9), (i, j, s, mus[np.argmin(np.where(mus < s, f, 1))])
            first = min(first, first_entry(f, mus))
        for w in range(len(walls)):
            g = wall_gap(poses[i], cmds[i], walls[w], radii[i] + margin, mus)
            assert np.all(g[mus < s] > -1e-9), (i, "wall", w, s)
            first = min(first, first_entry(g, mus))
        assert s <= first + 1e-12, (i, s, first)
        out.append((s, first))
    return np.array(out)


# ------------------------------------------------------------------ the bounds themselves


def test_axis_rates_are_bounded_as_the_certificate_needs():
    """a', b' in [0, sqrt 2]; a' decreasing on [0, t*]; b' = sqrt 2 sin t then sqrt 2; the
    window sups of the kernel bound every finite-difference rate inside the window."""
    t = np.linspace(0.0, T_STAR, 400001)
    a, b = ellipse_axes(t)
    da, db = np.diff(a) / np.diff(t), np.diff(b) / np.diff(t)
    assert da.min() >= 0 and db.min() >= 0
    assert da.max() <= np.sqrt(2) + 1e-9 and db.max() <= np.sqrt(2) + 1e-9
    assert np.all(np.diff(da) <= 1e-9)                       # a' decreasing
    mid = 0.5 * (t[1:] + t[:-1])
    ref_db = np.where(mid <= np.pi / 2, np.sqrt(2) * np.sin(mid), np.sqrt(2))
    assert np.allclose(db, ref_db, atol=1e-5)
    # the disc after t*: rate 1; continuity at t*
    a2, b2 = ellipse_axes(np.array([T_STAR - 1e-9, T_STAR + 1e-9]))
    assert abs(a2[1] - a2[0]) < 1e-7 and abs(b2[1] - b2[0]) < 1e-7
    rng = np.random.default_rng(0)
    t0 = rng.uniform(0, T_STAR, 2000)
    t1 = t0 + rng.exponential(0.5, 2000)
    with np.errstate(all="ignore"):
        _, _, ap0, bp0, _ = kernel._ellipse_axes_and_rates(t0 / WM, VM, WM)
        A, B = kernel._window_rate_sup(ap0, t1)
    for k in range(2000):
        tt = np.linspace(t0[k], t1[k], 200)
        aa, bb = ellipse_axes(tt)
        assert np.max(np.diff(aa) / np.diff(tt)) <= A[k] + 1e-6
        assert np.max(np.diff(bb) / np.diff(tt)) <= B[k] + 1e-6
        assert abs(bp0[k] - (np.sqrt(2) * np.sin(min(t0[k], np.pi / 2)))) < 1e-12


def test_growing_ellipse_boundary_moves_at_most_max_axis_change():
    """Hausdorff excess of E(a', b') over E(a, b) is <= max(|a' - a|, |b' - b|)."""
    rng = np.random.default_rng(1)
    th = np.linspace(0, 2 * np.pi, 2001)
    for _ in range(300):
        a, b = rng.uniform(0.01, 1.0, 2)
        a2, b2 = a + rng.uniform(0, 0.5), b + rng.uniform(0, 0.5)
        pts = np.column_stack((a2 * np.cos(th), b2 * np.sin(th)))
        excess = ellipse_dist(pts[:, 0], pts[:, 1], a, b).max()
        assert excess <= max(a2 - a, b2 - b) + 1e-12


def test_kernel_axes_match_reachability():
    mu = np.linspace(0.0, T_STAR / WM * (1 - 1e-12), 1001)
    with np.errstate(all="ignore"):
        a, b, *_ = kernel._ellipse_axes_and_rates(mu, VM, WM)
    ra, rb = reachable_ellipse(mu, VM, WM)
    # same formula; the kernel avoids the cancellation of 1 - cos t (ulps of UNIT at most)
    assert np.allclose(a, ra, rtol=1e-13, atol=4e-16 * UNIT)
    assert np.allclose(b, rb, rtol=1e-13, atol=4e-16 * UNIT)
    # and it is the more accurate one at small t: b = sqrt 2 (1 - cos t) ~ t^2 / sqrt 2
    with np.errstate(all="ignore"):
        _, b_small, *_ = kernel._ellipse_axes_and_rates(np.array([1e-7]) / WM, VM, WM)
    assert b_small[0] == pytest.approx(1e-14 / np.sqrt(2) * UNIT, rel=1e-9)


def test_ellipse_gap_is_a_tight_lower_bound():
    rng = np.random.default_rng(2)
    t = np.exp(rng.uniform(np.log(1e-3), np.log(T_STAR), 50000))
    a, b = ellipse_axes(t)
    ang = rng.uniform(0, 2 * np.pi, t.size)
    r = a * np.exp(rng.uniform(np.log(0.3), np.log(30), t.size))
    ux, uy = r * np.cos(ang), r * np.sin(ang)
    exact = ellipse_dist(ux, uy, a, b)
    with np.errstate(all="ignore"):
        gap, nx, ny = kernel._ellipse_gap(ux, uy, a, b)
    assert np.all(np.isfinite(gap))
    assert np.all(gap <= exact + 1e-15 * (1 + r))            # sound (a lower bound)
    assert np.allclose(np.hypot(nx, ny), 1.0)
    out = exact > 0
    rel = (exact - gap)[out] / (exact[out] + a[out])     # tight (relative to the scale)
    assert np.quantile(rel, 0.999) < 1e-4 and rel.max() < 5e-3
    far = out & (exact > a)
    assert np.max((exact - gap)[far] / exact[far]) < 1e-4
    # degenerate ellipse (mu = 0) and the centre itself
    with np.errstate(all="ignore"):
        g0, _, _ = kernel._ellipse_gap(np.array([0.3, 0.0]), np.array([0.4, 0.0]),
                                       np.array([0.0, 0.1]), np.array([0.0, 0.05]))
    assert g0[0] == pytest.approx(0.5) and g0[1] <= 0


def test_taylor_root_is_the_first_root():
    rng = np.random.default_rng(3)
    g0 = rng.exponential(0.1, 5000)
    g1 = rng.normal(0, 1, 5000)
    g2 = np.where(rng.random(5000) < 0.2, 0.0, rng.exponential(1.0, 5000))
    with np.errstate(all="ignore"):
        s = kernel._taylor_root(g0, g1, g2)
    fin = np.isfinite(s)
    q = np.where(fin, g0 + g1 * np.where(fin, s, 0) - 0.5 * g2 * np.where(fin, s, 0) ** 2, 0)
    assert np.all(np.abs(q[fin]) <= 1e-9 * (1 + g0[fin]))
    assert np.all((g1[~fin] >= 0) & (g2[~fin] == 0))
    for k in np.flatnonzero(fin)[:500]:
        ss = np.linspace(0, s[k], 50)[:-1]
        assert np.all(g0[k] + g1[k] * ss - 0.5 * g2[k] * ss * ss > 0)
    with np.errstate(all="ignore"):
        z = kernel._taylor_root(np.array([-1.0, 0.0]), np.array([1.0, -1.0]), np.array([0.0, 1.0]))
    assert z.tolist() == [0.0, 0.0]


# ----------------------------------------------------------------------- never late


def test_never_late_seeded_scenes_with_walls():
    """Random crowded scenes (robots, radii, margins, walls): no exact contact with the
    ellipse ∩ disc set or a wall before any robot's safe time."""
    rng = np.random.default_rng(10)
    pairs = []
    for _ in range(12):
        poses, cmds, radii, segs = random_scene(rng, 5, side=0.9, walls=2)
        margin = rng.choice([0.0, 0.005])
        times = safe_times(poses, cmds, radius=radii, walls=segs, margin=margin, **KW)
        assert times.shape == (5,) and np.all((times >= 0) & (times <= H))
        pairs.append(check_certified(poses, cmds, radii, margin, segs, times))
    sf = np.concatenate(pairs)
    assert np.mean(sf[:, 0] < H) > 0.5      # the scenes do limit the robots


def _pair_batch(rng, n_pairs, spacing=3.0):
    """``n_pairs`` independent random pairs on a grid ``spacing`` metres apart (too far to
    interact), as one scene of ``2 n_pairs`` robots: robot 2k's partner is 2k + 1."""
    side = int(np.ceil(np.sqrt(n_pairs)))
    centres = spacing * np.column_stack(np.divmod(np.arange(n_pairs), side)).astype(float)
    d = np.where(rng.random(n_pairs) < 0.3, rng.uniform(0.0, 0.2, n_pairs),
                 rng.uniform(0.0, 0.9, n_pairs))
    th = rng.uniform(-np.pi, np.pi, n_pairs)
    poses = np.empty((2 * n_pairs, 3))
    poses[0::2, :2] = centres + np.column_stack((d * np.cos(th), d * np.sin(th)))
    poses[1::2, :2] = centres
    poses[:, 2] = rng.uniform(-np.pi, np.pi, 2 * n_pairs)
    cmds = np.column_stack((rng.uniform(-VM, VM, 2 * n_pairs), rng.uniform(-WM, WM, 2 * n_pairs)))
    kind = rng.random(2 * n_pairs)
    cmds[kind < 0.1, 0] = 0.0                                   # stationary
    cmds[(kind >= 0.1) & (kind < 0.2), 1] = 0.0                 # straight
    cmds[(kind >= 0.2) & (kind < 0.25), 1] = 1e-9               # almost straight
    full = (kind >= 0.25) & (kind < 0.35)                       # full speed, either way
    cmds[full, 0] = np.where(cmds[full, 0] < 0, -VM, VM)
    radii = rng.uniform(0.0, 0.07, 2 * n_pairs)
    return poses, cmds, radii


def test_never_late_and_tight_on_600_pairs():
    """600 random pairs (1200 certificates) in one call: the exact gap to the same set is
    >= 0 on a dense grid of [0, s_i), s_i is not after the brute-force first entry, and
    mean(s) / mean(first entry) >= 0.9 (tightness)."""
    rng = np.random.default_rng(11)
    n_pairs = 600
    poses, cmds, radii = _pair_batch(rng, n_pairs)
    margin = 0.002
    times = safe_times(poses, cmds, radius=radii, margin=margin, **KW)
    mus = np.arange(0.0, H + 1e-4, 2e-4)
    s_all, bf_all = [], []
    for i in range(2 * n_pairs):
        j = i + 1 if i % 2 == 0 else i - 1
        f = pair_f(poses[i], cmds[i], poses[j], radii[i] + radii[j] + margin, mus)
        s = times[i]
        assert np.all(f[mus < s] > -1e-9), (i, s)
        bf = min(first_entry(f, mus), H)
        assert s <= bf + 1e-12, (i, s, bf)
        s_all.append(s)
        bf_all.append(bf)
    s_all, bf_all = np.array(s_all), np.array(bf_all)
    ratio = s_all.mean() / bf_all.mean()
    assert ratio >= 0.9, ratio
    # in fact it is within the grid step nearly everywhere
    assert np.mean(bf_all - s_all < 4e-4) > 0.98, ratio
    assert np.mean(s_all == 0) < 0.2 and np.mean(s_all < H) > 0.5   # non-trivial scenes
    # the same pairs one by one give the same times (no cross-talk in the batch)
    for k in rng.choice(n_pairs, 20, replace=False):
        sel = [2 * k, 2 * k + 1]
        alone = safe_times(poses[sel], cmds[sel], radius=radii[sel], margin=margin, **KW)
        assert np.allclose(alone, times[sel], rtol=0, atol=1e-12)


pair_strategy = st.fixed_dictionaries({
    "d": st.one_of(st.floats(0.0, 0.9), st.just(0.1)),
    "bearing": st.floats(-np.pi, np.pi),
    "phi_i": st.floats(-np.pi, np.pi),
    "phi_j": st.floats(-np.pi, np.pi),
    "v": st.one_of(st.floats(-VM, VM), st.sampled_from([0.0, VM, -VM])),
    "w": st.one_of(st.floats(-WM, WM), st.sampled_from([0.0, 1e-9, -1e-7, WM, -WM])),
    "r": st.floats(0.0, 0.08),
    "margin": st.sampled_from([0.0, 0.005]),
    "horizon": st.sampled_from([0.5, 2.0, 3.0]),
})


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(pair_strategy)
def test_never_late_hypothesis_pairs(c):
    pose_i = np.array([c["d"] * np.cos(c["bearing"]), c["d"] * np.sin(c["bearing"]), c["phi_i"]])
    pose_j = np.array([0.0, 0.0, c["phi_j"]])
    cmd_i = np.array([c["v"], c["w"]])
    s = safe_times(np.array([pose_i, pose_j]), np.array([cmd_i, [0.0, 0.0]]), v_max=VM,
                   w_max=WM, radius=c["r"], horizon=c["horizon"], margin=c["margin"])[0]
    assert 0.0 <= s <= c["horizon"]
    mus = np.arange(0.0, c["horizon"] + 1e-4, 2e-4)
    f = pair_f(pose_i, cmd_i, pose_j, 2 * c["r"] + c["margin"], mus)
    assert np.all(f[mus < s] > -1e-9)
    assert s <= first_entry(f, mus) + 1e-12


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(-np.pi, np.pi), st.floats(-VM, VM),
       st.one_of(st.floats(-WM, WM), st.sampled_from([0.0, 1e-10])), st.floats(0.0, 0.08),
       st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0))
def test_never_late_hypothesis_walls(y0, phi, v, w, r, x0, x1, y1, y2):
    pose = np.array([0.0, y0, phi])
    seg = np.array([[x0, y1], [x1, y2]])
    s = safe_times(pose[None], np.array([[v, w]]), radius=r, walls=seg[None], **KW)[0]
    mus = np.arange(0.0, H + 1e-4, 2e-4)
    g = wall_gap(pose, [v, w], seg, r, mus)
    assert np.all(g[mus < s] > -1e-9)
    assert s <= first_entry(g, mus) + 1e-12


# --------------------------------------------------------------------- per-robot limits


def _mixed_limits(rng, n):
    """Per-robot limits and radii of a mixed team (v_max 0.15-0.3 m/s, w_max 3.5-7 rad/s,
    radii 0.04-0.07 m)."""
    return rng.uniform(0.15, 0.3, n), rng.uniform(3.5, 7.0, n), rng.uniform(0.04, 0.07, n)


def test_never_late_and_tight_on_pairs_of_mixed_robots():
    """500 random pairs of robots with different limits and radii in one call: the exact
    gap to the neighbour's own set is >= 0 on [0, s_i), s_i is not after the brute-force
    first entry, and mean(s) / mean(first entry) >= 0.95."""
    rng = np.random.default_rng(31)
    n_pairs = 500
    poses, cmds, _ = _pair_batch(rng, n_pairs)
    vm, wm, radii = _mixed_limits(rng, 2 * n_pairs)
    cmds = np.clip(cmds / [VM, WM], -1.0, 1.0) * np.c_[vm, wm]   # within each robot's own limits
    # robots that start in contact (s = 0, trivial) moved out to 0-0.3 m beyond contact
    off = poses[0::2, :2] - poses[1::2, :2]
    d = np.hypot(off[:, 0], off[:, 1])
    contact = radii[0::2] + radii[1::2] + 0.002
    far = np.where(d > contact, d, contact + rng.uniform(0.0, 0.3, n_pairs))
    th = np.arctan2(off[:, 1], off[:, 0])
    poses[0::2, :2] = poses[1::2, :2] + far[:, None] * np.c_[np.cos(th), np.sin(th)]
    margin = 0.002
    times = safe_times(poses, cmds, v_max=vm, w_max=wm, radius=radii, horizon=H, margin=margin)
    mus = np.arange(0.0, H + 1e-4, 2e-4)
    s_all, bf_all = [], []
    for i in range(2 * n_pairs):
        j = i + 1 if i % 2 == 0 else i - 1
        f = pair_f(poses[i], cmds[i], poses[j], radii[i] + radii[j] + margin, mus, vm[j], wm[j])
        assert np.all(f[mus < times[i]] > -1e-9), (i, times[i])
        bf = min(first_entry(f, mus), H)
        assert times[i] <= bf + 1e-12, (i, times[i], bf)
        s_all.append(times[i])
        bf_all.append(bf)
    s_all, bf_all = np.array(s_all), np.array(bf_all)
    assert s_all.mean() >= 0.95 * bf_all.mean(), s_all.mean() / bf_all.mean()
    assert np.mean(s_all == 0) < 0.2 and np.mean(s_all < H) > 0.5   # non-trivial scenes


mixed_pair_strategy = st.fixed_dictionaries({
    "d": st.one_of(st.floats(0.0, 0.9), st.just(0.1)),
    "bearing": st.floats(-np.pi, np.pi),
    "phi_i": st.floats(-np.pi, np.pi),
    "phi_j": st.floats(-np.pi, np.pi),
    "v": st.floats(-1.0, 1.0),
    "w": st.one_of(st.floats(-1.0, 1.0), st.sampled_from([0.0, 1e-9])),
    "vm": st.tuples(st.floats(0.15, 0.3), st.floats(0.15, 0.3)),
    "wm": st.tuples(st.floats(3.5, 7.0), st.floats(3.5, 7.0)),
    "r": st.tuples(st.floats(0.04, 0.07), st.floats(0.04, 0.07)),
    "margin": st.sampled_from([0.0, 0.005]),
})


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mixed_pair_strategy)
def test_never_late_hypothesis_mixed_pairs(c):
    """Two robots with their own limits and radii: each one's safe time is certified against
    the other's own set (both directions of the pair)."""
    poses = np.array([[c["d"] * np.cos(c["bearing"]), c["d"] * np.sin(c["bearing"]), c["phi_i"]],
                      [0.0, 0.0, c["phi_j"]]])
    vm, wm, r = (np.array(c[k]) for k in ("vm", "wm", "r"))
    cmds = np.array([[c["v"] * vm[0], c["w"] * wm[0]], [-c["w"] * vm[1], c["v"] * wm[1]]])
    s = safe_times(poses, cmds, v_max=vm, w_max=wm, radius=r, horizon=H, margin=c["margin"])
    mus = np.arange(0.0, H + 1e-4, 2e-4)
    for i, j in ((0, 1), (1, 0)):
        f = pair_f(poses[i], cmds[i], poses[j], r[i] + r[j] + c["margin"], mus, vm[j], wm[j])
        assert np.all(f[mus < s[i]] > -1e-9)
        assert s[i] <= first_entry(f, mus) + 1e-12


def test_a_robots_own_limits_do_not_change_its_safe_time():
    """Robot i's safe time certifies its own arc against the others' sets: changing i's own
    limits leaves it as it is, a faster neighbour shortens it, a slower one lengthens it."""
    rng = np.random.default_rng(32)
    poses, cmds, radii, segs = random_scene(rng, 12, side=1.5, walls=2)
    vm, wm, _ = _mixed_limits(rng, 12)
    kw = dict(radius=radii, walls=segs, horizon=H)
    base = safe_times(poses, cmds, v_max=vm, w_max=wm, **kw)
    own = vm.copy()
    own[0] = 0.29
    wown = wm.copy()
    wown[0] = 6.9
    mine = safe_times(poses, cmds, v_max=own, w_max=wown, **kw)
    assert mine[0] == base[0]
    fast = safe_times(poses, cmds, v_max=np.where(np.arange(12) == 0, 0.3, vm), w_max=wm, **kw)
    slow = safe_times(poses, cmds, v_max=np.where(np.arange(12) == 0, 0.15, vm), w_max=wm, **kw)
    assert fast[0] == base[0] and slow[0] == base[0]
    others = np.arange(1, 12)
    assert np.all(fast[others] <= base[others]) and np.any(fast[others] < base[others] - 1e-6)
    assert np.all(slow[others] >= base[others]) and np.any(slow[others] > base[others] + 1e-6)


def test_mixed_detailed_report_uses_the_limiting_neighbours_own_set():
    rng = np.random.default_rng(33)
    poses, cmds, radii, segs = random_scene(rng, 25, side=2.0, walls=3)
    vm, wm, _ = _mixed_limits(rng, 25)
    kw = dict(v_max=vm, w_max=wm, radius=radii, walls=segs, margin=0.002, horizon=H)
    rep = safe_times_detailed(poses, cmds, **kw)
    assert np.array_equal(rep.times, safe_times(poses, cmds, **kw))
    limited = 0
    for i in np.flatnonzero(rep.limiter >= 0):
        j = rep.limiter[i]
        a, b = reachable_ellipse(rep.times[i], vm[j], wm[j])
        assert rep.limiter_axes[i].tolist() == pytest.approx([a, b], rel=1e-12)
        assert rep.limiter_disc[i] == pytest.approx(vm[j] * rep.times[i], rel=1e-12)
        sel = [i, j]
        alone = safe_times(poses[sel], cmds[sel], v_max=vm[sel], w_max=wm[sel], radius=radii[sel],
                           margin=0.002, horizon=H)[0]
        assert alone == pytest.approx(rep.times[i], abs=1e-12)
        limited += 1
    assert limited > 5


def test_limits_as_arrays_of_the_scalar_give_the_scalar_results_bit_for_bit():
    """v_max, w_max, radius as (N,) arrays filled with the scalar: the same report, exactly,
    with walls and margins, in scenes (scene_size) and on the unchecked path."""
    rng = np.random.default_rng(34)
    for n, side, walls in ((2, 0.3, 1), (9, 1.2, 3), (70, 4.0, 4)):
        poses, cmds, _, segs = random_scene(rng, n, side=side, walls=walls)
        common = dict(horizon=H, walls=segs, margin=0.004, wall_radius=0.01)
        scalar = dict(v_max=VM, w_max=WM, radius=0.05, **common)
        arrays = dict(v_max=np.full(n, VM), w_max=np.full(n, WM), radius=np.full(n, 0.05), **common)
        for extra in ({}, {"check": False}, {"scene_size": 1 if n == 2 else n}):
            a = safe_times_detailed(poses, cmds, **{**scalar, **extra, "radius": np.full(n, 0.05)}
                                    if extra.get("check") is False else {**scalar, **extra})
            b = safe_times_detailed(poses, cmds, **arrays, **extra)
            assert np.array_equal(a.times, b.times) and np.array_equal(a.limiter, b.limiter)
            assert np.array_equal(a.wall, b.wall) and a.n_pairs == b.n_pairs
            np.testing.assert_array_equal(a.limiter_axes, b.limiter_axes)
            np.testing.assert_array_equal(a.limiter_disc, b.limiter_disc)
        assert np.array_equal(safe_times(poses, cmds, **scalar), safe_times(poses, cmds, **arrays))


def test_thesis_method_keeps_scalar_limits():
    rng = np.random.default_rng(35)
    poses, cmds, _, _ = random_scene(rng, 6)
    kw = dict(radius=0.0, horizon=H, method="thesis")
    same = safe_times(poses, cmds, v_max=np.full(6, VM), w_max=np.full(6, WM), **kw)
    assert np.array_equal(same, safe_times(poses, cmds, v_max=VM, w_max=WM, **kw))
    vm, wm, _ = _mixed_limits(rng, 6)
    for limits, name in ((dict(v_max=vm, w_max=WM), "v_max"), (dict(v_max=VM, w_max=wm), "w_max")):
        for fn in (safe_times, safe_times_detailed):
            with pytest.raises(ValueError, match=f"thesis.*{name}"):
                fn(poses, cmds, **limits, **kw)


# --------------------------------------------------------------- adversarial neighbours


def _family_positions(pose_j, mus):
    """Exact positions (P, K, 2) of robot j along time-optimal path families at full speed:
    C (one arc), CS (arc for tau, then straight), C|C (arc for tau, cusp, reverse arc)."""
    taus = np.linspace(0.0, H, 17)
    paths = []
    for sv in (VM, -VM):
        for sw in (WM, -WM):
            paths.append([(sv, sw, np.inf)])                         # C
            for tau in taus[1:-1]:
                paths.append([(sv, sw, tau), (sv, 0.0, np.inf)])      # CS
                for sw2 in (WM, -WM):
                    paths.append([(sv, sw, tau), (-sv, sw2, np.inf)])  # C|C
        paths.append([(sv, 0.0, np.inf)])                            # S
    out = np.empty((len(paths), len(mus), 2))
    for k, segs in enumerate(paths):
        (v1, w1, tau), *rest = segs
        first = arc_pose(pose_j, [v1, w1], np.minimum(mus, tau))
        if rest:
            v2, w2, _ = rest[0]
            p = arc_pose(first, np.array([v2, w2]), np.maximum(mus - tau, 0.0))
        else:
            p = first
        out[k] = p[:, :2]
    return out


def test_adversarial_neighbours_never_touch_before_the_safe_time():
    rng = np.random.default_rng(12)
    mus = np.linspace(0.0, H, 2001)
    touched = 0
    slack_min = np.inf
    for _ in range(25):
        rho_half = rng.uniform(0.0, 0.06)
        d = rng.uniform(2 * rho_half, 0.6)
        th = rng.uniform(-np.pi, np.pi)
        pose_i = np.array([d * np.cos(th), d * np.sin(th), rng.uniform(-np.pi, np.pi)])
        pose_j = np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)])
        cmd_i = np.array([rng.choice([0.0, rng.uniform(-VM, VM)]), rng.uniform(-WM, WM)])
        s = safe_times(np.array([pose_i, pose_j]), np.array([cmd_i, [0, 0]]), radius=rho_half,
                       **KW)[0]
        zi = arc_positions(pose_i[None], cmd_i[None], mus)[0]
        zj = _family_positions(pose_j, mus)
        dist = np.linalg.norm(zj - zi[None], axis=2) - 2 * rho_half
        before = mus <= s
        slack_min = min(slack_min, dist[:, before].min())
        assert dist[:, before].min() > -1e-9
        touched += bool((dist < 0).any())
    assert touched >= 5          # the families do reach the robots (the test can fail)
    assert slack_min < 0.02      # and some come close before the safe time (it is tight-ish)


# --------------------------------------------------------------------- thesis method


def test_thesis_gradient_descent_steps_over_the_first_entry_E2():
    """i crosses j's heading line at (v_max mu_c, 0) exactly when j, driving straight at
    full speed, gets there: the printed ellipse contains that point (J < 1), but the Armijo
    step jumps over the dip, so the thesis admits the collision; the certified kernel stops
    in time."""
    mu_c = 0.1
    x = VM * mu_c
    poses = np.array([[x, -x, np.pi / 2], [0.0, 0.0, 0.0]])
    cmds = np.array([[VM, 0.0], [0.0, 0.0]])
    thesis = safe_times(poses, cmds, radius=0.0, method="thesis", **KW)[0]
    cert = safe_times(poses, cmds, radius=0.0, **KW)[0]
    zi = arc_pose(poses[0], cmds[0], mu_c)[:2]
    zj = arc_pose(poses[1], [VM, 0.0], mu_c)[:2]
    assert np.linalg.norm(zi - zj) < 1e-12                    # the collision
    a, b = thesis_reachable_ellipse(mu_c, VM, WM)
    assert (x / a) ** 2 < 1.0                                 # inside the printed ellipse
    assert thesis > mu_c + 0.1                                # E2: stepped over
    assert cert <= mu_c + 1e-12


def test_thesis_printed_ellipse_misses_the_quarter_turn_point_E1():
    """j turns a quarter at full rate, then drives straight: it reaches the point
    (1, alpha(t)) (normalized) at t. A stationary robot there is outside the printed
    ellipse until t*, so the thesis admits the collision; the corrected set contains it."""
    t1 = 1.76
    mu1 = t1 / WM
    p = UNIT * np.array([1.0, float(alpha(t1))])
    quarter = np.pi / 2 / WM
    zj = arc_pose(arc_pose(np.zeros(3), [VM, WM], quarter), [VM, 0.0], mu1 - quarter)
    assert np.linalg.norm(zj[:2] - p) < 1e-12
    a, b = thesis_reachable_ellipse(mu1, VM, WM)
    assert (p[0] / a) ** 2 + (p[1] / b) ** 2 > 1.0            # E1: printed ellipse misses it
    a, b = reachable_ellipse(mu1, VM, WM)
    assert (p[0] / a) ** 2 + (p[1] / b) ** 2 <= 1.0           # corrected one contains it
    poses = np.array([[p[0], p[1], 0.3], [0.0, 0.0, 0.0]])
    cmds = np.zeros((2, 2))
    thesis = safe_times(poses, cmds, radius=0.0, method="thesis", **KW)[0]
    cert = safe_times(poses, cmds, radius=0.0, **KW)[0]
    assert thesis > mu1
    assert cert <= mu1


def test_thesis_ignores_radius_and_walls_E3_E4():
    rng = np.random.default_rng(13)
    poses, cmds, _, segs = random_scene(rng, 8, side=1.5, walls=3)
    a = safe_times(poses, cmds, radius=0.0, method="thesis", **KW)
    b = safe_times(poses, cmds, radius=0.07, walls=segs, margin=0.01, method="thesis", **KW)
    assert np.array_equal(a, b)
    rep = safe_times_detailed(poses, cmds, radius=0.0, method="thesis", **KW)
    assert rep.method == "thesis" and np.all(rep.wall == -1) and np.array_equal(rep.times, a)
    # the thesis's neighbours: ||z_i - z_j|| < 2 L v_max only
    far = np.array([[0.0, 0.0, 0.0], [2 * H * VM, 0.0, np.pi]])
    assert np.all(safe_times(far, np.array([[VM, 0.0], [VM, 0.0]]), radius=0.0,
                             method="thesis", **KW) == H)


def test_thesis_agrees_with_its_own_set_on_ordinary_configurations():
    """Away from the constructed failures, Def 17 finds the printed ellipse's first entry
    (so the baseline is a faithful, working implementation, not a strawman)."""
    rng = np.random.default_rng(14)
    mus = np.arange(1e-4, H + 1e-12, 1e-4)
    close = 0
    for _ in range(60):
        d = rng.uniform(0.15, 0.9)
        th = rng.uniform(-np.pi, np.pi)
        poses = np.array([[d * np.cos(th), d * np.sin(th), rng.uniform(-np.pi, np.pi)],
                          [0.0, 0.0, rng.uniform(-np.pi, np.pi)]])
        cmds = np.array([[rng.uniform(-VM, VM), rng.uniform(-WM, WM)], [0.0, 0.0]])
        s = safe_times(poses, cmds, radius=0.0, method="thesis", **KW)[0]
        p = arc_positions(poses[:1], cmds[:1], mus)[0] - poses[1, :2]
        c, sn = np.cos(poses[1, 2]), np.sin(poses[1, 2])
        a, b = thesis_reachable_ellipse(mus, VM, WM)
        J = ((c * p[:, 0] + sn * p[:, 1]) / a) ** 2 + ((-sn * p[:, 0] + c * p[:, 1]) / b) ** 2
        bf = min(first_entry(J - 1.0, mus), H)
        close += abs(s - bf) < 2e-4
    assert close >= 57


# ------------------------------------------------------------------------- edge cases


def test_empty_single_and_zero_horizon():
    assert safe_times(np.zeros((0, 3)), np.zeros((0, 2)), radius=0.05, **KW).shape == (0,)
    assert safe_times([], [], radius=0.05, **KW).shape == (0,)
    one = safe_times(np.array([[0.0, 0.0, 0.0]]), np.array([[VM, 1.0]]), radius=0.05, **KW)
    assert one.tolist() == [H]
    rng = np.random.default_rng(15)
    poses, cmds, radii, segs = random_scene(rng, 6)
    z = safe_times(poses, cmds, v_max=VM, w_max=WM, radius=radii, horizon=0.0, walls=segs)
    assert z.tolist() == [0.0] * 6
    rep = safe_times_detailed(np.zeros((0, 3)), np.zeros((0, 2)), radius=0.05, **KW)
    assert isinstance(rep, SafeTimeReport) and rep.limiter.shape == (0,)


def test_overlapping_and_touching_robots_get_zero():
    poses = np.array([[0.0, 0.0, 0.0], [0.08, 0.0, 1.0], [0.5, 0.0, 0.0], [0.6, 0.0, 2.0]])
    cmds = np.array([[VM, 0.0], [0.0, 0.0], [0.1, 1.0], [-0.1, 0.0]])
    s = safe_times(poses, cmds, radius=0.05, **KW)     # 0-1 overlap; 2-3 touch exactly
    assert s.tolist() == [0.0, 0.0, 0.0, 0.0]
    same = safe_times(np.array([[1.0, 1.0, 0.0], [1.0, 1.0, 0.0]]), np.zeros((2, 2)),
                      radius=0.0, **KW)
    assert same.tolist() == [0.0, 0.0]


def test_stationary_robots_are_safe_until_the_disc_arrives():
    """Both robots still, d0 = 0.5, rho = 0.1: after t* the set is the disc, so the safe
    time is (d0 - rho) / v_max (to the stopping tolerance); it is the same whatever the
    bearing, because the lateral ellipse is inside the disc by then."""
    out = []
    for bearing in np.linspace(0, np.pi, 7):
        poses = np.array([[0.5 * np.cos(bearing), 0.5 * np.sin(bearing), 0.3], [0, 0, 0.0]])
        out.append(safe_times(poses, np.zeros((2, 2)), radius=0.05, **KW))
    out = np.array(out)
    assert np.allclose(out, 0.4 / VM, atol=1e-5) and np.all(out <= 0.4 / VM)
    # close and lateral: the ellipse binds (later than the disc bound alone)
    poses = np.array([[0.0, 0.12, 0.0], [0.0, 0.0, 0.0]])
    s = safe_times(poses, np.zeros((2, 2)), radius=0.05, **KW)[0]
    assert 0.02 / VM + 0.01 < s <= 0.3


def test_omega_zero_and_tiny_omega_agree():
    rng = np.random.default_rng(16)
    poses, cmds, radii, segs = random_scene(rng, 8, side=1.2, walls=2)
    cmds[:, 1] = 0.0
    s0 = safe_times(poses, cmds, radius=radii, walls=segs, **KW)
    cmds[:, 1] = 1e-12
    s1 = safe_times(poses, cmds, radius=radii, walls=segs, **KW)
    cmds[:, 1] = -1e-7
    s2 = safe_times(poses, cmds, radius=radii, walls=segs, **KW)
    assert np.allclose(s0, s1, atol=1e-6) and np.allclose(s0, s2, atol=1e-5)


def test_walls_head_on_and_grazing():
    wall = np.array([[[1.0, -1.0], [1.0, 1.0]]])
    kw = dict(radius=0.05, walls=wall, **KW)
    # head-on at 0.25 m/s from x = 0.5: contact when the centre is 0.05 m from x = 1
    s = safe_times(np.array([[0.5, 0.0, 0.0]]), np.array([[0.25, 0.0]]), **kw)[0]
    assert s == pytest.approx(0.45 / 0.25, abs=1e-5) and s <= 0.45 / 0.25
    # backwards into it, and on an arc that meets it head-on
    s = safe_times(np.array([[0.5, 0.0, np.pi]]), np.array([[-0.25, 0.0]]), **kw)[0]
    assert s == pytest.approx(0.45 / 0.25, abs=1e-5) and s <= 0.45 / 0.25
    # out of range: the horizon
    s = safe_times(np.array([[0.0, 0.0, 0.0]]), np.array([[0.25, 0.0]]), **kw)[0]
    assert s == H
    # parallel, just clear (horizon) / just inside the clearance (0)
    s = safe_times(np.array([[0.95 - 1e-4, -0.2, np.pi / 2]]), np.array([[0.2, 0.0]]), **kw)[0]
    assert s == H
    s = safe_times(np.array([[0.95 + 1e-4, -0.2, np.pi / 2]]), np.array([[0.2, 0.0]]), **kw)[0]
    assert s == 0.0
    # grazing the end point (1, 1) of the segment: passes 1e-4 outside / inside r
    for off, hit in ((1e-4, False), (-1e-4, True)):
        y = 1.0 + 0.05 + off
        s = safe_times(np.array([[0.6, y, 0.0]]), np.array([[0.25, 0.0]]), **kw)[0]
        mus = np.arange(0, H + 1e-5, 1e-5)
        g = wall_gap([0.6, y, 0.0], [0.25, 0.0], wall[0], 0.05, mus)
        if hit:
            assert s <= first_entry(g, mus) and s > first_entry(g, mus) - 1e-3
        else:
            assert s == H
    # shallow approach (1 degree): certified and tight, within the budget
    s = safe_times(np.array([[0.0, 0.0, np.radians(1.0)]]), np.array([[0.25, 0.0]]),
                   radius=0.05, walls=np.array([[[0.0, 0.06], [5.0, 0.06]]]), **KW)[0]
    exact = 0.01 / (0.25 * np.sin(np.radians(1.0)))
    assert exact > H or (s <= exact and s > exact - 1e-4)
    assert s == pytest.approx(min(exact, H), abs=1e-4)
    # a zero-length wall (a post)
    s = safe_times(np.array([[0.0, 0.0, 0.0]]), np.array([[0.2, 0.0]]), radius=0.05,
                   walls=np.array([[[0.3, 0.0], [0.3, 0.0]]]), **KW)[0]
    assert s == pytest.approx(0.25 / 0.2, abs=1e-5)


def test_arc_into_wall_matches_brute_force():
    rng = np.random.default_rng(17)
    for _ in range(30):
        pose = np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)])
        cmd = np.array([rng.uniform(-VM, VM), rng.uniform(-3.0, 3.0)])
        seg = rng.uniform(-0.5, 0.5, (2, 2))
        s = safe_times(pose[None], cmd[None], radius=0.03, walls=seg[None], **KW)[0]
        mus = np.arange(0, H + 1e-5, 1e-5)
        bf = min(first_entry(wall_gap(pose, cmd, seg, 0.03, mus), mus), H)
        assert bf - 1e-4 <= s <= bf + 1e-12


def test_radius_float_and_array_agree_and_radii_are_per_robot():
    rng = np.random.default_rng(18)
    poses, cmds, _, segs = random_scene(rng, 10, side=1.5, walls=2)
    a = safe_times(poses, cmds, radius=0.04, walls=segs, **KW)
    b = safe_times(poses, cmds, radius=np.full(10, 0.04), walls=segs, **KW)
    assert np.array_equal(a, b)
    r = np.full(10, 0.04)
    r[0] = 0.08                                            # a bigger robot 0
    c = safe_times(poses, cmds, radius=r, walls=segs, **KW)
    assert np.all(c <= a + 1e-12) and np.any(c < a - 1e-6)
    m = safe_times(poses, cmds, radius=0.04, walls=segs, margin=0.01, **KW)
    assert np.all(m <= a + 1e-12) and np.any(m < a - 1e-6)


def test_permutation_equivariance_and_rigid_motion_invariance():
    rng = np.random.default_rng(19)
    poses, cmds, radii, segs = random_scene(rng, 30, side=3.0, walls=4)
    base = safe_times(poses, cmds, radius=radii, walls=segs, **KW)
    perm = rng.permutation(30)
    s = safe_times(poses[perm], cmds[perm], radius=radii[perm], walls=segs[::-1], **KW)
    assert np.allclose(s, base[perm], atol=1e-9)
    th = 0.7
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    shift = np.array([123.4, -56.7])
    moved = np.column_stack((poses[:, :2] @ R.T + shift, poses[:, 2] + th))
    msegs = segs @ R.T + shift
    s = safe_times(moved, cmds, radius=radii, walls=msegs, **KW)
    assert np.allclose(s, base, atol=1e-7)


def test_detailed_report_is_consistent():
    rng = np.random.default_rng(20)
    poses, cmds, radii, segs = random_scene(rng, 25, side=2.0, walls=3)
    rep = safe_times_detailed(poses, cmds, radius=radii, walls=segs, margin=0.002, **KW)
    assert np.array_equal(rep.times, safe_times(poses, cmds, radius=radii, walls=segs,
                                                margin=0.002, **KW))
    assert rep.method == "certified" and rep.n_pairs > 0 and rep.n_iterations >= 1
    n_robot = n_wall = 0
    for i in range(25):
        j, w = rep.limiter[i], rep.wall[i]
        if j >= 0:
            n_robot += 1
            alone = safe_times(poses[[i, j]], cmds[[i, j]], radius=radii[[i, j]],
                               margin=0.002, **KW)[0]
            assert alone == pytest.approx(rep.times[i], abs=1e-12)
            a, b = reachable_ellipse(rep.times[i], VM, WM)
            assert rep.limiter_axes[i].tolist() == pytest.approx([a, b])
            assert rep.limiter_disc[i] == pytest.approx(VM * rep.times[i])
            assert w == -1
        elif j == -2:
            n_wall += 1
            alone = safe_times(poses[[i]], cmds[[i]], radius=radii[[i]], walls=segs[[w]],
                               margin=0.002, **KW)[0]
            assert alone == pytest.approx(rep.times[i], abs=1e-12)
            assert np.isnan(rep.limiter_axes[i]).all()
        else:
            assert rep.times[i] == H and w == -1 and np.isnan(rep.limiter_axes[i]).all()
    assert n_robot > 0 and n_wall > 0
    with pytest.raises(dataclasses.FrozenInstanceError):
        rep.times = None  # frozen


def test_budget_and_tolerance_only_make_it_earlier():
    rng = np.random.default_rng(21)
    poses, cmds, radii, segs = random_scene(rng, 30, side=2.5, walls=3)
    full = safe_times(poses, cmds, radius=radii, walls=segs, **KW)
    one = safe_times(poses, cmds, radius=radii, walls=segs, max_iter=1, **KW)
    loose = safe_times(poses, cmds, radius=radii, walls=segs, tol=1e-2, **KW)
    assert np.all(one <= full + 1e-12) and np.any(one < full - 1e-3)
    assert np.all(loose <= full + 1e-12)


# ----------------------------------------------------------------------- validation


@pytest.mark.parametrize("kwargs, name", [
    (dict(poses=np.zeros((3, 2))), "poses"),
    (dict(poses=np.array([[0, 0, np.nan]] * 3)), "poses"),
    (dict(poses=np.array([[0, np.inf, 0]] * 3)), "poses"),
    (dict(commands=np.zeros((3, 3))), "commands"),
    (dict(commands=np.zeros((2, 2))), "commands"),
    (dict(commands=np.array([[np.nan, 0]] * 3)), "commands"),
    (dict(commands=np.zeros((3, 2, 2))), "commands"),                 # plans are (N, K, 3)
    (dict(commands=np.zeros((3, 0, 3))), "commands"),
    (dict(commands=np.zeros((2, 1, 3))), "commands"),                 # one plan per robot
    (dict(commands=np.array([[[0.1, 0.0, np.nan]]] * 3)), "commands"),
    (dict(commands=np.array([[[0.1, 0.0, 1.0], [0.1, 0.0, -1.0]]] * 3)), "commands"),
    (dict(commands=np.array([[[np.inf, 0.0, 1.0]]] * 3)), "commands"),
    (dict(commands=np.array([[[0.1, np.nan, 1.0]]] * 3)), "commands"),
    (dict(commands=np.full((3, 1, 3), True)), "commands"),
    (dict(commands=np.zeros((3, 1, 3)), method="thesis"), "commands"),  # the printed method: (N, 2) only
    (dict(v_max=0.0), "v_max"),
    (dict(v_max=-1.0), "v_max"),
    (dict(v_max=np.inf), "v_max"),
    (dict(w_max=0.0), "w_max"),
    (dict(w_max=np.nan), "w_max"),
    (dict(v_max=np.array([VM, VM])), "v_max"),                # one per robot: 3 here
    (dict(v_max=np.array([VM, 0.0, VM])), "v_max"),
    (dict(v_max=np.array([VM, np.inf, VM])), "v_max"),
    (dict(v_max=np.full((3, 1), VM)), "v_max"),
    (dict(v_max=np.array([True, True, True])), "v_max"),
    (dict(v_max=True), "v_max"),
    (dict(w_max=np.array([WM, WM, WM, WM])), "w_max"),
    (dict(w_max=np.array([WM, -WM, WM])), "w_max"),
    (dict(w_max=[WM, np.nan, WM]), "w_max"),
    (dict(radius=-0.1), "radius"),
    (dict(radius=np.array([0.1, 0.1])), "radius"),
    (dict(radius=np.array([0.1, np.nan, 0.1])), "radius"),
    (dict(horizon=-1.0), "horizon"),
    (dict(horizon=np.inf), "horizon"),
    (dict(horizon=np.nan), "horizon"),
    (dict(walls=np.zeros((2, 2))), "walls"),
    (dict(walls=np.zeros((2, 3, 2))), "walls"),
    (dict(walls=np.array([[[0, 0], [np.nan, 1]]])), "walls"),
    (dict(margin=-0.01), "margin"),
    (dict(margin=np.inf), "margin"),
    (dict(wall_radius=-0.01), "wall_radius"),
    (dict(wall_radius=np.nan), "wall_radius"),
    (dict(wall_radius="thick"), "wall_radius"),
    (dict(own_margin=np.nan), "own_margin"),
    (dict(own_margin=np.inf), "own_margin"),
    (dict(own_margin=-0.01), "own_margin"),
    (dict(own_margin=True), "own_margin"),
    (dict(own_margin="0.01"), "own_margin"),
    (dict(own_margin=1j), "own_margin"),
    (dict(own_margin=np.array([0.01, 0.01])), "own_margin"),          # one per robot: 3 here
    (dict(own_margin=np.zeros((3, 1))), "own_margin"),
    (dict(own_margin=np.array([0.0, np.nan, 0.0])), "own_margin"),
    (dict(own_margin=[0.0, np.inf, 0.0]), "own_margin"),
    (dict(own_margin=[0.0, -1e-3, 0.0]), "own_margin"),
    (dict(own_margin=np.array([True, False, True])), "own_margin"),
    (dict(own_margin=["0", "0", "0"]), "own_margin"),
    (dict(own_margin=0.01, method="thesis", radius=0.0), "own_margin"),  # the printed method: no radii
    (dict(own_margin=[0.0, 0.0, 0.01], method="thesis", radius=0.0), "own_margin"),
    (dict(own_time_shift=np.nan), "own_time_shift"),
    (dict(own_time_shift=np.inf), "own_time_shift"),
    (dict(own_time_shift=-0.1), "own_time_shift"),
    (dict(own_time_shift=True), "own_time_shift"),
    (dict(own_time_shift="0.5"), "own_time_shift"),
    (dict(own_time_shift=1j), "own_time_shift"),
    (dict(own_time_shift=np.array([0.1, 0.1])), "own_time_shift"),      # one per robot: 3 here
    (dict(own_time_shift=np.zeros((3, 1))), "own_time_shift"),
    (dict(own_time_shift=[0.0, np.nan, 0.0]), "own_time_shift"),
    (dict(own_time_shift=np.array([0.0, np.inf, 0.0])), "own_time_shift"),
    (dict(own_time_shift=[0.0, -1e-3, 0.0]), "own_time_shift"),
    (dict(own_time_shift=np.array([True, False, True])), "own_time_shift"),
    (dict(own_time_shift=["0", "0", "0"]), "own_time_shift"),
    (dict(own_time_shift=0.2, method="thesis", radius=0.0), "own_time_shift"),  # the printed method: sets at mu
    (dict(own_time_shift=[0.0, 0.3, 0.0], method="thesis", radius=0.0), "own_time_shift"),
    (dict(method="gradient"), "method"),
    (dict(tol=0.0), "tol"),
    (dict(max_iter=0), "max_iter"),
    (dict(max_iter=2.5), "max_iter"),
])
def test_bad_input_raises_value_error_naming_the_argument(kwargs, name):
    args = dict(poses=np.zeros((3, 3)) + np.arange(3)[:, None], commands=np.zeros((3, 2)),
                v_max=VM, w_max=WM, radius=0.05, horizon=H)
    args.update(kwargs)
    poses, commands = args.pop("poses"), args.pop("commands")
    for fn in (safe_times, safe_times_detailed):
        with pytest.raises(ValueError, match=name):
            fn(poses, commands, **args)


def test_keywords_are_required():
    with pytest.raises(TypeError):
        safe_times(np.zeros((1, 3)), np.zeros((1, 2)), VM, WM, 0.05, H)


# ------------------------------------------------------------------------ benchmark


def test_benchmark_quick_mode_runs(capsys):
    with script("benchmarks/bench_safetime.py") as mod:
        rows = mod.main(["--quick"])
    out = capsys.readouterr().out
    assert "certified ms" in out and "t(1000) / t(100)" in out
    assert {r["n"] for r in rows} >= {1, 6, 100, 1000}
    assert all(r["cert"] > 0 for r in rows)
    assert all(0.0 <= r["unsafe"] <= 1.0 for r in rows if "unsafe" in r)
    mixed = [r for r in rows if r["label"] == "per-robot limits"]
    assert "per-robot limits" in out and len(mixed) == 1 and mixed[0]["n"] == 1000
    assert mixed[0]["scalar"] > 0 and mixed[0]["limited"] > 0.5
    assert mod.main(["--quick", "--mixed"])[0]["cert"] > 0
    plan = [r for r in rows if r["label"] == "plans"]
    assert "plans (issue 15)" in out and len(plan) == 1 and plan[0]["k"] == 8 and plan[0]["cert"] > 0
    assert mod.main(["--quick", "--plan", "2"])[0]["k"] == 2


def test_wall_radius_thickens_the_walls_only():
    """Walls are capsules of half thickness wall_radius: alone with walls, a robot's safe
    time with wall_radius w equals its safe time with margin w; robot pairs ignore it; and
    the thick wall is never entered before the safe time (exact distance, dense grid)."""
    rng = np.random.default_rng(21)
    poses, cmds, radii, segs = random_scene(rng, 12, 1.5, 6)
    w = 0.03
    for i in range(4):  # one robot alone: only walls limit it
        one = dict(radius=radii[i:i + 1], walls=segs, **KW)
        thick = safe_times(poses[i:i + 1], cmds[i:i + 1], wall_radius=w, **one)
        grown = safe_times(poses[i:i + 1], cmds[i:i + 1], margin=w, **one)
        assert thick[0] == grown[0]
    no_walls = safe_times(poses, cmds, radius=radii, wall_radius=w, **KW)
    assert np.array_equal(no_walls, safe_times(poses, cmds, radius=radii, **KW))
    rep = safe_times_detailed(poses, cmds, radius=radii, walls=segs, wall_radius=w, **KW)
    thin = safe_times_detailed(poses, cmds, radius=radii, walls=segs, **KW)
    assert np.all(rep.times <= thin.times) and np.any(rep.times < thin.times)
    mus = np.arange(0.0, H + 1e-4, 1e-4)
    for i in range(len(poses)):
        for k in range(len(segs)):
            g = wall_gap(poses[i], cmds[i], segs[k], radii[i] + w, mus)
            assert np.all(g[mus < rep.times[i]] > -1e-9), (i, k)


def test_robot_exactly_on_a_wall_end_with_zero_clearance_is_at_contact():
    """Found by hypothesis: a stationary point robot exactly at a segment's end point, zero
    radius and margin. Its distance is computed as ~1e-17, and the prefilter once pruned the
    wall as never reached (safe time = horizon); it must use the march's slack: 0."""
    pose = np.array([[0.0, 0.0, 0.0]])
    seg = np.array([[[0.0, 0.08300952712455906], [0.0, 0.0]]])
    rep = safe_times_detailed(pose, np.zeros((1, 2)), radius=0.0, walls=seg, **KW)
    assert rep.times[0] == 0.0 and rep.limiter[0] == -2 and rep.wall[0] == 0


# ------------------------------------------------------------------------- own margin


def _own_margin_scenes(rng):
    """Scenes for the own-margin tests: (poses, commands or plans, kwargs) with walls,
    margins, thick walls, mixed limits, plans of 1-6 arcs, the all-pairs and the tree paths
    of both backends (n up to 120) and batched scenes."""
    for n, side, walls in ((1, 1.0, 3), (2, 0.3, 2), (5, 0.9, 3), (9, 1.2, 4), (70, 4.0, 4), (120, 6.0, 6)):
        for rep in range(3):
            poses, cmds, radii, segs = random_scene(rng, n, side=side, walls=walls)
            kw = dict(radius=radii, walls=segs, margin=(0.0, 0.004, 0.02)[rep], wall_radius=(0.0, 0.01, 0.0)[rep],
                      **KW)
            if rep == 1:
                vm, wm, _ = _mixed_limits(rng, n)
                kw.update(v_max=vm, w_max=wm)
            yield poses, cmds, kw
            k = int(rng.integers(1, 7))
            d = rng.choice([0.0, 0.02, 0.4, 1.5], (n, k)) * rng.uniform(0.5, 1.0, (n, k))
            d[rng.random((n, k)) < 0.15] = np.inf
            plans = np.concatenate((cmds[:, None, :] * rng.uniform(-1, 1, (n, k, 2)), d[..., None]), axis=-1)
            yield poses, plans, kw
            if n % 2 == 0 and n >= 70:  # two scenes of n / 2 (a vector env's batch)
                yield poses, cmds, {**kw, "scene_size": n // 2}


def _assert_same_report_bits(a, b):
    for f in ("times", "limiter", "wall", "limiter_axes", "limiter_disc"):
        np.testing.assert_array_equal(getattr(b, f), getattr(a, f), err_msg=f)
    assert (a.method, a.n_pairs, a.n_iterations) == (b.method, b.n_pairs, b.n_iterations)


def test_zero_own_margin_gives_the_default_results_bit_for_bit():
    """own_margin=0 (float, int, all-zero array, the unchecked path): every output of the
    default call, exactly, report included, with walls, plans, mixed limits, scenes (on
    each backend: the fixture)."""
    rng = np.random.default_rng(51)
    limited = 0
    for poses, commands, kw in _own_margin_scenes(rng):
        n = len(poses)
        default = safe_times_detailed(poses, commands, **kw)
        limited += int(np.sum(default.limiter != -1))
        for zero in (0.0, 0, np.zeros(n), [0.0] * n):
            _assert_same_report_bits(default, safe_times_detailed(poses, commands, own_margin=zero, **kw))
            assert np.array_equal(safe_times(poses, commands, own_margin=zero, **kw), default.times)
        if commands.ndim == 2:  # the shield's unchecked path takes (N, 2) commands
            _assert_same_report_bits(default, safe_times_detailed(poses, commands, own_margin=np.zeros(n),
                                                                  check=False, **kw))
    assert limited > 100  # the scenes do bind (robots and walls)


@pytest.mark.parametrize("name,seed,span", [("own_margin", 52, (0.005, 0.05)), ("own_time_shift", 62, (0.05, 0.6))])
def test_own_margin_and_time_shift_are_one_sided_and_only_make_a_robot_earlier(name, seed, span):
    """own_margin (robot i's contact distances grow) and own_time_shift (the neighbours'
    sets are taken later) act on robot i's safe time only: the others' safe times and
    limiters are exactly the default ones; robot i's is not later, and earlier where
    something limits it; a scalar is every robot's value, no later than the default."""
    rng = np.random.default_rng(seed)
    earlier = 0
    for poses, commands, kw in _own_margin_scenes(rng):
        n = len(poses)
        default = safe_times_detailed(poses, commands, **kw)
        i = int(rng.integers(n))
        own = np.zeros(n)
        own[i] = rng.uniform(*span)
        got = safe_times_detailed(poses, commands, **{name: own}, **kw)
        others = np.arange(n) != i
        assert np.array_equal(got.times[others], default.times[others])
        assert np.array_equal(got.limiter[others], default.limiter[others])
        assert got.times[i] <= default.times[i]
        earlier += bool(got.times[i] < default.times[i])
        scalar = safe_times(poses, commands, **{name: float(own[i])}, **kw)
        assert np.all(scalar <= default.times) and scalar[i] == got.times[i]
    assert earlier > 20


def test_thesis_method_takes_a_zero_own_margin():
    rng = np.random.default_rng(53)
    poses, cmds, _, _ = random_scene(rng, 6)
    kw = dict(radius=0.0, horizon=H, method="thesis", v_max=VM, w_max=WM)
    base = safe_times_detailed(poses, cmds, **kw)
    for zero in (0.0, np.zeros(6)):
        _assert_same_report_bits(base, safe_times_detailed(poses, cmds, own_margin=zero, **kw))


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_own_wall_margin_replaces_own_margin_for_the_walls_only(backend):
    rng = np.random.default_rng(5)
    walls = np.array([[[0.0, 0.0], [2.0, 0.0]], [[0.0, 2.0], [2.0, 2.0]], [[0.0, 0.0], [0.0, 2.0]]])
    for _ in range(20):
        n = int(rng.integers(1, 7))
        poses = np.c_[rng.uniform(0.2, 1.8, (n, 2)), rng.uniform(-np.pi, np.pi, n)]
        commands = rng.uniform(-0.25, 0.25, (n, 2)) * [1.0, 20.0]
        own, own_wall = rng.uniform(0, 0.1, n), rng.uniform(0, 0.1, n)
        kw = dict(v_max=0.25, w_max=6.0, radius=0.05, horizon=2.0, backend=backend)
        both = safe_times(poses, commands, walls=walls, own_margin=own, own_wall_margin=own_wall, **kw)
        # without walls only own_margin counts; a lone robot meets only walls: own_wall_margin
        assert np.array_equal(safe_times(poses, commands, own_margin=own, own_wall_margin=own_wall, **kw),
                              safe_times(poses, commands, own_margin=own, **kw))
        assert np.array_equal(
            safe_times(poses[:1], commands[:1], walls=walls, own_margin=own[:1], own_wall_margin=own_wall[:1], **kw),
            safe_times(poses[:1], commands[:1], walls=walls, own_margin=own_wall[:1], **kw))
        # the minimum of the two problems, each with its own margin
        robots = safe_times(poses, commands, own_margin=own, **kw)
        alone = np.array([safe_times(poses[i:i + 1], commands[i:i + 1], walls=walls, own_margin=own_wall[i], **kw)[0]
                          for i in range(n)])
        assert np.allclose(both, np.minimum(robots, alone), rtol=0, atol=1e-12)
        # None: the walls take own_margin
        assert np.array_equal(safe_times(poses, commands, walls=walls, own_margin=own, own_wall_margin=None, **kw),
                              safe_times(poses, commands, walls=walls, own_margin=own, own_wall_margin=own, **kw))
    with pytest.raises(ValueError, match="own_wall_margin"):
        safe_times(poses, commands, walls=walls, own_wall_margin=-1.0, **kw)


# ---------------------------------------------------------------------- own time shift


def test_zero_own_time_shift_gives_the_default_results_bit_for_bit():
    """own_time_shift=0 (float, int, all-zero array, the unchecked path), also next to own
    margins: every output of the default call, exactly, report included, with walls, plans,
    mixed limits, scenes, the all-pairs and the tree paths (on each backend: the fixture)."""
    rng = np.random.default_rng(61)
    limited = 0
    for poses, commands, kw in _own_margin_scenes(rng):
        n = len(poses)
        if rng.random() < 0.5:
            kw = {**kw, "own_margin": rng.uniform(0.0, 0.05, n)}
        default = safe_times_detailed(poses, commands, **kw)
        limited += int(np.sum(default.limiter != -1))
        for zero in (0.0, 0, np.zeros(n), [0.0] * n):
            _assert_same_report_bits(default, safe_times_detailed(poses, commands, own_time_shift=zero, **kw))
            assert np.array_equal(safe_times(poses, commands, own_time_shift=zero, **kw), default.times)
        if commands.ndim == 2:  # the shield's unchecked path
            _assert_same_report_bits(default, safe_times_detailed(poses, commands, own_time_shift=np.zeros(n),
                                                                  check=False, **kw))
    assert limited > 100  # the scenes do bind (robots and walls)



def test_own_time_shift_of_a_stationary_pair_is_the_disc_bound_moved_by_the_shift(backend):
    """Two stationary robots d apart: robot 0's safe time with shift T is the time robot 1's
    disc, at mu + T, needs to reach it, (d - 2r) / v_max - T (to the march's tolerance), and
    exactly 0 once the shifted disc covers it at the start (T >= (d - 2r) / v_max); robot 1's
    is unchanged (one-sided); the report's disc is the limiting set's at times + T, i.e.
    about d - 2r; walls are unaffected."""
    d, r = 0.6, 0.05
    poses = np.array([[0.0, 0.0, 0.0], [d, 0.0, np.pi / 2]])
    reach = (d - 2 * r) / VM
    base = safe_times(poses, np.zeros((2, 2)), radius=r, **KW)
    for T in (0.0, 0.1, 0.5, 1.2, reach - 1e-3, reach, reach + 1e-3, 2.5, 10.0):
        rep = safe_times_detailed(poses, np.zeros((2, 2)), radius=r, own_time_shift=[T, 0.0], **KW)
        want = max(reach - T, 0.0)
        assert rep.times[0] <= want + 1e-12
        assert rep.times[0] == pytest.approx(min(want, H), abs=1e-5)
        if want == 0.0:
            assert rep.times[0] == 0.0 and rep.limiter[0] == 1
            assert rep.limiter_disc[0] == pytest.approx(VM * T)
        elif want < H:
            assert rep.limiter[0] == 1 and rep.limiter_disc[0] == pytest.approx(d - 2 * r, abs=1e-5)
        assert rep.times[1] == base[1]
    walls = np.array([[[-0.3, -1.0], [-0.3, 1.0]]])
    one = dict(radius=r, walls=walls, **KW)
    cmd = np.array([[-0.2, 0.3]])
    alone = safe_times_detailed(poses[:1], cmd, **one)
    assert alone.limiter[0] == -2
    _assert_same_report_bits(alone, safe_times_detailed(poses[:1], cmd, own_time_shift=0.7, **one))


def test_thesis_method_takes_a_zero_own_time_shift():
    rng = np.random.default_rng(63)
    poses, cmds, _, _ = random_scene(rng, 6)
    kw = dict(radius=0.0, horizon=H, method="thesis", v_max=VM, w_max=WM)
    base = safe_times_detailed(poses, cmds, **kw)
    for zero in (0.0, np.zeros(6)):
        _assert_same_report_bits(base, safe_times_detailed(poses, cmds, own_time_shift=zero, **kw))
