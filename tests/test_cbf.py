"""The barrier-certificate filter keeps robots apart in sampled-data closed loop (E7, E8).

Ground truth is a small kinematic simulator written here: every host period each robot
runs its command as the exact unicycle arc (``unicycle.arc_positions``) for dt = 0.2 s,
checked at sub-steps of 0.02 s; a collision is a centre distance below ``r_i + r_j`` (or
below ``r_i`` from a wall segment) at any sub-step.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import qpsolvers
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import sparse

from safetime_env.unicycle import arc_pose, arc_positions, chord
from safetime_env.wrappers import cbf
from safetime_env.wrappers.cbf import BarrierParams, FilterReport, barrier_filter

from geometry import segment_distance

V, W, DT, SUB = 0.254, 2.0 * np.pi, 0.2, 10
MU = DT * np.arange(1, SUB + 1) / SUB
R = 0.05
LIMITS = np.array([V, W])


@pytest.fixture(autouse=True, params=["numba", "numpy"])
def qp_backend(request, monkeypatch):
    """Every test here runs on the compiled filter and on the NumPy one."""
    monkeypatch.setattr(cbf, "_JIT_FILTER", None if request.param == "numba" else False)
    return request.param


def box_walls(side_x, side_y=None):
    side_y = side_x if side_y is None else side_y
    c = np.array([[0, 0], [side_x, 0], [side_x, side_y], [0, side_y]], float)
    return np.stack([c, np.roll(c, -1, axis=0)], axis=1)


def sim_step(poses, commands, radii, walls, moving):
    """One host period; returns new poses, per-pair min gap (N, N), per-robot wall gap (N,)."""
    c = np.where(moving[:, None], commands, 0.0)
    pos = arc_positions(poses, c, MU)  # (N, K, 2)
    diff = pos[:, None] - pos[None]
    gap = np.hypot(diff[..., 0], diff[..., 1]).min(-1) - (radii[:, None] + radii[None])
    np.fill_diagonal(gap, np.inf)
    wgap = segment_distance(pos, walls).min(axis=(1, 2)) - radii if len(walls) else np.full(len(poses), np.inf)
    new = arc_pose(poses, c, DT)
    new[:, 2] = (new[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return new, gap, wgap


def go_to(poses, goals, l=0.05, k=1.5, vm=V, wm=W):
    """Look-ahead position controller towards goals (the nominal, unaware of others);
    ``vm``, ``wm``: scalar or per-robot limits."""
    e = np.c_[np.cos(poses[:, 2]), np.sin(poses[:, 2])]
    u = k * (goals - (poses[:, :2] + l * e))
    u *= np.minimum(1.0, vm / np.maximum(np.hypot(u[:, 0], u[:, 1]), 1e-12))[:, None]
    v = np.sum(u * e, 1)
    w = (-u[:, 0] * e[:, 1] + u[:, 1] * e[:, 0]) / l
    return np.c_[np.clip(v, -vm, vm), np.clip(w, -wm, wm)]


def random_start(rng, n, side, min_gap=0.3):
    pts = []
    while len(pts) < n:
        q = rng.uniform(0.25, side - 0.25, 2)
        if all(np.hypot(*(q - p)) > min_gap for p in pts):
            pts.append(q)
    return np.c_[np.array(pts), rng.uniform(-np.pi, np.pi, n)]


def run(poses, goals_fn, steps, walls, *, filt=True, moving=None, params=BarrierParams(), rng=None):
    """Closed loop; returns min pair gap, min wall gap, min gap to non-moving robots, #failed."""
    n = len(poses)
    radii = np.full(n, R)
    moving = np.ones(n, bool) if moving is None else moving
    min_pair = min_wall = min_stopped = np.inf
    failed = 0
    goals = goals_fn(poses, None)
    for _ in range(steps):
        commands = go_to(poses, goals)
        if filt:
            commands, report = barrier_filter(poses, commands, radii=radii, walls=walls, v_max=V,
                                              w_max=W, dt=DT, params=params)
            failed += int(report.failed.sum())
            assert np.all(np.abs(commands) <= LIMITS * (1 + 1e-12))
        poses, gap, wgap = sim_step(poses, commands, radii, walls, moving)
        min_pair = min(min_pair, gap.min())
        min_wall = min(min_wall, wgap.min())
        if (~moving).any():
            min_stopped = min(min_stopped, gap[~moving].min())
        goals = goals_fn(poses, goals)
    return min_pair, min_wall, min_stopped, failed


def random_goals(rng, side):
    def fn(poses, goals):
        if goals is None:
            return rng.uniform(0.2, side - 0.2, (len(poses), 2))
        e = np.c_[np.cos(poses[:, 2]), np.sin(poses[:, 2])]
        near = np.hypot(*(poses[:, :2] + 0.05 * e - goals).T) < 0.05
        goals = goals.copy()
        goals[near] = rng.uniform(0.2, side - 0.2, (int(near.sum()), 2))
        return goals
    return fn


def antipodal(n, centre, radius):
    ang = 2 * np.pi * np.arange(n) / n
    start = centre + radius * np.c_[np.cos(ang), np.sin(ang)]
    return np.c_[start, ang + np.pi], centre - radius * np.c_[np.cos(ang), np.sin(ang)]


# ------------------------------------------------------------------ closed-loop safety


@pytest.mark.parametrize("n,side", [(8, 2.0), (20, 3.0)])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_goals_never_collide_and_unfiltered_do(n, side, seed):
    walls = box_walls(side)
    poses = random_start(np.random.default_rng(seed), n, side)
    pair, wall, _, failed = run(poses, random_goals(np.random.default_rng(100 + seed), side), 300, walls)
    assert pair >= BarrierParams().safety_margin - 1e-9 and wall >= BarrierParams().wall_margin - 1e-9
    assert failed == 0  # a safe state always has a feasible (at worst: stop) command
    raw_pair, _, _, _ = run(poses, random_goals(np.random.default_rng(100 + seed), side), 300, walls, filt=False)
    assert raw_pair < 0.0  # the hazard is real: the same nominal commands collide


@pytest.mark.parametrize("n", [2, 4, 20])
def test_head_on_crossing_and_crowd_swaps(n):
    """Antipodal swaps: head-on (2), crossing (4), a crowd of 20 through one point."""
    walls = box_walls(3.0)
    poses, goals = antipodal(n, np.array([1.5, 1.5]), 1.2)
    goals_fn = lambda p, g: goals  # noqa: E731
    pair, wall, _, failed = run(poses, goals_fn, 250, walls)
    assert pair >= BarrierParams().safety_margin - 1e-9 and wall >= 0 and failed == 0
    raw_pair, *_ = run(poses, goals_fn, 250, walls, filt=False)
    assert raw_pair < 0.0


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_secretly_stopped_robots_are_never_hit(seed):
    """The host commands every robot, but 6 of 20 stay put (they lost their packets and
    their safe time ran out; the host does not know, E7). The others drive straight at
    them. Split constraints: each moving robot's own half keeps h >= 0."""
    rng = np.random.default_rng(seed)
    side = 3.0
    walls = box_walls(side)
    poses = random_start(rng, 20, side)
    moving = np.ones(20, bool)
    moving[:6] = False
    targets = rng.integers(0, 6, 20)

    def at_stopped(p, g):  # aim at a stopped robot's centre (through it)
        return p[targets, :2] + 0.0

    pair, wall, stopped, failed = run(poses, at_stopped, 300, walls, moving=moving)
    assert stopped >= BarrierParams().safety_margin - 1e-9
    assert pair >= BarrierParams().safety_margin - 1e-9 and wall >= 0 and failed == 0
    _, _, raw_stopped, _ = run(poses, at_stopped, 300, walls, moving=moving, filt=False)
    assert raw_stopped < 0.0


def test_zero_margins_still_clear_exactly():
    """With no margins the only slack left is the argument itself: gaps stay >= 0."""
    params = BarrierParams(safety_margin=0.0, wall_margin=0.0, gamma=5.0)
    walls = box_walls(2.0)
    poses = random_start(np.random.default_rng(7), 12, 2.0)
    pair, wall, _, failed = run(poses, random_goals(np.random.default_rng(8), 2.0), 300, walls, params=params)
    assert pair >= -1e-9 and wall >= -1e-9 and failed == 0


# ------------------------------------------------------- the one-period argument, exactly


def _pair_batch(rng, k):
    """k random two-robot states near contact (h >= 0), random nominal commands."""
    params = BarrierParams()
    d_pair = float(params.pair_distance(R, R))
    dist = d_pair + rng.uniform(0.0, 0.12, k) ** 2 / 0.12
    ang = rng.uniform(-np.pi, np.pi, k)
    poses = np.zeros((k, 2, 3))
    poses[:, :, 2] = rng.uniform(-np.pi, np.pi, (k, 2))
    # Place look-ahead points at the chosen distance, then back out the centres.
    p_i = np.zeros((k, 2))
    p_j = p_i - dist[:, None] * np.c_[np.cos(ang), np.sin(ang)]
    for r_, p_ in ((0, p_i), (1, p_j)):
        e = np.stack((np.cos(poses[:, r_, 2]), np.sin(poses[:, r_, 2])), -1)
        poses[:, r_, :2] = p_ - params.lookahead * e
    commands = rng.uniform(-1, 1, (k, 2, 2)) * LIMITS
    return poses, commands, d_pair


def _lookahead_path(poses, commands, l, taus):
    dx, dy, dphi = chord(poses[..., None, 2], commands[..., None, 0], commands[..., None, 1], taus)
    x = poses[..., None, 0] + dx + l * np.cos(poses[..., None, 2] + dphi)
    y = poses[..., None, 1] + dy + l * np.sin(poses[..., None, 2] + dphi)
    return np.stack((x, y), -1)


def _check_one_period(params, k=3000, seed=0):
    """Worst ``h(tau) - (1 - gamma tau sigma') h(0)`` over a batch, both moving and j stopped.

    The k two-robot problems are laid out 10 m apart and filtered in ONE vectorized call.
    """
    rng = np.random.default_rng(seed)
    poses, commands, d_pair = _pair_batch(rng, k)
    shifted = poses.copy()
    shifted[:, :, 0] += 10.0 * np.arange(k)[:, None]
    filtered, _ = barrier_filter(shifted.reshape(-1, 3), commands.reshape(-1, 2), radii=R, walls=None,
                                 v_max=V, w_max=W, dt=DT, params=params)
    filtered = filtered.reshape(k, 2, 2)
    taus = np.linspace(0.0, DT, 41)
    path = _lookahead_path(poses, filtered, params.lookahead, taus)  # (k, 2, T, 2)
    still = np.repeat(path[:, 1, :1], len(taus), axis=1)
    h0 = np.sum((path[:, 0, 0] - path[:, 1, 0]) ** 2, -1) - d_pair**2
    both = np.sum((path[:, 0] - path[:, 1]) ** 2, -1) - d_pair**2
    alone = np.sum((path[:, 0] - still) ** 2, -1) - d_pair**2
    worst_both = np.min(both - (1 - params.gamma * taus) * h0[:, None])
    worst_alone = np.min(alone - (1 - 0.5 * params.gamma * taus) * h0[:, None])
    return worst_both, worst_alone


def test_one_period_bound_holds_between_samples():
    """h(t_k + tau) >= (1 - gamma tau) h(t_k) for all tau in [0, dt] (both robots run their
    filtered arcs) and >= (1 - gamma tau / 2) h(t_k) when j secretly stops."""
    for gamma in (1.0, 2.5, 5.0):
        worst_both, worst_alone = _check_one_period(BarrierParams(gamma=gamma), k=3000, seed=int(gamma))
        assert worst_both >= -1e-12 and worst_alone >= -1e-12


def test_continuous_time_condition_alone_is_not_enough(monkeypatch):
    """The same check with the arc terms removed (the plain continuous CBF condition
    evaluated at the sample) fails: held arcs break it within the period."""
    monkeypatch.setattr(cbf, "_arc_terms", lambda ne, nperp, l, v, w, dt, kappa: (1.0, np.zeros_like(ne)))
    monkeypatch.setattr(cbf, "_JIT_FILTER", False)  # the patched terms live in the NumPy rows
    worst_both, worst_alone = _check_one_period(BarrierParams(), k=3000)
    assert min(worst_both, worst_alone) < -1e-6


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 10))
def test_output_respects_limits_and_one_period_safety(seed, n):
    rng = np.random.default_rng(seed)
    walls = box_walls(2.0)
    poses = random_start(rng, n, 2.0, min_gap=0.32)  # look-ahead points >= D apart
    nominal = rng.uniform(-2, 2, (n, 2)) * LIMITS  # also outside the limits
    out, rep = barrier_filter(poses, nominal, radii=R, walls=walls, v_max=V, w_max=W, dt=DT)
    assert np.all(np.abs(out[:, 0]) <= V) and np.all(np.abs(out[:, 1]) <= W)
    outside = np.any(np.abs(nominal) > LIMITS, axis=1)
    assert np.all(rep.active[outside])
    # One period later nothing is closer than allowed (exact arcs).
    _, gap, wgap = sim_step(poses, out, np.full(n, R), walls, np.ones(n, bool))
    assert np.all(rep.clearance >= 0) and not rep.failed.any()
    assert gap.min() >= BarrierParams().safety_margin - 1e-9
    assert wgap.min() >= BarrierParams().wall_margin - 1e-9


# ------------------------------------------------------------------ report and solvers


def test_inactive_filter_changes_nothing():
    rng = np.random.default_rng(3)
    grid = np.stack(np.meshgrid(np.arange(5), np.arange(4)), -1).reshape(-1, 2) * 1.0 + 1.0
    poses = np.c_[grid, rng.uniform(-np.pi, np.pi, len(grid))]
    nominal = rng.uniform(-1, 1, (len(grid), 2)) * LIMITS
    walls = box_walls(7.0, 6.0)
    for solver in cbf.SOLVERS:
        out, rep = barrier_filter(poses, nominal, radii=R, walls=walls, v_max=V, w_max=W, dt=DT,
                                  params=BarrierParams(solver=solver))
        assert np.array_equal(out, nominal)  # bit for bit
        assert not rep.active.any() and not rep.failed.any()
        assert np.all(rep.correction == 0.0) and rep.n_constraints == 0
        assert isinstance(rep, FilterReport) and np.all(np.isinf(rep.clearance))


def _crowd_states(seed, n=20, side=3.0, steps=120):
    """States of a filtered random-goal crowd: many active constraints."""
    rng = np.random.default_rng(seed)
    walls = box_walls(side)
    poses = random_start(rng, n, side)
    goals_fn = random_goals(rng, side)
    goals = goals_fn(poses, None)
    radii = np.full(n, R)
    out = []
    for _ in range(steps):
        nominal = go_to(poses, goals)
        out.append((poses.copy(), nominal))
        commands, _ = barrier_filter(poses, nominal, radii=radii, walls=walls, v_max=V, w_max=W, dt=DT)
        poses, _, _ = sim_step(poses, commands, radii, walls, np.ones(n, bool))
        goals = goals_fn(poses, goals)
    return out, walls


def test_active_set_agrees_with_osqp():
    """Same problems, two solvers: they agree, the hand-written one is no worse than OSQP
    (OSQP's answers are accepted up to a 1e-7 violation, which can buy it ~1e-6 of
    objective), and where OSQP fails (it stops the robot) the optimum is nearly a stop."""
    states, walls = _crowd_states(0)
    compared = close = osqp_failed = robots = 0
    for poses, nominal in states:
        a, ra = barrier_filter(poses, nominal, radii=R, walls=walls, v_max=V, w_max=W, dt=DT)
        o, ro = barrier_filter(poses, nominal, radii=R, walls=walls, v_max=V, w_max=W, dt=DT,
                               params=BarrierParams(solver="osqp"))
        assert not ra.failed.any()  # safe states: always feasible
        assert np.array_equal(ra.active | ro.failed, ro.active | ro.failed)
        ok = ~ro.failed & ra.active
        robots += int(ra.active.sum())
        osqp_failed += int(ro.failed.sum())
        xa, xo, x0 = a[ok] / LIMITS, o[ok] / LIMITS, nominal[ok] / LIMITS
        obj_a, obj_o = np.sum((xa - x0) ** 2, 1), np.sum((xo - x0) ** 2, 1)
        assert np.all(obj_a <= obj_o + 1e-5)
        # (a near tie between the two speed bands, point 8, may pick the other band's
        # optimum, as far from the nominal: compared by objective above, and counted here)
        close += int(np.sum(np.abs(xa - xo).max(1) < 1e-6))
        compared += int(ok.sum())
        assert np.all(np.abs(a[ro.failed] / LIMITS) < 0.05)
    assert compared > 500 and close >= 0.95 * compared and osqp_failed <= 0.05 * robots


@pytest.mark.parametrize("seed,n,side", [(2, 20, 3.0), (3, 4, np.sqrt(2.0)), (4, 100, np.sqrt(50.0))])
def test_compiled_filter_equals_numpy_bit_for_bit(monkeypatch, seed, n, side):
    """The numba filter (wrappers/_cbf_jit.py: assembly and QP in one pass) and the NumPy
    one build the same rows and pick the same candidate: identical filtered commands and
    reports on crowded states (many active rows, some solved at vertices); N = 100 takes
    the cKDTree path."""
    monkeypatch.setattr(cbf, "_JIT_FILTER", None)
    assert cbf._compiled_filter() is not None  # make test installs numba (the fast extra)
    states, walls = _crowd_states(seed, n=n, side=side, steps=60)
    compiled = [barrier_filter(p, nom, radii=R, walls=walls, v_max=V, w_max=W, dt=DT) for p, nom in states]
    monkeypatch.setattr(cbf, "_JIT_FILTER", False)  # force NumPy
    active = 0
    for (p, nom), (out_c, rep_c) in zip(states, compiled):
        out_n, rep_n = barrier_filter(p, nom, radii=R, walls=walls, v_max=V, w_max=W, dt=DT)
        assert np.array_equal(out_c, out_n)
        for field in ("failed", "active", "correction", "clearance"):
            assert np.array_equal(getattr(rep_c, field), getattr(rep_n, field)), field
        assert rep_c.n_constraints == rep_n.n_constraints
        active += int(rep_n.active.sum())
    assert active > 3 * n


def test_margins_grow_with_tracking_noise():
    p = BarrierParams()
    assert p.with_tracking_noise(0.0, 0.0) is p
    g = p.with_tracking_noise(0.002, 0.01, sigmas=4.0)
    e = 4.0 * (0.002 + p.lookahead * 0.01)
    assert g.safety_margin == pytest.approx(p.safety_margin + 2 * e)
    assert g.wall_margin == pytest.approx(p.wall_margin + e)
    assert (g.gamma, g.lookahead, g.solver) == (p.gamma, p.lookahead, p.solver)


def test_wall_radius_is_wall_margin_added():
    """A thick wall (capsule of half thickness w) keeps look-ahead points D_w + w away: the
    same filter as a wall margin grown by w, and it changes commands near the walls."""
    states, walls = _crowd_states(6, n=10, side=2.0, steps=40)
    w = 0.12  # goals lie 0.2 m from the walls: a wall this thick is in the way
    grown = dataclasses.replace(BarrierParams(), wall_margin=BarrierParams().wall_margin + w)
    changed = 0
    for poses, nom in states:
        a, ra = barrier_filter(poses, nom, radii=R, walls=walls, v_max=V, w_max=W, dt=DT, wall_radius=w)
        b, rb = barrier_filter(poses, nom, radii=R, walls=walls, v_max=V, w_max=W, dt=DT, params=grown)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
        c, _ = barrier_filter(poses, nom, radii=R, walls=walls, v_max=V, w_max=W, dt=DT)
        changed += int(np.any(a != c, axis=1).sum())
    assert changed > 0


def _reference(poses, nominal, walls, params):
    """Per-robot loops, rows written out from the docstring, solved by qpsolvers/OSQP in
    both speed bands (point 8), the solution closer to the nominal kept."""
    bands = [_reference_band(poses, nominal, walls, params, slow) for slow in (1.0, cbf._SLOW)]
    (x_f, fail_f), (x_s, fail_s) = bands
    x0 = nominal / LIMITS
    d_f = np.where(fail_f, np.inf, np.sum((x_f / LIMITS - x0) ** 2, 1))
    d_s = np.where(fail_s, np.inf, np.sum((x_s / LIMITS - x0) ** 2, 1))
    return np.where((d_s < d_f)[:, None], x_s, x_f), fail_f & fail_s


def _reference_band(poses, nominal, walls, params, slow):
    n = len(poses)
    l = params.lookahead
    s = params.point_speed(V, W)
    kappa = float(np.sinc(W * DT / np.pi))
    p = poses[:, :2] + l * np.c_[np.cos(poses[:, 2]), np.sin(poses[:, 2])]
    out = np.zeros((n, 2))
    failed = np.zeros(n, bool)
    for i in range(n):
        e = np.array([np.cos(poses[i, 2]), np.sin(poses[i, 2])])
        ep = np.array([-e[1], e[0]])
        barriers = []
        for j in range(n):
            if j != i:
                d = p[i] - p[j]
                big = 2 * R + 2 * l + params.safety_margin
                if np.linalg.norm(d) < big + 2 * s * DT:
                    barriers.append((d, np.dot(d, d) - big**2, 0.5))
        for w in walls:
            ab = w[1] - w[0]
            t = np.clip(np.dot(p[i] - w[0], ab) / np.dot(ab, ab), 0, 1)
            d = p[i] - (w[0] + t * ab)
            big = R + l + params.wall_margin
            if np.linalg.norm(d) < big + s * DT:
                barriers.append((d, np.dot(d, d) - big**2, 1.0))
        g_rows, h_rhs = [], []
        for d, h, share in barriers:
            nn = d / np.linalg.norm(d)
            ne, npp = nn @ e, nn @ ep
            c = (max(ne, 0) * l * W + abs(npp) * V * slow) * W * DT / 2
            rhs = -params.gamma * share * h / (2 * np.linalg.norm(d))
            for k_ in (1.0, kappa):
                for sgn in (1.0, -1.0):
                    # a . x >= rhs  <=>  -a . x <= -rhs
                    g_rows.append([-k_ * V * ne, -(k_ * l * W * npp - sgn * c)])
                    h_rhs.append(-rhs)
        x0 = nominal[i] / LIMITS
        box = np.array([slow, 1.0])
        g = np.array(g_rows) if g_rows else None
        hh = np.array(h_rhs) if h_rhs else None
        if g is not None and np.all(g @ x0 <= hh + 1e-13) and np.all(np.abs(x0) <= box):
            out[i] = nominal[i]
            continue
        if g is None:
            out[i] = np.clip(x0, -box, box) * LIMITS
            continue
        x = qpsolvers.solve_qp(sparse.identity(2, format="csc"), -x0, sparse.csc_matrix(g), hh,
                               lb=-box, ub=box, solver="osqp",
                               eps_abs=1e-10, eps_rel=1e-10, polishing=True, max_iter=50000)
        if x is None:
            failed[i] = True
        else:
            out[i] = x * LIMITS
    return out, failed


@pytest.mark.filterwarnings("ignore::PendingDeprecationWarning")
def test_vectorized_equals_per_robot_reference():
    states, walls = _crowd_states(1, steps=60)
    params = BarrierParams()
    checked = 0
    for poses, nominal in states[::6]:
        got, rep = barrier_filter(poses, nominal, radii=R, walls=walls, v_max=V, w_max=W, dt=DT)
        ref, ref_failed = _reference(poses, nominal, walls, params)
        ok = ~ref_failed
        np.testing.assert_allclose(got[ok] / LIMITS, ref[ok] / LIMITS, atol=1e-5)
        checked += int(ok.sum())
    assert checked >= 150


def test_squeezed_robot_is_not_frozen_and_keeps_clear():
    """Robot 1 is squeezed between two robots that face it, already inside its margin
    (h < 0 on both sides), and asked to turn. v1 stopped it for good (stop fallback); now it
    drives out of the squeeze along its heading while neither look-ahead distance shrinks
    and neither body gets closer."""
    params = BarrierParams()
    gap = 0.18  # look-ahead points 0.139 m apart (< D = 0.21); bodies 0.08 m apart
    poses = np.array([[-gap, 0.0, 0.0], [0.0, 0.0, np.pi / 2], [gap, 0.0, np.pi], [5.0, 5.0, 0.0]])
    nominal = np.array([[0.1, 0.0], [0.2, 1.0], [0.1, 0.0], [0.2, 0.5]])
    for solver in cbf.SOLVERS:
        out, rep = barrier_filter(poses, nominal, radii=R, walls=None, v_max=V, w_max=W, dt=DT,
                                  params=dataclasses.replace(params, solver=solver))
        assert not rep.failed.any() and rep.recovering[:3].all() and not rep.recovering[3]
        assert abs(out[1, 0]) > 0.5 * V  # it drives (sideways, along its heading)
        assert np.array_equal(out[3], nominal[3])
        taus = np.linspace(0.0, DT, 201)
        path = _lookahead_path(poses[:3], out[:3], params.lookahead, taus)  # (3, T, 2)
        for j in (0, 2):
            la = np.hypot(*(path[1] - path[j]).T)
            assert la.min() >= la[0] - 1e-12
        body = arc_positions(poses[:3], out[:3], taus)
        gaps = [np.hypot(*(body[1] - body[j]).T) for j in (0, 2)]
        assert min(g.min() - g[0] for g in gaps) >= -1e-12


def test_coincident_points_can_still_turn():
    """Two robots on the same spot (a contact, not a state the loop can reach): every
    approach is forbidden, so v = 0, but each may still turn in place."""
    poses = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    out, rep = barrier_filter(poses, np.full((2, 2), 0.1), radii=R, v_max=V, w_max=W, dt=DT)
    assert not rep.failed.any() and rep.recovering.all()
    assert np.all(out[:, 0] == 0.0)
    np.testing.assert_allclose(out[:, 1], 0.1, rtol=1e-15)


# ------------------------------------------- outside the safe set (E10: every collision-free state)


def close_states(rng, n, side, min_gap=1e-4, max_gap=0.08, p_wall=0.3):
    """A collision-free state of up to ``n`` robots in a square box: each robot is placed
    ``gap`` (log-uniform in [min_gap, max_gap]) from a robot already placed or from a wall,
    at a random heading, so most look-ahead points start inside a barrier (h < 0)."""
    walls = box_walls(side)
    pts: list[np.ndarray] = []
    for _ in range(50 * n):
        if len(pts) == n:
            break
        gap = np.exp(rng.uniform(np.log(min_gap), np.log(max_gap)))
        if pts and rng.random() > p_wall:
            ang = rng.uniform(-np.pi, np.pi)
            q = pts[rng.integers(len(pts))] + (2 * R + gap) * np.array([np.cos(ang), np.sin(ang)])
        else:
            q = rng.uniform(R + gap, side - R - gap, 2)
            k = rng.integers(4)
            q[k % 2] = R + gap if k < 2 else side - R - gap
        if np.min(np.minimum(q, side - q)) - R < 0.999 * min_gap:
            continue
        if pts and np.min(np.hypot(*(np.array(pts) - q).T)) - 2 * R < 0.999 * min_gap:
            continue
        pts.append(q)
    return np.c_[np.array(pts), rng.uniform(-np.pi, np.pi, len(pts))], walls


def body_gaps(poses, commands, walls, dt, moving, samples=200):
    """Smallest body gap (robot pairs, robot-wall) over one period of exact arcs, checked at
    ``samples`` instants, ``moving`` robots running ``commands``, the others stopped."""
    taus = dt * np.arange(1, samples + 1) / samples
    pos = arc_positions(poses, np.where(moving[:, None], commands, 0.0), taus)
    diff = pos[:, None] - pos[None]
    gap = np.hypot(diff[..., 0], diff[..., 1]).min(-1) - 2 * R
    np.fill_diagonal(gap, np.inf)
    return gap.min(), (segment_distance(pos, walls).min(axis=(1, 2)) - R).min()


DTS = (0.02, 0.05, 0.1, 0.2, 0.3, 0.4)  # every host period gamma = 2.5 allows up to 0.4 s


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 14), dt=st.sampled_from(DTS),
       noise=st.sampled_from([0.0, 0.002]))
def test_every_collision_free_state_keeps_bodies_clear(seed, n, dt, noise):
    """From any collision-free state, look-ahead points inside their barriers (h < 0)
    included, with bodies down to 1e-4 m apart and robots touching-close to walls, the
    filtered commands keep every body clear over the whole period (exact arcs, 200
    instants), whether all robots run them or a random half secretly stopped; the filter
    is feasible for every robot (no stop fallback). With ``noise`` the host sees poses off
    by up to 4 sigma and the margins grow for it."""
    rng = np.random.default_rng(seed)
    truth, walls = close_states(rng, n, 1.2, min_gap=1e-4 + 8 * noise)
    seen = truth.copy()
    seen[:, :2] += np.clip(rng.normal(0.0, noise, (len(truth), 2)), -4 * noise, 4 * noise)
    seen[:, 2] += np.clip(rng.normal(0.0, noise, len(truth)), -4 * noise, 4 * noise)
    nominal = rng.uniform(-1, 1, (len(truth), 2)) * LIMITS
    params = BarrierParams().with_tracking_noise(noise, noise, 4.0)
    out, rep = barrier_filter(seen, nominal, radii=R, walls=walls, v_max=V, w_max=W, dt=dt, params=params)
    assert not rep.failed.any()
    assert np.all(np.abs(out) <= LIMITS * (1 + 1e-12))
    for moving in (np.ones(len(truth), bool), rng.random(len(truth)) < 0.5):
        pair, wall = body_gaps(truth, out, walls, dt, moving)
        assert pair > 0.0 and wall > 0.0


def test_without_body_rows_the_same_states_collide(monkeypatch):
    """The same check with the body rows removed (only the look-ahead rates, as in v1):
    bodies touch from states outside the safe set, so the test above can fail."""
    original = cbf._recovery_rows

    def rates_only(bars, n, *args):
        rows, rhs, owner, recovering = original(bars, n, *args)
        return rows[:0], rhs[:0], owner[:0], recovering

    monkeypatch.setattr(cbf, "_recovery_rows", rates_only)
    monkeypatch.setattr(cbf, "_JIT_FILTER", False)  # the patched rows live in the NumPy path
    touched = 0
    for seed in range(60):
        rng = np.random.default_rng(seed)
        dt = float(rng.choice(DTS))
        poses, walls = close_states(rng, int(rng.integers(2, 14)), 1.2)
        nominal = rng.uniform(-1, 1, (len(poses), 2)) * LIMITS
        out, _ = barrier_filter(poses, nominal, radii=R, walls=walls, v_max=V, w_max=W, dt=dt)
        touched += min(body_gaps(poses, out, walls, dt, np.ones(len(poses), bool))) <= 0.0
    assert touched >= 5


def test_recovers_into_the_safe_set_when_it_can():
    """A robot whose look-ahead point is inside a wall's barrier, facing the wall and asked
    to drive on into it, gets the command closest to that which makes h recover at rate
    gamma over the whole period; it leaves h < 0 within a few periods of its own."""
    params = BarrierParams()
    walls = box_walls(2.0)
    d_w = float(params.wall_distance(R))
    pose = np.array([[1.0, R + 0.004, -np.pi / 2 + 0.3]])  # body 4 mm off the bottom wall
    gap = lambda p: segment_distance(p[:, :2] + params.lookahead * np.c_[np.cos(p[:, 2]), np.sin(p[:, 2])],  # noqa: E731
                                     walls).min() - d_w
    assert gap(pose) < 0
    for _ in range(12):
        out, rep = barrier_filter(pose, np.array([[V, 0.0]]), radii=R, walls=walls, v_max=V, w_max=W, dt=DT)
        if not rep.recovering[0]:
            break
        before = gap(pose)
        assert min(body_gaps(pose, out, walls, DT, np.ones(1, bool))[1:]) > 0.0
        pose = arc_pose(pose, out, DT)
        assert gap(pose) > before
    else:  # was `assert step < 12` after the loop, which range(12) always met
        pytest.fail("still recovering after 12 steps")
    assert gap(pose) >= -1e-9


@pytest.mark.parametrize("seed", range(4))
def test_compiled_filter_equals_numpy_outside_the_safe_set(monkeypatch, seed):
    """Both paths build the same body rows and solve the same two problems: identical
    commands and reports on states outside the safe set, at every host period."""
    rng = np.random.default_rng(100 + seed)
    for dt in DTS:
        poses, walls = close_states(rng, 12, 1.2)
        nominal = rng.uniform(-1, 1, (len(poses), 2)) * LIMITS
        results = []
        for jit in (None, False):
            monkeypatch.setattr(cbf, "_JIT_FILTER", jit)
            results.append(barrier_filter(poses, nominal, radii=R, walls=walls, v_max=V, w_max=W, dt=dt))
        (a, ra), (b, rb) = results
        assert ra.recovering.any() and np.array_equal(a, b)
        for field in ("active", "failed", "recovering", "clearance", "correction"):
            assert np.array_equal(getattr(ra, field), getattr(rb, field)), field
        assert ra.n_constraints == rb.n_constraints


# ---------------------------------------------------------------- mixed teams (per-robot limits)


def mixed_team(rng, n):
    """Per-robot v_max 0.15-0.3 m/s, w_max 3.5-7 rad/s, radii 0.04-0.07 m."""
    return rng.uniform(0.15, 0.3, n), rng.uniform(3.5, 7.0, n), rng.uniform(0.04, 0.07, n)


def mixed_close_states(rng, n, side, radii, min_gap=1e-4, max_gap=0.08, p_wall=0.3):
    """close_states for robots of radii ``radii`` (robot k placed k-th): collision-free,
    most look-ahead points inside a barrier. Returns poses and the radii of the placed."""
    walls = box_walls(side)
    pts, rs = [], []
    for _ in range(50 * n):
        if len(pts) == n:
            break
        r = radii[len(pts)]
        gap = np.exp(rng.uniform(np.log(min_gap), np.log(max_gap)))
        if pts and rng.random() > p_wall:
            k = rng.integers(len(pts))
            ang = rng.uniform(-np.pi, np.pi)
            q = pts[k] + (rs[k] + r + gap) * np.array([np.cos(ang), np.sin(ang)])
        else:
            q = rng.uniform(r + gap, side - r - gap, 2)
            k = rng.integers(4)
            q[k % 2] = r + gap if k < 2 else side - r - gap
        if np.min(np.minimum(q, side - q)) - r < 0.999 * min_gap:
            continue
        if pts and np.min(np.hypot(*(np.array(pts) - q).T) - np.array(rs) - r) < 0.999 * min_gap:
            continue
        pts.append(q)
        rs.append(r)
    return np.c_[np.array(pts), rng.uniform(-np.pi, np.pi, len(pts))], walls, np.array(rs)


def mixed_body_gaps(poses, commands, radii, walls, dt, moving, samples=200):
    """body_gaps with per-robot radii."""
    taus = dt * np.arange(1, samples + 1) / samples
    pos = arc_positions(poses, np.where(moving[:, None], commands, 0.0), taus)
    diff = pos[:, None] - pos[None]
    gap = np.hypot(diff[..., 0], diff[..., 1]).min(-1) - (radii[:, None] + radii[None])
    np.fill_diagonal(gap, np.inf)
    return gap.min(), (segment_distance(pos, walls).min(axis=2) - radii[:, None]).min()


def _mixed_crowd_states(seed, n=20, side=3.0, steps=60):
    """States of a filtered random-goal crowd of a mixed team (its own limits and radii)."""
    rng = np.random.default_rng(seed)
    vm, wm, radii = mixed_team(rng, n)
    walls = box_walls(side)
    poses = random_start(rng, n, side, min_gap=0.35)
    goals_fn = random_goals(rng, side)
    goals = goals_fn(poses, None)
    out = []
    for _ in range(steps):
        nominal = go_to(poses, goals, vm=vm, wm=wm)
        out.append((poses.copy(), nominal))
        commands, _ = barrier_filter(poses, nominal, radii=radii, walls=walls, v_max=vm, w_max=wm, dt=DT)
        poses, _, _ = sim_step(poses, commands, radii, walls, np.ones(n, bool))
        goals = goals_fn(poses, goals)
    return out, walls, (vm, wm, radii)


def test_filter_limits_as_arrays_of_the_scalar_give_the_scalar_results_bit_for_bit():
    """v_max, w_max as (N,) arrays filled with the scalar: the same commands and reports,
    exactly, inside and outside the safe set, both solvers, on both paths."""
    states, walls = _crowd_states(5, n=12, side=2.0, steps=40)
    cases = [(poses, nominal, walls, DT) for poses, nominal in states]
    rng = np.random.default_rng(6)
    for dt in (0.05, 0.35):
        poses, box = close_states(rng, 10, 1.2)
        cases.append((poses, rng.uniform(-1.2, 1.2, (len(poses), 2)) * LIMITS, box, dt))
    compared = 0
    for poses, nominal, w, dt in cases:
        n = len(poses)
        for solver in cbf.SOLVERS:
            kw = dict(radii=R, walls=w, dt=dt, params=BarrierParams(solver=solver, heading_error=0.01))
            a, ra = barrier_filter(poses, nominal, v_max=V, w_max=W, **kw)
            b, rb = barrier_filter(poses, nominal, v_max=np.full(n, V), w_max=np.full(n, W), **kw)
            assert np.array_equal(a, b)
            for field in ("active", "failed", "recovering", "clearance", "correction"):
                assert np.array_equal(getattr(ra, field), getattr(rb, field)), field
            assert ra.n_constraints == rb.n_constraints
            compared += int(ra.active.sum())
    assert compared > 50


def test_mixed_team_output_respects_each_robots_own_limits():
    rng = np.random.default_rng(7)
    n = 12
    vm, wm, radii = mixed_team(rng, n)
    poses = random_start(rng, n, 2.0, min_gap=0.35)
    nominal = rng.uniform(-2, 2, (n, 2)) * np.c_[vm, wm]  # also outside the limits
    out, rep = barrier_filter(poses, nominal, radii=radii, walls=box_walls(2.0), v_max=vm, w_max=wm, dt=DT)
    assert np.all(np.abs(out[:, 0]) <= vm) and np.all(np.abs(out[:, 1]) <= wm)
    outside = np.any(np.abs(nominal) > np.c_[vm, wm], axis=1)
    assert outside.any() and np.all(rep.active[outside])
    diff = (out - nominal) / np.c_[vm, wm]
    np.testing.assert_array_equal(rep.correction, np.hypot(diff[:, 0], diff[:, 1]))


@pytest.mark.parametrize("seed", [0, 1])
def test_mixed_team_random_goals_never_collide_and_unfiltered_do(seed):
    """A team of robots with their own limits and radii (each robot's box and rows its own):
    300 periods of random goals keep every margin; the same nominal commands collide."""
    rng = np.random.default_rng(seed)
    n, side = 16, 3.0
    vm, wm, radii = mixed_team(rng, n)
    walls = box_walls(side)
    start = random_start(rng, n, side, min_gap=0.35)
    for filt in (True, False):
        goals_fn = random_goals(np.random.default_rng(200 + seed), side)
        poses = start.copy()
        goals = goals_fn(poses, None)
        min_pair = min_wall = np.inf
        for _ in range(300):
            commands = go_to(poses, goals, vm=vm, wm=wm)
            if filt:
                commands, report = barrier_filter(poses, commands, radii=radii, walls=walls, v_max=vm, w_max=wm,
                                                  dt=DT)
                assert not report.failed.any()
                assert np.all(np.abs(commands) <= np.c_[vm, wm] * (1 + 1e-12))
            poses, gap, wgap = sim_step(poses, commands, radii, walls, np.ones(n, bool))
            min_pair, min_wall = min(min_pair, gap.min()), min(min_wall, wgap.min())
            goals = goals_fn(poses, goals)
        if filt:
            assert min_pair >= BarrierParams().safety_margin - 1e-9
            assert min_wall >= BarrierParams().wall_margin - 1e-9
        else:
            assert min_pair < 0.0


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 14), dt=st.sampled_from(DTS))
def test_mixed_team_every_collision_free_state_keeps_bodies_clear(seed, n, dt):
    """test_every_collision_free_state_keeps_bodies_clear for a mixed team: from any
    collision-free state (h < 0 included) the filtered commands keep every body clear over
    the period, all robots moving or a random half secretly stopped."""
    rng = np.random.default_rng(seed)
    vm, wm, radii = mixed_team(rng, n)
    poses, walls, radii = mixed_close_states(rng, n, 1.2, radii)
    m = len(poses)
    vm, wm = vm[:m], wm[:m]
    nominal = rng.uniform(-1, 1, (m, 2)) * np.c_[vm, wm]
    out, rep = barrier_filter(poses, nominal, radii=radii, walls=walls, v_max=vm, w_max=wm, dt=dt)
    assert not rep.failed.any()
    assert np.all(np.abs(out) <= np.c_[vm, wm] * (1 + 1e-12))
    for moving in (np.ones(m, bool), rng.random(m) < 0.5):
        pair, wall = mixed_body_gaps(poses, out, radii, walls, dt, moving)
        assert pair > 0.0 and wall > 0.0


@pytest.mark.parametrize("seed", range(3))
def test_compiled_filter_equals_numpy_bit_for_bit_for_mixed_teams(monkeypatch, seed):
    """Per-robot limits and radii: the compiled and the NumPy filter build the same rows
    (each robot's own) and pick the same candidate, in a crowd and outside the safe set."""
    states, walls, (vm, wm, radii) = _mixed_crowd_states(10 + seed, n=20, side=3.0, steps=40)
    cases = [(p, nom, walls, vm, wm, radii, DT) for p, nom in states]
    rng = np.random.default_rng(20 + seed)
    for dt in DTS:
        v2, w2, r2 = mixed_team(rng, 12)
        poses, cwalls, r2 = mixed_close_states(rng, 12, 1.2, r2)
        m = len(poses)
        cases.append((poses, rng.uniform(-1, 1, (m, 2)) * np.c_[v2[:m], w2[:m]], cwalls, v2[:m], w2[:m], r2, dt))
    active = recovering = 0
    for poses, nominal, w, v_max, w_max, r, dt in cases:
        results = []
        for jit in (None, False):
            monkeypatch.setattr(cbf, "_JIT_FILTER", jit)
            results.append(barrier_filter(poses, nominal, radii=r, walls=w, v_max=v_max, w_max=w_max, dt=dt))
        (a, ra), (b, rb) = results
        assert np.array_equal(a, b)
        for field in ("active", "failed", "recovering", "clearance", "correction"):
            assert np.array_equal(getattr(ra, field), getattr(rb, field)), field
        assert ra.n_constraints == rb.n_constraints
        active += int(ra.active.sum())
        recovering += int(ra.recovering.sum())
    assert active > 50 and recovering > 10


# ------------------------------------------------------------------------ bad input


def _call(**kw):
    args = dict(poses=np.zeros((2, 3)) + [[0, 0, 0], [1, 0, 0]], commands=np.zeros((2, 2)), radii=R,
                walls=None, v_max=V, w_max=W, dt=DT)
    args.update(kw)
    poses, commands = args.pop("poses"), args.pop("commands")
    return barrier_filter(poses, commands, **args)


@pytest.mark.parametrize("kw,name", [
    (dict(poses=np.zeros((2, 2))), "poses"),
    (dict(poses=np.array([[0, 0, np.nan], [1, 0, 0]])), "poses"),
    (dict(commands=np.zeros((3, 2))), "commands"),
    (dict(commands=np.zeros((2, 3))), "commands"),
    (dict(radii=[0.05, -0.05]), "radii"),
    (dict(radii=[0.05, 0.05, 0.05]), "radii"),
    (dict(walls=np.zeros((2, 3))), "walls"),
    (dict(v_max=0.0), "v_max"),
    (dict(v_max="fast"), "v_max"),
    (dict(w_max=-1.0), "w_max"),
    (dict(v_max=[V, V, V]), "v_max"),                      # one per robot: 2 here
    (dict(v_max=[V, -V]), "v_max"),
    (dict(v_max=np.array([V, np.nan])), "v_max"),
    (dict(v_max=[True, True]), "v_max"),
    (dict(w_max=np.full((2, 1), W)), "w_max"),
    (dict(w_max=[W, 0.0]), "w_max"),
    (dict(dt=0.0), "dt"),
    (dict(params={"gamma": 1.0}), "params"),
    (dict(params=BarrierParams(gamma=6.0)), "gamma"),
    (dict(params=BarrierParams(neighbour_radius=0.1)), "neighbour_radius"),
    (dict(wall_radius=-0.01), "wall_radius"),
    (dict(wall_radius=float("nan")), "wall_radius"),
])
def test_bad_input_names_the_argument(kw, name):
    with pytest.raises(ValueError, match=name):
        _call(**kw)


@pytest.mark.parametrize("kw,name", [
    (dict(gamma=0.0), "gamma"), (dict(lookahead=-0.1), "lookahead"),
    (dict(safety_margin=-0.01), "safety_margin"), (dict(wall_margin=np.inf), "wall_margin"),
    (dict(neighbour_radius=-1.0), "neighbour_radius"), (dict(solver="cvxopt"), "solver"),
    (dict(gamma="2"), "gamma"), (dict(lookahead=None), "lookahead"),
])
def test_params_are_validated(kw, name):
    with pytest.raises(ValueError, match=name):
        BarrierParams(**kw)


def test_params_from_dict_rejects_unknown_keys():
    assert BarrierParams.from_dict({"gamma": 2.0}) == BarrierParams(gamma=2.0)
    with pytest.raises(ValueError, match="gama"):
        BarrierParams.from_dict({"gama": 2.0})
    with pytest.raises(dataclasses.FrozenInstanceError):
        BarrierParams().gamma = 1.0  # type: ignore[misc]


def test_larger_neighbour_radius_is_accepted_and_changes_nothing_far():
    poses = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, np.pi]])
    nominal = np.array([[V, 0.0], [V, 0.0]])
    out, rep = _call(poses=poses, commands=nominal, params=BarrierParams(neighbour_radius=10.0))
    assert np.array_equal(out, nominal) and rep.n_constraints == 2


def test_empty_team():
    out, rep = barrier_filter(np.zeros((0, 3)), np.zeros((0, 2)), radii=R, walls=box_walls(1.0),
                              v_max=V, w_max=W, dt=DT)
    assert out.shape == (0, 2) and rep.active.shape == (0,) and rep.n_constraints == 0


# ------------------------------------------- with packet loss and safe times (Theorem 3)


def _lossy_run(seed, n, steps, fallback):
    """Random-goal robots behind a lossy link. A robot that misses packet k+1 runs its
    last command until max(t_(k+1), t_k + s_k), s_k the safe time sent with it, and stops at
    the sub-step at or before that (E9). The host sees poses only (E7): it filters and
    computes safe times as if every packet arrived."""
    from safetime_env.safetime import safe_times

    rng = np.random.default_rng(seed)
    side = 2.5
    walls = box_walls(side)
    radii = np.full(n, R)
    poses = random_start(rng, n, side)
    goals_fn = random_goals(rng, side)
    goals = goals_fn(poses, None)
    last_cmd = np.zeros((n, 2))
    deadline = np.zeros(n)  # time until which the last received command may run
    bad = np.zeros(n, bool)  # Gilbert-Elliott burst state
    h = DT / SUB
    min_gap = min_wall = np.inf
    open_loop_steps = 0
    for k in range(steps):
        t_k = k * DT
        commands, _ = barrier_filter(poses, go_to(poses, goals), radii=radii, walls=walls, v_max=V,
                                     w_max=W, dt=DT)
        if fallback == "safe_time":
            s = safe_times(poses, commands, v_max=V, w_max=W, radius=radii, horizon=2.0, walls=walls)
        else:
            s = np.full(n, np.inf)
        bad = np.where(bad, rng.random(n) < 0.8, rng.random(n) < 0.1)  # bursts of ~5 periods
        got = ~bad
        last_cmd[got] = commands[got]
        deadline[got] = t_k + np.maximum(DT, s[got])
        open_loop_steps += int((~got).sum())
        for j in range(SUB):
            move = (t_k + (j + 1) * h <= deadline + 1e-12)[:, None]
            poses = arc_pose(poses, np.where(move, last_cmd, 0.0), h)
            diff = poses[:, None, :2] - poses[None, :, :2]
            gap = np.hypot(diff[..., 0], diff[..., 1]) - (radii[:, None] + radii[None])
            np.fill_diagonal(gap, np.inf)
            min_gap = min(min_gap, gap.min())
            min_wall = min(min_wall, (segment_distance(poses[:, :2], walls).min(1) - radii).min())
        poses[:, 2] = (poses[:, 2] + np.pi) % (2 * np.pi) - np.pi
        goals = goals_fn(poses, goals)
    return min_gap, min_wall, open_loop_steps


@pytest.mark.parametrize("seed", [0, 1])
def test_filter_and_safe_times_together_survive_packet_loss(seed):
    """Definition 15 (this filter) + Theorem 3 (the safe times): no collision although a
    third of the packets are lost in bursts; sending 'hold' (infinite safe time) instead
    crashes the same team."""
    gap, wall, open_loop = _lossy_run(seed, 8, 250, "safe_time")
    assert open_loop > 300  # robots really ran open loop
    assert gap >= 0.0 and wall >= 0.0
    gap_hold, wall_hold, _ = _lossy_run(seed, 8, 250, "hold")
    assert min(gap_hold, wall_hold) < 0.0
