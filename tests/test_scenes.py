"""Independent scenes in one call (``scene_size``, for the vector env): the safe-time
kernel and the barrier filter give every scene exactly what it gets alone, bit for bit, on
both implementations, for small scenes (all pairs) and large ones (a cKDTree per scene)."""

from __future__ import annotations

import numpy as np
import pytest

from safetime_env.safetime import safe_times_detailed
from safetime_env.scenarios import make_scenario
from safetime_env.wrappers import cbf
from safetime_env.wrappers.cbf import BarrierParams, barrier_filter


def scenes(name, n, copies, seed):
    sc = make_scenario(name, n_robots=n)
    rng = np.random.default_rng(seed)
    poses = np.concatenate([sc.initial_conditions(np.random.default_rng(seed + k))[0] for k in range(copies)])
    poses[:, :2] += rng.normal(0.0, 0.02, (len(poses), 2))  # some pairs inside the barrier
    commands = rng.uniform(-1, 1, (len(poses), 2)) * [sc.v_max, sc.w_max]
    return sc, poses, commands


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize("name,n", [("corridor", 6), ("arena", 20), ("arena", 80)])
def test_safe_times_of_scenes_equal_each_scene_alone(backend, name, n):
    copies = 3
    sc, poses, commands = scenes(name, n, copies, 5)
    kw = dict(v_max=sc.v_max, w_max=sc.w_max, radius=sc.radius, horizon=sc.horizon, walls=sc.walls,
              margin=0.01, backend=backend)
    batch = safe_times_detailed(poses, commands, scene_size=n, **kw)
    for k in range(copies):
        part = slice(k * n, (k + 1) * n)
        alone = safe_times_detailed(poses[part], commands[part], **kw)
        assert np.array_equal(batch.times[part], alone.times)
        assert np.array_equal(batch.limiter[part], np.where(alone.limiter >= 0, alone.limiter + k * n, alone.limiter))
        assert np.array_equal(batch.wall[part], alone.wall)
        np.testing.assert_array_equal(batch.limiter_axes[part], alone.limiter_axes)
    with pytest.raises(ValueError, match="scene_size"):
        safe_times_detailed(poses, commands, scene_size=n + 1, **kw)


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize("name,n", [("corridor", 6), ("arena", 20), ("arena", 80)])
def test_filter_of_scenes_equals_each_scene_alone(monkeypatch, compiled, name, n):
    monkeypatch.setattr(cbf, "_JIT_FILTER", None if compiled else False)
    copies = 3
    sc, poses, commands = scenes(name, n, copies, 9)
    kw = dict(radii=sc.radius, walls=sc.walls, v_max=sc.v_max, w_max=sc.w_max, dt=sc.dt, params=BarrierParams())
    out, rep = barrier_filter(poses, commands, scene_size=n, **kw)
    changed = 0
    for k in range(copies):
        part = slice(k * n, (k + 1) * n)
        alone, arep = barrier_filter(poses[part], commands[part], **kw)
        assert np.array_equal(out[part], alone)
        for field in ("active", "failed", "recovering", "clearance"):
            assert np.array_equal(getattr(rep, field)[part], getattr(arep, field))
        changed += int(arep.active.sum())
    assert changed > 0


def test_scenes_do_not_interact():
    """Copies placed on top of each other: no constraint crosses from one to the other."""
    sc = make_scenario("arena", n_robots=10)
    poses = sc.initial_conditions(np.random.default_rng(0))[0]
    both = np.concatenate((poses, poses))
    cmds = np.tile([[sc.v_max, 0.0]], (20, 1))
    kw = dict(v_max=sc.v_max, w_max=sc.w_max, radius=sc.radius, horizon=sc.horizon, walls=sc.walls)
    together = safe_times_detailed(both, cmds, **kw).times
    apart = safe_times_detailed(both, cmds, scene_size=10, **kw).times
    assert np.all(together == 0.0) and np.all(apart > 0.0)
