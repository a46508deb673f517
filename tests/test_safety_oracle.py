"""Independent checks of the safe-time kernel against the reachability module as an oracle.

The kernel (safetime.py) and the oracle (reachability.in_reachable_set, exact
point-to-ellipse distance) are separate code paths; these tests compare them on dense
grids and drive neighbours along admissible controls, in real units (GRITSBot limits).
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


def _first_entry(poses, commands, walls, margin, mu):
    """Brute force on the grid ``mu``: the first grid time at which robot i's open-loop
    centre is within rho of a neighbour's (corrected ellipse ∩ disc) set or within
    r + margin of a wall; ``inf`` if none on the grid."""
    n = len(poses)
    path = arc_positions(poses, commands, mu)  # (N, K, 2)
    hit = np.zeros((n, len(mu)), dtype=bool)
    for j in range(n):
        others = np.arange(n) != j
        hit[others] |= in_reachable_set(path[others], mu[None, :], V, W, pose=poses[j][None, None, :],
                                        inflate=2 * R + margin)
    if walls is not None:
        hit |= segment_distance(path, walls).min(-1) <= R + margin
    first = np.where(hit.any(1), mu[np.argmax(hit, axis=1)], np.inf)
    return first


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
