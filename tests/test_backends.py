"""The two implementations of the certified safe-time kernel agree (safetime.py, NumPy
lock-step; _safetime_jit.py, numba per robot), and the backend choice is validated.

Soundness and tightness of each backend are tested against brute force and the oracle in
test_safetime.py and test_safety_oracle.py, which run on both; this file checks that
they compute the same function, on scenes that exercise every branch.
"""

from __future__ import annotations

import numpy as np
import pytest

from safetime_env import backend as backend_module
from safetime_env import neighbours
from safetime_env import safetime as kernel
from safetime_env.safetime import safe_times, safe_times_detailed

VM, WM, H = 0.254, 2.0 * np.pi, 2.0
KW = dict(v_max=VM, w_max=WM, horizon=H)


def _scene(rng, n, side, n_walls):
    poses = np.c_[rng.uniform(0, side, (n, 2)), rng.uniform(-np.pi, np.pi, n)]
    cmds = np.c_[rng.uniform(-VM, VM, n), rng.uniform(-WM, WM, n)]
    kind = rng.random(n)
    cmds[kind < 0.1, 0] = 0.0       # stationary
    cmds[(kind >= 0.1) & (kind < 0.2), 1] = 0.0  # straight lines
    cmds[(kind >= 0.2) & (kind < 0.25)] *= 3.0  # beyond the limits (sent as they are)
    walls = rng.uniform(-0.5, side + 0.5, (n_walls, 2, 2))
    if n_walls:
        walls[0, 1] = walls[0, 0]   # a degenerate (point) segment
    radii = rng.uniform(0.0, 0.08, n)
    return poses, cmds, radii, walls


def _compare(poses, cmds, radii, walls, margin=0.0, max_iter=kernel.MAX_ITER, limits=None):
    kw = dict(radius=radii, walls=walls, margin=margin, max_iter=max_iter, **KW)
    kw.update(limits or {})
    a = safe_times_detailed(poses, cmds, backend="numpy", **kw)
    b = safe_times_detailed(poses, cmds, backend="numba", **kw)
    np.testing.assert_allclose(b.times, a.times, rtol=0, atol=1e-12)
    assert np.array_equal(a.limiter, b.limiter) and np.array_equal(a.wall, b.wall)
    np.testing.assert_allclose(b.limiter_axes, a.limiter_axes, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(b.limiter_disc, a.limiter_disc, rtol=1e-12, atol=1e-15)
    assert a.n_pairs == b.n_pairs
    return a


@pytest.mark.parametrize("n,side,n_walls", [(0, 1.0, 3), (1, 1.0, 4), (2, 0.3, 2), (4, 1.0, 8),
                                            (20, 2.0, 6), (86, 6.56, 4), (300, 12.0, 10)])
def test_backends_compute_the_same_safe_times(n, side, n_walls):
    rng = np.random.default_rng(n)
    limited = 0
    for _ in range(8):
        poses, cmds, radii, walls = _scene(rng, n, side, n_walls)
        for margin in (0.0, 0.02):
            rep = _compare(poses, cmds, radii, walls, margin)
            limited += int((rep.limiter != -1).sum())
    assert n < 2 or limited > 0  # the scenes do bind


@pytest.mark.parametrize("n,side,n_walls", [(2, 0.3, 2), (6, 1.0, 4), (40, 3.0, 6), (90, 6.0, 4),
                                            (300, 12.0, 10)])
def test_backends_compute_the_same_safe_times_for_mixed_teams(n, side, n_walls):
    """Per-robot limits (v_max 0.15-0.3 m/s, w_max 3.5-7 rad/s), radii and commands (some
    beyond their robot's limits): the same times, limiters and limiting sets (j's own)."""
    rng = np.random.default_rng(500 + n)
    limited = 0
    for _ in range(4):
        poses, cmds, _, walls = _scene(rng, n, side, n_walls)
        vm, wm, radii = rng.uniform(0.15, 0.3, n), rng.uniform(3.5, 7.0, n), rng.uniform(0.04, 0.07, n)
        cmds = cmds / [VM, WM] * np.c_[vm, wm]
        for margin in (0.0, 0.02):
            rep = _compare(poses, cmds, radii, walls, margin, limits=dict(v_max=vm, w_max=wm))
            limited += int((rep.limiter >= 0).sum())
    assert limited > 0


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize("n", [5, 80])
def test_scenes_of_mixed_teams_equal_each_scene_alone(backend, n):
    """scene_size with per-robot limits: each scene (its own limits) gets what it gets alone."""
    rng = np.random.default_rng(n)
    copies = 3
    poses, cmds, radii, walls = _scene(rng, n * copies, np.sqrt(n / 2), 3)
    vm, wm = rng.uniform(0.15, 0.3, n * copies), rng.uniform(3.5, 7.0, n * copies)
    kw = dict(horizon=H, walls=walls, margin=0.01, backend=backend)
    batch = safe_times_detailed(poses, cmds, v_max=vm, w_max=wm, radius=radii, scene_size=n, **kw)
    for k in range(copies):
        part = slice(k * n, (k + 1) * n)
        alone = safe_times_detailed(poses[part], cmds[part], v_max=vm[part], w_max=wm[part], radius=radii[part],
                                    **kw)
        assert np.array_equal(batch.times[part], alone.times)
        global_limiter = np.where(alone.limiter >= 0, alone.limiter + k * n, alone.limiter)
        assert np.array_equal(batch.limiter[part], global_limiter)
        np.testing.assert_array_equal(batch.limiter_axes[part], alone.limiter_axes)
        np.testing.assert_array_equal(batch.limiter_disc[part], alone.limiter_disc)


def test_backends_agree_on_edge_cases():
    # touching and coincident robots, v = 0, omega = 0 exactly, robot on a wall, max_iter = 1
    poses = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, np.pi], [0.1, 0.0, 1.0], [1.0, 1.0, 0.5],
                      [1.0, 1.3, -2.0], [2.0, 0.0, 0.0]])
    cmds = np.array([[0.2, 0.0], [0.0, 0.0], [0.2, 6.0], [0.25, 0.0], [-0.2, -3.0], [0.0, 0.0]])
    walls = np.array([[[2.0, -1.0], [2.0, 1.0]], [[-1.0, -1.0], [3.0, -1.0]], [[0.5, 0.5], [0.5, 0.5]]])
    for radii in (0.0, 0.05):
        for max_iter in (1, 2, kernel.MAX_ITER):
            r = np.full(len(poses), radii)
            a = safe_times_detailed(poses, cmds, radius=r, walls=walls, max_iter=max_iter, backend="numpy", **KW)
            b = safe_times_detailed(poses, cmds, radius=r, walls=walls, max_iter=max_iter, backend="numba", **KW)
            np.testing.assert_allclose(b.times, a.times, rtol=0, atol=1e-12)
    assert b.times[1] == 0.0 and b.times[2] == 0.0  # coincident robots 1 and 2


def test_compiled_tree_path_equals_all_pairs(monkeypatch):
    """Above neighbours.BRUTE_FORCE_N robots the compiled kernel takes neighbours from a
    cKDTree; the pairs, hence the times, are the same as testing all pairs."""
    rng = np.random.default_rng(7)
    poses, cmds, radii, walls = _scene(rng, 90, 6.0, 5)
    kw = dict(radius=radii, walls=walls, backend="numba", **KW)
    brute = safe_times_detailed(poses, cmds, **kw)
    monkeypatch.setattr(neighbours, "BRUTE_FORCE_N", 0)
    tree = safe_times_detailed(poses, cmds, **kw)
    assert np.array_equal(brute.times, tree.times) and np.array_equal(brute.limiter, tree.limiter)
    assert brute.n_pairs == tree.n_pairs


def test_default_backend_is_numba_when_installed_and_numpy_without(monkeypatch):
    assert kernel.default_backend() == "numba"  # make test installs the fast extra

    def missing():
        raise ImportError("No module named 'numba'")

    monkeypatch.setattr(backend_module, "compiled_kernel", missing)
    monkeypatch.setattr(backend_module, "_DEFAULT", None)
    assert kernel.default_backend() == "numpy"
    poses, cmds = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, np.pi]]), np.array([[0.2, 0.0], [0.2, 0.0]])
    t = safe_times(poses, cmds, radius=0.05, **KW)  # still works, on NumPy
    assert 0.0 < t[0] < H
    with pytest.raises(ValueError, match="numba"):
        safe_times(poses, cmds, radius=0.05, backend="numba", **KW)


@pytest.mark.parametrize("backend", ["fortran", 1, ""])
def test_unknown_backend_is_an_error(backend):
    with pytest.raises(ValueError, match="backend"):
        safe_times(np.zeros((1, 3)), np.zeros((1, 2)), radius=0.05, backend=backend, **KW)


def test_shield_fast_path_equals_the_public_call():
    """The shield's unchecked call (check=False) returns the checked call's result."""
    rng = np.random.default_rng(3)
    poses, cmds, radii, walls = _scene(rng, 12, 2.0, 4)
    pub = safe_times_detailed(poses, cmds, radius=radii, walls=walls, margin=0.01, **KW)
    fast = safe_times_detailed(poses, cmds, radius=radii, walls=walls, margin=0.01, check=False, **KW)
    assert np.array_equal(pub.times, fast.times) and np.array_equal(pub.limiter, fast.limiter)


@pytest.mark.parametrize("value,expected", [("numpy", "numpy"), ("NumPy ", "numpy"), ("numba", "numba"),
                                            ("", "numba")])
def test_environment_variable_picks_the_default(monkeypatch, value, expected):
    monkeypatch.setenv("SAFETIME_BACKEND", value)
    monkeypatch.setattr(backend_module, "_DEFAULT", None)
    assert kernel.default_backend() == expected


def test_environment_variable_is_validated(monkeypatch):
    monkeypatch.setenv("SAFETIME_BACKEND", "cuda")
    monkeypatch.setattr(backend_module, "_DEFAULT", None)
    with pytest.raises(ValueError, match="SAFETIME_BACKEND"):
        kernel.default_backend()


def test_numpy_only_process_never_imports_numba():
    """With SAFETIME_BACKEND=numpy a whole shielded, filtered episode runs without numba."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from safetime_env import patrol_v0\n"
        "from safetime_env.agents import PatrolController\n"
        "from safetime_env.wrappers import SafeTimeShield\n"
        "env = SafeTimeShield(patrol_v0.parallel_env(n_robots=4, max_cycles=20), filter='cbf')\n"
        "obs, _ = env.reset(seed=0)\n"
        "ctrl = PatrolController()\n"
        "while env.agents:\n"
        "    obs, *_ = env.step(ctrl.act(obs, env.unwrapped.host_view()))\n"
        "assert 'numba' not in sys.modules, 'numba was imported'\n"
        "print('ok')\n"
    )
    env = dict(__import__("os").environ, SAFETIME_BACKEND="numpy")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def _assert_same_report(a, b):
    assert np.array_equal(a.times, b.times) and np.array_equal(a.limiter, b.limiter)
    assert np.array_equal(a.wall, b.wall) and a.n_pairs == b.n_pairs
    np.testing.assert_array_equal(a.limiter_axes, b.limiter_axes)
    np.testing.assert_array_equal(a.limiter_disc, b.limiter_disc)


@pytest.mark.parametrize("method,n,side,n_walls,scenes", [
    ("certified", 60, 1.0, 3, 3), ("certified", 90, 6.0, 5, 3), ("certified", 300, 12.0, 10, 3),
    ("certified", 200, 0.4, 2, 3), ("thesis", 60, 1.5, 0, 1), ("thesis", 90, 6.0, 0, 1),
])
def test_numpy_kernel_in_chunks_gives_the_same_report(monkeypatch, method, n, side, n_walls, scenes):
    """Pairs marched chunk by chunk (bounded memory) give exactly the one-piece result."""
    rng = np.random.default_rng(n)
    for _ in range(scenes):
        poses, cmds, radii, walls = _scene(rng, n, side, n_walls)
        kw = dict(radius=radii, walls=walls, margin=0.01, backend="numpy", method=method, **KW)
        whole = safe_times_detailed(poses, cmds, **kw)
        monkeypatch.setattr(kernel, "_PAIR_CHUNK", 97)
        monkeypatch.setattr(kernel, "_THESIS_PAIR_CHUNK", 97)
        chunked = safe_times_detailed(poses, cmds, **kw)
        monkeypatch.undo()
        _assert_same_report(whole, chunked)
        assert np.array_equal(safe_times(poses, cmds, **kw), whole.times)
        assert (whole.limiter >= 0).any()  # the scenes bind


def test_pair_chunks_list_every_pair_once_and_bound_the_count():
    rng = np.random.default_rng(11)
    for xy in (rng.uniform(0, 3.0, (400, 2)), np.zeros((300, 2)), rng.uniform(0, 1e-9, (100, 2)),
               np.r_[rng.uniform(0, 5.0, (200, 2)), [[1e6, 1e6]]]):
        n = len(xy)
        expected = {(i, j) for i in range(n) for j in range(n)
                    if i != j and np.hypot(*(xy[i] - xy[j])) <= 1.0}
        assert kernel._pair_count_bound(xy, 1.0) >= len(expected)
        for chunk in (kernel._PAIR_CHUNK, 500, 1):
            seen = []
            for I, J in kernel._pair_chunks(xy, 1.0, chunk):
                assert I.size <= max(chunk, n - 1)
                seen += list(zip(I.tolist(), J.tolist()))
            assert len(seen) == len(set(seen)) and set(seen) == expected


def test_numpy_kernel_memory_is_bounded_for_robots_stacked_at_one_point():
    """2,000 robots at one point: 4 million pairs, 2.8 GB in one piece; in chunks the peak
    stays below 400 MB (NumPy reports its allocations to tracemalloc)."""
    import tracemalloc

    n = 2000
    poses = np.zeros((n, 3))
    poses[:, 2] = np.linspace(-np.pi, np.pi, n)
    cmds = np.c_[np.full(n, 0.2), np.zeros(n)]
    tracemalloc.start()
    try:
        rep = safe_times_detailed(poses, cmds, radius=0.05, backend="numpy", **KW)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 400e6, f"peak {peak / 1e6:.0f} MB"
    assert rep.n_pairs == n * (n - 1) and np.all(rep.times == 0.0)
    assert np.array_equal(rep.limiter, np.r_[1, np.zeros(n - 1, dtype=int)])  # smallest index attaining 0


def test_stacked_robots_in_chunks_equal_one_piece(monkeypatch):
    n = 600  # 359,400 pairs: two chunks of the default size
    rng = np.random.default_rng(4)
    poses = np.c_[rng.normal(0.0, 0.05, (n, 2)), rng.uniform(-np.pi, np.pi, n)]
    cmds = np.c_[rng.uniform(-VM, VM, n), rng.uniform(-WM, WM, n)]
    chunked = safe_times_detailed(poses, cmds, radius=0.0, backend="numpy", **KW)
    monkeypatch.setattr(kernel, "_PAIR_CHUNK", n * n)
    whole = safe_times_detailed(poses, cmds, radius=0.0, backend="numpy", **KW)
    _assert_same_report(whole, chunked)


# ------------------------------------------------------------------------------- plans


def _plans(rng, cmds, k):
    """Plans of k arcs whose commands are scaled copies of ``cmds``' rows (stationary,
    straight, beyond the limits), durations zero, short, long or infinite."""
    n = len(cmds)
    scale = rng.uniform(-1.0, 1.0, (n, k, 2))
    d = rng.choice([0.0, 0.01, 0.3, 1.5], (n, k)) * rng.uniform(0.5, 1.0, (n, k))
    d[rng.random((n, k)) < 0.1] = np.inf
    return np.concatenate((cmds[:, None, :] * scale, d[..., None]), axis=-1)


@pytest.mark.parametrize("n,side,n_walls", [(1, 1.0, 4), (2, 0.3, 2), (6, 1.0, 4), (40, 3.0, 6), (200, 10.0, 8)])
def test_backends_compute_the_same_safe_times_on_plans(n, side, n_walls):
    """Plans of 1-8 arcs, walls, mixed per-robot limits (and scalar ones): the same times
    (1e-12 s), limiters and limiting sets."""
    rng = np.random.default_rng(900 + n)
    limited = 0
    for rep in range(4):
        poses, cmds, radii, walls = _scene(rng, n, side, n_walls)
        plans = _plans(rng, cmds, int(rng.integers(1, 9)))
        limits = None
        if rep % 2:
            vm, wm = rng.uniform(0.15, 0.3, n), rng.uniform(3.5, 7.0, n)
            limits = dict(v_max=vm, w_max=wm)
        for margin, max_iter in ((0.0, kernel.MAX_ITER), (0.02, 3)):
            got = _compare(poses, plans, radii, walls, margin, max_iter=max_iter, limits=limits)
            limited += int((got.limiter != -1).sum())
    assert n < 2 or limited > 0


@pytest.mark.parametrize("n,side,n_walls", [(1, 1.0, 4), (2, 0.3, 2), (6, 1.0, 4), (86, 6.56, 4), (300, 12.0, 10)])
def test_backends_compute_the_same_safe_times_with_own_margins(n, side, n_walls):
    """Per-robot own margins (some zero, and a scalar), commands and plans, mixed limits, the
    all-pairs and the tree paths: the same times (1e-12 s), limiters and limiting sets; the
    margins do bind (the times differ from the default ones)."""
    rng = np.random.default_rng(700 + n)
    changed = 0
    for rep in range(4):
        poses, cmds, radii, walls = _scene(rng, n, side, n_walls)
        commands = _plans(rng, cmds, int(rng.integers(1, 9))) if rep % 2 else cmds
        own = rng.uniform(0.0, 0.05, n) * (rng.random(n) < 0.7) if rep < 3 else 0.03
        limits = dict(own_margin=own)
        if rep >= 2:
            limits.update(v_max=rng.uniform(0.15, 0.3, n), w_max=rng.uniform(3.5, 7.0, n))
        for margin, max_iter in ((0.0, kernel.MAX_ITER), (0.02, 3)):
            got = _compare(poses, commands, radii, walls, margin, max_iter=max_iter, limits=limits)
            base = dict(limits, own_margin=0.0)
            default = safe_times(poses, commands, radius=radii, walls=walls, margin=margin, max_iter=max_iter,
                                 backend="numpy", **{**KW, **base})  # (got: numpy's report)
            if max_iter == kernel.MAX_ITER:  # (a budget-limited march need not be monotone in rho)
                assert np.all(got.times <= default)
            changed += int(np.sum(got.times < default))
    assert n < 2 or changed > 0


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_scenes_with_own_margins_equal_each_scene_alone(backend):
    """scene_size with per-robot own margins: each scene gets what it gets alone (its slice of
    the margins), commands and plans."""
    rng = np.random.default_rng(78)
    n, copies = 70, 2  # above both backends' all-pairs sizes: the trees' paths
    poses, cmds, radii, walls = _scene(rng, n * copies, np.sqrt(n / 2), 3)
    own = rng.uniform(0.0, 0.05, n * copies)
    for commands in (cmds, _plans(rng, cmds, 4)):
        kw = dict(walls=walls, margin=0.01, backend=backend, **KW)
        batch = safe_times_detailed(poses, commands, radius=radii, own_margin=own, scene_size=n, **kw)
        for k in range(copies):
            part = slice(k * n, (k + 1) * n)
            alone = safe_times_detailed(poses[part], commands[part], radius=radii[part], own_margin=own[part], **kw)
            assert np.array_equal(batch.times[part], alone.times)
            assert np.array_equal(batch.limiter[part],
                                  np.where(alone.limiter >= 0, alone.limiter + k * n, alone.limiter))
        assert np.any(batch.limiter >= 0)


@pytest.mark.parametrize("n,side,n_walls", [(1, 1.0, 4), (2, 0.3, 2), (6, 1.0, 4), (86, 6.56, 4), (300, 12.0, 10)])
def test_backends_compute_the_same_safe_times_with_own_time_shifts(n, side, n_walls):
    """Per-robot own time shifts in [0, 0.25] or [0, 1] s (some zero, and a scalar), with and without own
    margins, commands and plans, mixed limits, the all-pairs and the tree paths, budgets
    64 and 3: the same times (1e-12 s), limiters and limiting sets; the shifts do bind."""
    rng = np.random.default_rng(800 + n)
    changed = 0
    for rep in range(4):
        poses, cmds, radii, walls = _scene(rng, n, side, n_walls)
        commands = _plans(rng, cmds, int(rng.integers(1, 9))) if rep % 2 else cmds
        # (rep 0: shifts below t* / w_max, where the shifted sets are still thin ellipses)
        shift = rng.uniform(0.0, 0.25 if rep == 0 else 1.0, n) * (rng.random(n) < 0.7) if rep < 3 else 0.4
        limits = dict(own_time_shift=shift, own_margin=rng.uniform(0.0, 0.05, n) if rep == 1 else 0.0)
        if rep >= 2:
            limits.update(v_max=rng.uniform(0.15, 0.3, n), w_max=rng.uniform(3.5, 7.0, n))
        for margin, max_iter in ((0.0, kernel.MAX_ITER), (0.02, 3)):
            got = _compare(poses, commands, radii, walls, margin, max_iter=max_iter, limits=limits)
            default = safe_times(poses, commands, radius=radii, walls=walls, margin=margin, max_iter=max_iter,
                                 backend="numpy", **{**KW, **limits, "own_time_shift": 0.0})
            if max_iter == kernel.MAX_ITER:
                assert np.all(got.times <= default)
            changed += int(np.sum(got.times < default))
    assert n < 2 or changed > 0


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_scenes_with_own_time_shifts_equal_each_scene_alone(backend):
    """scene_size with per-robot own time shifts (each scene its slice; the neighbour radius
    of the batch uses the largest shift of all): each scene gets what it gets alone."""
    rng = np.random.default_rng(79)
    n, copies = 70, 2  # above both backends' all-pairs sizes: the trees' paths
    poses, cmds, radii, walls = _scene(rng, n * copies, np.sqrt(n / 2), 3)
    shift = rng.uniform(0.0, 1.0, n * copies)
    shift[:n] *= 0.2  # the scenes' largest shifts differ
    for commands in (cmds, _plans(rng, cmds, 4)):
        kw = dict(walls=walls, margin=0.01, backend=backend, **KW)
        batch = safe_times_detailed(poses, commands, radius=radii, own_time_shift=shift, scene_size=n, **kw)
        for k in range(copies):
            part = slice(k * n, (k + 1) * n)
            alone = safe_times_detailed(poses[part], commands[part], radius=radii[part], own_time_shift=shift[part],
                                        **kw)
            assert np.array_equal(batch.times[part], alone.times)
            assert np.array_equal(batch.limiter[part],
                                  np.where(alone.limiter >= 0, alone.limiter + k * n, alone.limiter))
            assert np.array_equal(batch.limiter_disc[part], alone.limiter_disc, equal_nan=True)
        assert np.any(batch.limiter >= 0)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_one_infinite_arc_is_the_command_bit_for_bit(backend):
    """(N, 1, 3) plans with duration inf give the (N, 2) result bit for bit, report and all
    (the plan march with its arc clipping and switching runs for them; commands do not)."""
    rng = np.random.default_rng(31)
    for n, side, n_walls in ((2, 0.3, 2), (30, 2.0, 5), (120, 8.0, 6)):
        for rep in range(3):
            poses, cmds, radii, walls = _scene(rng, n, side, n_walls)
            plans = np.concatenate((cmds[:, None, :], np.full((n, 1, 1), np.inf)), axis=-1)
            kw = dict(radius=radii, walls=walls, margin=0.01 * rep, max_iter=(64, 4, 1)[rep], backend=backend, **KW)
            if rep == 1:
                kw.update(v_max=rng.uniform(0.15, 0.3, n), w_max=rng.uniform(3.5, 7.0, n))
            a = safe_times_detailed(poses, cmds, **kw)
            b = safe_times_detailed(poses, plans, **kw)
            for f in ("times", "limiter", "wall", "limiter_axes", "limiter_disc"):
                np.testing.assert_array_equal(getattr(b, f), getattr(a, f))
            assert (a.n_pairs, a.n_iterations) == (b.n_pairs, b.n_iterations)
            assert np.array_equal(safe_times(poses, plans, **kw), a.times)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_scenes_of_plans_equal_each_scene_alone(backend):
    """scene_size (the vector env's batched scenes) with plans: each scene gets what it gets alone."""
    rng = np.random.default_rng(77)
    n, copies = 12, 3
    poses, cmds, radii, walls = _scene(rng, n * copies, np.sqrt(n / 2), 3)
    plans = _plans(rng, cmds, 5)
    kw = dict(walls=walls, margin=0.01, backend=backend, **KW)
    batch = safe_times_detailed(poses, plans, radius=radii, scene_size=n, **kw)
    assert np.array_equal(safe_times(poses, plans, radius=radii, scene_size=n, **kw), batch.times)
    for k in range(copies):
        part = slice(k * n, (k + 1) * n)
        alone = safe_times_detailed(poses[part], plans[part], radius=radii[part], **kw)
        assert np.array_equal(batch.times[part], alone.times)
        assert np.array_equal(batch.limiter[part], np.where(alone.limiter >= 0, alone.limiter + k * n, alone.limiter))
    assert np.any(batch.limiter >= 0)
