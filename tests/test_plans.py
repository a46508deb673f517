"""The plan as data (safetime_env/plans.py): shapes, validation, and the path it describes
against an independent integration of the unicycle ODE."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safetime_env.plans import arc_start_poses, arc_start_times, as_plans, poses_along, single_arc


def _rk4_run(p, v, w, run, dt):
    """RK4 of x' = v cos phi, y' = v sin phi, phi' = omega for ``run`` s, steps <= dt."""
    steps = int(np.ceil(run / dt))
    h = run / steps if steps else 0.0
    f = lambda q: np.array([v * np.cos(q[2]), v * np.sin(q[2]), w])  # noqa: E731
    for _ in range(steps):
        k1 = f(p)
        k2 = f(p + 0.5 * h * k1)
        k3 = f(p + 0.5 * h * k2)
        k4 = f(p + h * k3)
        p = p + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return p


def _rk4(pose, plan, times, dt=1e-3):
    """Integrate the unicycle ODE with the plan's piecewise constant controls (the arc
    boundaries and the times ``times``, increasing, hit exactly), in one pass; the poses at
    ``times``."""
    p = np.array(pose, dtype=float)
    out = []
    t = 0.0
    pending = list(times)
    for v, w, d in list(plan) + [(0.0, 0.0, np.inf)]:
        end = t + d
        while pending and pending[0] <= end:
            nxt = pending.pop(0)
            p = _rk4_run(p, v, w, nxt - t, dt)
            t = nxt
            out.append(p)
        if not pending:
            break
        p = _rk4_run(p, v, w, end - t, dt)  # to the arc's end
        t = end
    return np.array(out)


def test_shapes_and_single_arcs():
    cmds = np.array([[0.2, 1.0], [-0.1, 0.0]])
    p = as_plans(cmds)
    assert p.shape == (2, 1, 3) and p.dtype == float
    assert np.array_equal(p, single_arc(cmds)) and np.all(p[:, 0, 2] == np.inf)
    assert np.array_equal(p[:, 0, :2], cmds)
    plans = np.zeros((3, 4, 3))
    assert as_plans(plans, n=3).shape == (3, 4, 3)
    assert as_plans(np.zeros((0, 2))).shape == (0, 1, 3)
    assert as_plans([[[1, 2, 3]]]).dtype == float  # ints are numbers
    t = arc_start_times(np.array([[[0.1, 0, 1.0], [0, 0, 0.0], [0, 0, np.inf], [1, 1, 2.0]]]))
    assert t.shape == (1, 5) and t[0].tolist() == [0.0, 1.0, 1.0, np.inf, np.inf]
    poses = np.array([[1.0, 2.0, 0.5], [0.0, 0.0, 0.0], [3.0, -1.0, 2.0]])
    plans = np.array([[[0.2, 1.0, 0.5], [0.1, 0.0, np.inf], [0.3, 0.3, 1.0]]] * 3)
    sp = arc_start_poses(poses, plans)
    assert sp.shape == (3, 4, 3) and np.array_equal(sp[:, 0], poses)
    assert np.all(np.isfinite(sp[:, :2])) and np.all(np.isnan(sp[:, 2:]))  # after the inf arc: NaN
    assert poses_along(poses, plans, 1.0).shape == (3, 3)
    assert poses_along(poses, plans, np.zeros((4, 5))).shape == (4, 5, 3, 3)


@pytest.mark.parametrize("bad,what", [
    (np.zeros((3, 3)), "shape"),
    (np.zeros((3, 2, 2)), "shape"),
    (np.zeros((3, 0, 3)), "K >= 1"),
    (np.zeros((3,)), "shape"),
    (np.array([[[np.nan, 0, 1]]]), "finite"),
    (np.array([[[0.1, np.inf, 1]]]), "finite"),
    (np.array([[[0.1, 0.0, np.nan]]]), "NaN"),
    (np.array([[[0.1, 0.0, -1e-9]]]), ">= 0"),
    (np.array([[[True, False, True]]]), "real numbers"),
    (np.array([[["a", "b", "c"]]]), "real numbers"),
    (np.array([[[1j, 0, 1]]]), "real numbers"),
    ("plan", "real numbers"),
])
def test_validation_names_commands(bad, what):
    with pytest.raises(ValueError, match="commands") as err:
        as_plans(bad)
    assert what in str(err.value)
    with pytest.raises(ValueError, match="one row per pose"):
        as_plans(np.zeros((2, 1, 3)), n=3)
    with pytest.raises(ValueError, match="t must be >= 0"):
        poses_along(np.zeros((1, 3)), as_plans(np.zeros((1, 2))), -1.0)


_arc = st.tuples(st.floats(-0.5, 0.5), st.floats(-8.0, 8.0),
                 st.one_of(st.just(0.0), st.floats(0.0, 0.05), st.floats(0.0, 1.5), st.just(np.inf)))


@settings(max_examples=25, deadline=None)
@given(st.lists(_arc, min_size=1, max_size=8), st.floats(-5, 5), st.floats(-5, 5), st.floats(-4, 4))
def test_poses_along_follows_the_unicycle_ode_and_is_continuous(plan, x, y, phi):
    pose = np.array([[x, y, phi]])
    plans = as_plans(np.array([plan]))
    starts = arc_start_times(plans)[0]
    total = starts[-1]
    t = np.array([0.0, 0.3, 1.1, 2.9, 4.0])
    got = poses_along(pose, plans, t)[:, 0]
    np.testing.assert_allclose(got, _rk4(pose[0], plan, t), atol=1e-8)
    # continuity at every finite arc boundary; the start poses are the path's
    sp = arc_start_poses(pose, plans)[0]
    for k, tb in enumerate(starts):
        if not np.isfinite(tb):
            assert np.all(np.isnan(sp[k]))
            continue
        around = poses_along(pose, plans, np.array([max(tb - 1e-9, 0.0), tb, tb + 1e-9]))[:, 0]
        np.testing.assert_allclose(around, np.broadcast_to(sp[k], (3, 3)), atol=1e-8)
        np.testing.assert_allclose(around[1], sp[k], rtol=0, atol=1e-12)
    if np.isfinite(total):  # after the plan: its final pose, standing still
        late = poses_along(pose, plans, np.array([total, total + 1.0, total + 100.0]))[:, 0]
        # exactly still after the end; at the end itself within rounding (total - start of
        # the last arc need not give its duration back exactly)
        assert np.array_equal(late[1], late[2])
        np.testing.assert_allclose(late[0], late[1], rtol=0, atol=1e-12)
        np.testing.assert_allclose(late[0], sp[-1], atol=1e-12)
