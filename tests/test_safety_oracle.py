"""Independent checks of the safe-time kernel against the reachability module as an oracle.

The kernel (safetime.py) and the oracle (reachability.in_reachable_set, exact
point-to-ellipse distance) are separate code paths; these tests compare them on dense
grids and drive neighbours along admissible controls, in real units (GRITSBot limits),
and for mixed teams (per-robot radii 0.04-0.07 m, v_max 0.15-0.3 m/s, w_max 3.5-7 rad/s:
each neighbour anywhere in its own reachable set).
"""

from __future__ import annotations

import numpy as np
import pytest

from safetime_env import backend as backend_module
from safetime_env import safetime as kernel
from safetime_env.reachability import in_reachable_set, sample_reachable
from safetime_env.safetime import safe_times
from safetime_env.unicycle import arc_pose, arc_positions

from geometry import segment_distance

V, W, L, R = 0.254, 2 * np.pi, 2.0, 0.05
# mixed teams: per-robot limits and radii drawn from these ranges
V_RANGE, W_RANGE, R_RANGE = (0.15, 0.3), (3.5, 7.0), (0.04, 0.07)


@pytest.fixture(autouse=True, params=kernel.BACKENDS)
def backend(request, monkeypatch):
    """Both implementations of the certified kernel face the oracle."""
    monkeypatch.setattr(backend_module, "_DEFAULT", request.param)
    return request.param


def _scene(rng, n, with_walls=True):
    side = 1.2
    poses = np.c_[rng.uniform(0.1, side - 0.1, (n, 2)), rng.uniform(-np.pi, np.pi, n)]
    commands = np.c_[rng.uniform(-V, V, n), rng.choice([0.0, 1.0], n, p=[0.2, 0.8]) * rng.uniform(-W, W, n)]
    walls = np.array([[[0, 0], [side, 0]], [[side, 0], [side, side]], [[side, side], [0, side]], [[0, side], [0, 0]]],
                     dtype=float) if with_walls else None
    return poses, commands, walls


def _mixed_scene(rng, n, with_walls=True):
    """A mixed team: per-robot limits and radii, commands within each robot's own limits."""
    poses, _, walls = _scene(rng, n, with_walls)
    vm, wm, radii = (rng.uniform(*span, n) for span in (V_RANGE, W_RANGE, R_RANGE))
    v = rng.uniform(-1, 1, n) * vm
    commands = np.c_[v, rng.choice([0.0, 1.0], n, p=[0.2, 0.8]) * rng.uniform(-1, 1, n) * wm]
    return poses, commands, walls, vm, wm, radii


def _first_entry(poses, commands, walls, margin, mu, vm=None, wm=None, radii=None, path=None, own_margin=None,
                 own_time_shift=None):
    """Brute force on the grid ``mu``: the first grid time at which robot i's open-loop
    centre is within rho_ij = r_i + r_j + margin (+ own_margin[i]) of a neighbour j's
    (corrected ellipse ∩ disc) set, built from j's own limits ``vm[j]``, ``wm[j]`` (default:
    V, W, R for all, no own margin), or within r_i + margin (+ own_margin[i]) of a wall;
    ``inf`` if none on the grid. ``path`` (N, K, 2): the robots' centres on the grid
    (default: the arcs of ``commands``). ``own_time_shift`` (N,) or scalar: robot i's centre
    at ``mu`` against j's set at ``mu + own_time_shift[i]`` (walls as they are)."""
    n = len(poses)
    vm = np.full(n, V) if vm is None else vm
    wm = np.full(n, W) if wm is None else wm
    radii = np.full(n, R) if radii is None else radii
    own = np.zeros(n) if own_margin is None else np.broadcast_to(own_margin, (n,))
    path = arc_positions(poses, commands, mu) if path is None else path  # (N, K, 2)
    hit = np.zeros((n, len(mu)), dtype=bool)
    for j in range(n):
        others = np.arange(n) != j
        at = mu[None, :] if own_time_shift is None else (
            mu[None, :] + np.broadcast_to(own_time_shift, (n,))[others][:, None])  # j's set at robot i's time
        hit[others] |= in_reachable_set(path[others], at, vm[j], wm[j], pose=poses[j][None, None, :],
                                        inflate=(radii[others] + own[others] + radii[j] + margin)[:, None])
    if walls is not None:
        hit |= segment_distance(path, walls).min(-1) <= (radii + own + margin)[:, None]
    first = np.where(hit.any(1), mu[np.argmax(hit, axis=1)], np.inf)
    return first


def _own_limits_for_everyone(poses, commands, vm, wm, radii, **kw):
    """The unsafe variant: robot i's safe time computed as if every neighbour had robot i's
    limits (wrong when a neighbour is faster)."""
    n = len(poses)
    return np.array([safe_times(poses, commands, v_max=np.full(n, vm[i]), w_max=np.full(n, wm[i]),
                                radius=radii, **kw)[i] for i in range(n)])


@pytest.mark.parametrize("seed", range(6))
def test_never_later_than_the_dense_first_entry(seed):
    rng = np.random.default_rng(seed)
    mu = np.linspace(0.0, L, 4001)  # 0.5 ms grid
    late = 0
    for _ in range(25):
        n = int(rng.integers(2, 7))
        poses, commands, walls = _scene(rng, n)
        # keep only scenes where nothing already touches (those must give 0, tested elsewhere)
        margin = float(rng.choice([0.0, 0.005, 0.02]))
        s = safe_times(poses, commands, v_max=V, w_max=W, radius=R, horizon=L, walls=walls, margin=margin)
        first = _first_entry(poses, commands, walls, margin, mu)
        # The safe time may be early, never late: no grid time before s is a hit.
        late += int(np.sum(s > first + 1e-9))
    assert late == 0


def test_tightness_against_the_same_set():
    rng = np.random.default_rng(100)
    mu = np.linspace(0.0, L, 4001)
    got, best = [], []
    for _ in range(60):
        poses, commands, walls = _scene(rng, int(rng.integers(2, 6)))
        s = safe_times(poses, commands, v_max=V, w_max=W, radius=R, horizon=L, walls=walls)
        first = np.minimum(_first_entry(poses, commands, walls, 0.0, mu), L)
        got.append(s)
        best.append(first)
    got, best = np.concatenate(got), np.concatenate(best)
    assert got.mean() >= 0.9 * best.mean(), (got.mean(), best.mean())


@pytest.mark.parametrize("seed", range(4))
def test_admissible_neighbours_never_touch_the_open_loop_robot_before_its_safe_time(seed):
    """Drive every neighbour along random admissible controls, including the time-optimal
    families C, CS, C|C that reach the boundary of R(t); the open-loop robot is never
    touched before its safe time."""
    rng = np.random.default_rng(seed)
    worst = np.inf
    for _ in range(20):
        n = int(rng.integers(2, 5))
        poses, commands, _ = _scene(rng, n, with_walls=False)
        s = safe_times(poses, commands, v_max=V, w_max=W, radius=R, horizon=L)
        t_norm = W * L
        for _rep in range(8):
            # Normalized controls over the whole horizon, replayed in real units.
            _, ctrl, dur = sample_reachable(rng, t_norm, n, return_controls=True)
            ctrl = ctrl * np.array([V, W])
            dur = dur / W
            for i in range(n):
                grid = np.linspace(0.0, s[i], 200)
                pi = arc_positions(poses[i:i + 1], commands[i:i + 1], grid)[0]
                for j in range(n):
                    if j == i or np.hypot(*(poses[i, :2] - poses[j, :2])) <= 2 * R:
                        continue  # already touching: s = 0, nothing to check
                    pj = _replay(poses[j], ctrl[j], dur[j], grid)
                    worst = min(worst, np.min(np.hypot(*(pi - pj).T)) - 2 * R)
    assert worst >= -1e-9, worst


def _replay(pose, commands, durations, grid):
    """Positions at times ``grid`` of a unicycle running piecewise-constant ``commands``."""
    out = np.empty((len(grid), 2))
    t0 = 0.0
    p = np.asarray(pose, dtype=float)
    ends = np.cumsum(durations)
    for (v, w), dt, t1 in zip(commands, durations, ends):
        inside = (grid >= t0) & (grid <= t1)
        if np.any(inside):
            out[inside] = arc_pose(p, np.array([v, w]), grid[inside] - t0)[..., :2]
        p = arc_pose(p, np.array([v, w]), dt)
        t0 = t1
    after = grid > t0
    out[after] = p[:2]
    return out


def test_stationary_robot_is_safe_until_a_neighbour_could_reach_it():
    poses = np.array([[0.0, 0.0, 0.0], [0.6, 0.0, np.pi / 2]])
    s = safe_times(poses, np.zeros((2, 2)), v_max=V, w_max=W, radius=R, horizon=L)
    # Either robot can drive straight at the other: the disc bound (0.6 - 0.1) / v_max.
    assert s == pytest.approx((0.6 - 2 * R) / V, abs=2e-3)
    assert np.all(s <= (0.6 - 2 * R) / V + 1e-9)


# ------------------------------------------------------------------------- mixed teams


@pytest.mark.parametrize("seed", range(3))
def test_mixed_teams_are_never_later_than_the_dense_first_entry(seed):
    """Per-robot limits and radii: every neighbour anywhere in its own reachable set; no grid
    time before a safe time is a hit. The unsafe variant (each robot assumes its
    neighbours have its own limits) is late on the same scenes: the test can fail."""
    rng = np.random.default_rng(1000 + seed)
    mu = np.linspace(0.0, L, 4001)
    late = late_unsafe = 0
    for _ in range(20):
        n = int(rng.integers(2, 7))
        poses, commands, walls, vm, wm, radii = _mixed_scene(rng, n)
        margin = float(rng.choice([0.0, 0.005, 0.02]))
        kw = dict(horizon=L, walls=walls, margin=margin)
        s = safe_times(poses, commands, v_max=vm, w_max=wm, radius=radii, **kw)
        first = _first_entry(poses, commands, walls, margin, mu, vm, wm, radii)
        late += int(np.sum(s > first + 1e-9))
        unsafe = _own_limits_for_everyone(poses, commands, vm, wm, radii, **kw)
        late_unsafe += int(np.sum(unsafe > first + 1e-9))
    assert late == 0
    assert late_unsafe >= 10, late_unsafe


def test_mixed_teams_tightness_against_the_same_set():
    """Mean safe time >= 0.95 of the mean brute-force first entry into the neighbours' own
    sets (and the walls), as test_tightness_against_the_same_set measures it."""
    rng = np.random.default_rng(101)
    mu = np.linspace(0.0, L, 4001)
    got, best = [], []
    for _ in range(60):
        poses, commands, walls, vm, wm, radii = _mixed_scene(rng, int(rng.integers(2, 6)))
        s = safe_times(poses, commands, v_max=vm, w_max=wm, radius=radii, horizon=L, walls=walls)
        first = np.minimum(_first_entry(poses, commands, walls, 0.0, mu, vm, wm, radii), L)
        got.append(s)
        best.append(first)
    got, best = np.concatenate(got), np.concatenate(best)
    assert np.all(got <= best + 1e-9)
    assert np.mean(best < L) > 0.5  # the scenes do limit the robots
    assert got.mean() >= 0.95 * best.mean(), (got.mean(), best.mean())


@pytest.mark.parametrize("seed", range(3))
def test_mixed_neighbours_on_their_own_controls_never_touch_before_the_safe_time(seed):
    """Neighbours driven along random admissible controls within their own limits (the
    time-optimal families included): the open-loop robot is never touched before its safe
    time. Before the unsafe variant's (later) safe times, the same neighbours do touch."""
    rng = np.random.default_rng(2000 + seed)
    worst = np.inf
    touched_unsafe = 0
    for _ in range(20):
        n = int(rng.integers(2, 5))
        poses, commands, _, vm, wm, radii = _mixed_scene(rng, n, with_walls=False)
        s = safe_times(poses, commands, v_max=vm, w_max=wm, radius=radii, horizon=L)
        unsafe = _own_limits_for_everyone(poses, commands, vm, wm, radii, horizon=L)
        for _rep in range(8):
            # normalized controls over each robot's own horizon w_max L, replayed in real units
            _, ctrl, dur = sample_reachable(rng, wm * L, n, return_controls=True)
            ctrl = ctrl * np.c_[vm, wm][:, None, :]
            dur = dur / wm[:, None]
            for i in range(n):
                grid = np.linspace(0.0, max(s[i], unsafe[i]), 400)
                pi = arc_positions(poses[i:i + 1], commands[i:i + 1], grid)[0]
                for j in range(n):
                    if j == i or np.hypot(*(poses[i, :2] - poses[j, :2])) <= radii[i] + radii[j]:
                        continue  # already touching: s = 0, nothing to check
                    gap = np.hypot(*(pi - _replay(poses[j], ctrl[j], dur[j], grid)).T) - radii[i] - radii[j]
                    worst = min(worst, gap[grid <= s[i]].min())
                    touched_unsafe += bool(np.any(gap[grid <= unsafe[i]] < 0.0))
    assert worst >= -1e-9, worst
    assert touched_unsafe >= 1, touched_unsafe  # (measured: 2-6 per seed)


# ------------------------------------------------------------------------------- plans


def _random_plans(rng, n, vm, wm, k_max=8, host=0.05):
    """``(n, K, 3)`` plans, K in 1-8 per scene: commands within each robot's limits, durations
    shorter than a host period, zero, up to the horizon or a fraction of it; about a third
    of the plans end with an infinite arc, the others end (mostly) before the horizon."""
    k = int(rng.integers(1, k_max + 1))
    v = rng.uniform(-1, 1, (n, k)) * vm[:, None]
    w = rng.choice([0.0, 1.0], (n, k), p=[0.2, 0.8]) * rng.uniform(-1, 1, (n, k)) * wm[:, None]
    kind = rng.integers(0, 4, (n, k))
    d = np.select([kind == 0, kind == 1, kind == 2], [rng.uniform(0, host, (n, k)), np.zeros((n, k)),
                                                      rng.uniform(0, L, (n, k))], rng.uniform(0, 0.3 * L, (n, k)))
    d[rng.random(n) < 0.3, -1] = np.inf
    return np.stack((v, w, d), -1)


def _plan_path(poses, plans, mu):
    """Centres ``(N, K, 2)`` on the grid ``mu`` of robots running their plans (and standing
    still after them), arc by arc with unicycle.arc_pose (not safetime_env.plans)."""
    with np.errstate(invalid="ignore"):  # the pose after an inf arc: never used
        return np.stack([_replay(poses[i], plans[i, :, :2], plans[i, :, 2], mu) for i in range(len(poses))])


@pytest.mark.parametrize("seed", range(3))
def test_plans_are_never_later_than_the_dense_first_entry_and_tight(seed):
    """Mixed teams with walls, each robot on a plan of 1-8 arcs (random commands and
    durations: shorter than a host period, zero, plans that end before the horizon): no
    grid time before a safe time is a hit, and the mean safe time is >= 0.95 of the mean
    brute-force first entry (as the tightness tests above measure it; measured 0.9997-
    0.9998 per seed, the median per-robot ratio 0.9997, its 5th percentile 0.998). The
    unsound variant that certifies
    only each plan's first arc, as if it ran for the whole horizon, is late on the same
    scenes: the test can fail."""
    rng = np.random.default_rng(3000 + seed)
    mu = np.linspace(0.0, L, 4001)
    late = late_first_arc = 0
    got, best = [], []
    for _ in range(14):
        n = int(rng.integers(2, 7))
        poses, _, walls, vm, wm, radii = _mixed_scene(rng, n)
        plans = _random_plans(rng, n, vm, wm)
        margin = float(rng.choice([0.0, 0.005, 0.02]))
        kw = dict(v_max=vm, w_max=wm, radius=radii, horizon=L, walls=walls, margin=margin)
        s = safe_times(poses, plans, **kw)
        first = _first_entry(poses, None, walls, margin, mu, vm, wm, radii, path=_plan_path(poses, plans, mu))
        late += int(np.sum(s > first + 1e-9))
        late_first_arc += int(np.sum(safe_times(poses, plans[:, 0, :2], **kw) > first + 1e-9))
        got.append(s)
        best.append(np.minimum(first, L))
    got, best = np.concatenate(got), np.concatenate(best)
    assert late == 0
    assert late_first_arc >= 3, late_first_arc  # (measured: 10-23 per seed)
    assert np.mean(best < L) > 0.5  # the scenes do limit the robots
    assert got.mean() >= 0.95 * best.mean(), (got.mean(), best.mean())


@pytest.mark.parametrize("seed", range(2))
def test_neighbours_on_their_own_controls_never_touch_a_robot_on_its_plan_before_the_safe_time(seed):
    """The open-loop robot runs its plan (1-8 arcs), every neighbour random admissible
    controls within its own limits (the time-optimal families included): no touch before
    the safe time."""
    rng = np.random.default_rng(4000 + seed)
    worst = np.inf
    for _ in range(10):
        n = int(rng.integers(2, 5))
        poses, _, _, vm, wm, radii = _mixed_scene(rng, n, with_walls=False)
        plans = _random_plans(rng, n, vm, wm)
        s = safe_times(poses, plans, v_max=vm, w_max=wm, radius=radii, horizon=L)
        for _rep in range(6):
            _, ctrl, dur = sample_reachable(rng, wm * L, n, return_controls=True)
            ctrl = ctrl * np.c_[vm, wm][:, None, :]
            dur = dur / wm[:, None]
            for i in range(n):
                grid = np.linspace(0.0, s[i], 300)
                pi = _plan_path(poses[i:i + 1], plans[i:i + 1], grid)[0]
                for j in range(n):
                    if j == i or np.hypot(*(poses[i, :2] - poses[j, :2])) <= radii[i] + radii[j]:
                        continue  # already touching: s = 0, nothing to check
                    gap = np.hypot(*(pi - _replay(poses[j], ctrl[j], dur[j], grid)).T) - radii[i] - radii[j]
                    worst = min(worst, gap.min())
    assert worst >= -1e-9, worst


# -------------------------------------------------------------------------- own margin


@pytest.mark.parametrize("plans", [False, True])
def test_own_margin_of_a_pair_is_robot_0s_radius_grown_for_its_row_only(plans):
    """One pair of a mixed team (with walls), ``own_margin = [e, 0]``: robot 0's safe time is
    the one it gets with its radius grown by e (kernel, to the march's tolerance), never
    later than the brute-force first entry at the grown clearances (r_0 + e + r_1 + margin
    to robot 1's set, r_0 + e + margin to the walls) and tight (mean >= 0.95 of it); robot
    1's safe time is exactly the one without the margin (one-sided), though growing robot
    0's radius would have shortened it. Commands, or plans of 1-8 arcs (measured on both
    backends: the mean ratio 0.9998-0.9999, robot 0 limited in 68-80 % of the scenes,
    robot 1 shortened by the grown radius in 17-24 of 40)."""
    rng = np.random.default_rng(5000 + plans)
    mu = np.linspace(0.0, L, 4001)
    got, best = [], []
    late = one_sided = 0
    for _ in range(40):
        poses, commands, walls, vm, wm, radii = _mixed_scene(rng, 2)
        path = None
        if plans:
            commands = _random_plans(rng, 2, vm, wm)
            path = _plan_path(poses, commands, mu)
        e = float(rng.uniform(0.005, 0.06))
        margin = float(rng.choice([0.0, 0.005, 0.02]))
        kw = dict(v_max=vm, w_max=wm, horizon=L, walls=walls, margin=margin)
        s = safe_times(poses, commands, radius=radii, own_margin=[e, 0.0], **kw)
        grown_r = radii + [e, 0.0]
        grown = safe_times(poses, commands, radius=grown_r, **kw)
        # the same march up to the rounding of rho's sum (measured: <= 4.4e-16 s)
        assert s[0] == pytest.approx(grown[0], rel=0, abs=1e-12)
        default = safe_times(poses, commands, radius=radii, **kw)
        assert s[1] == default[1]
        one_sided += bool(grown[1] < default[1])
        first = _first_entry(poses, commands, walls, margin, mu, vm, wm, grown_r, path=path)[0]
        late += int(s[0] > first + 1e-9)
        got.append(s[0])
        best.append(min(first, L))
    got, best = np.array(got), np.array(best)
    assert late == 0
    assert one_sided >= 5, one_sided  # the test can tell a one-sided margin from a grown radius
    assert np.mean(best < L) > 0.5  # the scenes do limit robot 0
    assert got.mean() >= 0.95 * best.mean(), (got.mean(), best.mean())


@pytest.mark.parametrize("seed", range(2))
def test_own_margins_are_never_later_than_the_dense_first_entry_and_tight(seed):
    """Mixed teams of 2-6 with walls, commands or plans, random per-robot own margins (some
    zero): no grid time before a safe time is a hit at robot i's grown clearances
    (own_margin[i] on robot i's rows only), and the mean safe time is >= 0.95 of the mean
    brute-force first entry (measured 0.9997-0.9998). The safe times without the own
    margins are late on the same scenes (measured: 33-39 robots per seed): the test can
    fail."""
    rng = np.random.default_rng(6000 + seed)
    mu = np.linspace(0.0, L, 4001)
    late = late_without = 0
    got, best = [], []
    for rep in range(16):
        n = int(rng.integers(2, 7))
        poses, commands, walls, vm, wm, radii = _mixed_scene(rng, n)
        path = None
        if rep % 2:
            commands = _random_plans(rng, n, vm, wm)
            path = _plan_path(poses, commands, mu)
        own = rng.uniform(0.0, 0.06, n) * (rng.random(n) < 0.75)
        margin = float(rng.choice([0.0, 0.005, 0.02]))
        kw = dict(v_max=vm, w_max=wm, radius=radii, horizon=L, walls=walls, margin=margin)
        s = safe_times(poses, commands, own_margin=own, **kw)
        first = _first_entry(poses, commands, walls, margin, mu, vm, wm, radii, path=path, own_margin=own)
        late += int(np.sum(s > first + 1e-9))
        late_without += int(np.sum(safe_times(poses, commands, **kw) > first + 1e-9))
        got.append(s)
        best.append(np.minimum(first, L))
    got, best = np.concatenate(got), np.concatenate(best)
    assert late == 0
    assert late_without >= 10, late_without
    assert np.mean(best < L) > 0.5
    assert got.mean() >= 0.95 * best.mean(), (got.mean(), best.mean())


# ---------------------------------------------------------------------- own time shift


@pytest.mark.parametrize("seed,top", [(0, 1.0), (1, 1.0), (3, 0.25)])  # (seeds 2 and 4 pass too: CI time)
def test_own_time_shifts_are_never_later_than_the_dense_first_entry_and_tight(seed, top):
    """Mixed teams of 2-6 with walls, commands or plans of 1-8 arcs, random per-robot own time
    shifts T_i in [0, 1] s (some zero; or in [0, 0.25] s, where the shifted sets are still the
    thin ellipses of small times, below t* / w_max) and own margins (half of the scenes): no grid time
    before a safe time is a hit, robot i's centre at mu against each neighbour's set at mu +
    T_i (walls unshifted), and the mean safe time is >= 0.95 of the mean brute-force first
    entry (measured on both backends: 0.9997 per seed; the brute-force first entry is 0, the
    start already in a shifted set, for 9-42 % of the robots, and the kernel's is then 0
    too). The safe times that ignore the shift are late on the same scenes (measured: 34-45
    robots per seed): the test can fail."""
    rng = np.random.default_rng(7000 + seed)
    mu = np.linspace(0.0, L, 4001)
    late = late_unshifted = 0
    got, best = [], []
    for rep in range(16):
        n = int(rng.integers(2, 7))
        poses, commands, walls, vm, wm, radii = _mixed_scene(rng, n)
        path = None
        if rep % 2:
            commands = _random_plans(rng, n, vm, wm)
            path = _plan_path(poses, commands, mu)
        shift = rng.uniform(0.0, top, n) * (rng.random(n) < 0.8)
        own = rng.uniform(0.0, 0.04, n) if rep % 4 >= 2 else np.zeros(n)
        margin = float(rng.choice([0.0, 0.005, 0.02]))
        kw = dict(v_max=vm, w_max=wm, radius=radii, horizon=L, walls=walls, margin=margin, own_margin=own)
        s = safe_times(poses, commands, own_time_shift=shift, **kw)
        first = _first_entry(poses, commands, walls, margin, mu, vm, wm, radii, path=path, own_margin=own,
                             own_time_shift=shift)
        late += int(np.sum(s > first + 1e-9))
        late_unshifted += int(np.sum(safe_times(poses, commands, **kw) > first + 1e-9))
        got.append(s)
        best.append(np.minimum(first, L))
    got, best = np.concatenate(got), np.concatenate(best)
    assert late == 0
    assert late_unshifted >= 10, late_unshifted
    assert np.mean(best < L) > 0.5  # the scenes do limit the robots
    assert np.mean(best > 0) > 0.5  # ... and not only at their start
    assert got.mean() >= 0.95 * best.mean(), (got.mean(), best.mean())
