"""Plans in packets (issue 15): how the host builds them (safetime_env.planning), the route
planner (PatrolController.plan), the shield's options, and that the path the firmware runs
is the path the kernel certifies."""

from __future__ import annotations

import math

import numpy as np
import pytest

from safetime_env import patrol_v0
from safetime_env.agents import PatrolController
from safetime_env.comms import Scripted
from safetime_env.planning import build_plans, on_grid, remaining_plan
from safetime_env.plans import poses_along
from safetime_env.wrappers.safety import SafeTimeShield

INF = math.inf


def test_on_grid_rounds_the_ends_not_the_durations():
    plans = np.array([[[0.1, 0.0, 0.013], [0.1, 0.0, 0.013], [0.1, 0.0, 0.013], [0.2, 0.0, INF]]])
    got = on_grid(plans, 0.01)[0, :, 2]
    # ends 0.013, 0.026, 0.039 -> 0.01, 0.03, 0.04: durations 0.01, 0.02, 0.01, inf
    assert np.allclose(got[:3], [0.01, 0.02, 0.01]) and got[3] == INF
    assert np.allclose(np.cumsum(got[:3]) / 0.01, np.round(np.cumsum(got[:3]) / 0.01))


def test_remaining_plan_drops_what_has_run():
    plans = np.array([[[0.1, 0.0, 0.2], [0.2, 1.0, 0.3], [0.0, 0.0, INF]]])
    got = remaining_plan(plans, np.array([0.25]))[0, :, 2]
    assert np.allclose(got, [0.0, 0.25, INF])


def _env(**kw):
    options = dict(scenario="corridor", n_robots=4, max_cycles=200)
    options.update(kw)
    return patrol_v0.parallel_env(**options)


def test_build_plans_starts_with_the_command_and_ends_at_the_horizon():
    env = _env()
    env.reset(seed=1)
    host = env.host_view()
    ctrl = PatrolController()
    commands = ctrl.commands(host)
    plans = build_plans(host, commands, 2.0, ctrl.plan)
    h = host.dt / host.substeps
    assert plans.shape == (4, 1 + ctrl.plan_arcs, 3)
    assert np.array_equal(plans[:, 0, :2], commands) and np.all(plans[:, 0, 2] == host.dt)
    ends = np.cumsum(plans[:, :, 2], axis=1)
    assert np.allclose(ends[:, -1], 2.0)
    assert np.allclose(ends / h, np.round(ends / h), atol=1e-9)  # boundaries on the sub-step grid
    assert np.all(np.abs(plans[:, :, 0]) <= host.v_max + 1e-12) and np.all(np.abs(plans[:, :, 1]) <= host.w_max + 1e-12)


def test_the_route_plan_follows_the_route_and_visits_waypoints():
    """Run the plan open-loop from the start: it passes within the waypoint radius of the
    next waypoints (the plan is the patrol, not a straight line off the route)."""
    env = _env(n_robots=1)
    env.reset(seed=3)
    host = env.host_view()
    ctrl = PatrolController(plan_arcs=40)
    plan = ctrl.plan(host, host.poses, 12.0)
    t = np.linspace(0.0, 12.0, 1201)
    xy = poses_along(host.poses, plan, t)[:, 0, :2]
    route = host.routes[0]
    k = host.next_waypoint[0]
    visited = 0
    for j in range(len(route)):
        target = route[(k + j) % len(route)]
        if np.min(np.hypot(*(xy - target).T)) < host.waypoint_radius:
            visited += 1
        else:
            break
    assert visited >= 2, visited
    # the single command run for 12 s leaves the corridor's route far behind
    single = poses_along(host.poses, plan[:, :1, :] * [1, 1, 0] + [0, 0, INF], t)[:, 0, :2]
    assert np.max(np.hypot(*(single - xy).T)) > 0.3


def test_the_shield_checks_its_plan_options():
    with pytest.raises(ValueError, match="needs a planner"):
        SafeTimeShield(_env(), plan_horizon=2.0)
    with pytest.raises(ValueError, match="only used with plan_horizon"):
        SafeTimeShield(_env(), planner=PatrolController().plan)
    with pytest.raises(ValueError, match="at least the host period"):
        SafeTimeShield(_env(), plan_horizon=0.01, planner=PatrolController().plan)
    with pytest.raises(ValueError, match="thesis"):
        SafeTimeShield(_env(), fallback="thesis", plan_horizon=2.0, planner=PatrolController().plan)
    with pytest.raises(ValueError, match="plan_horizon"):
        SafeTimeShield(_env(), plan_horizon=-1.0, planner=PatrolController().plan)
    shield = SafeTimeShield(_env(), plan_horizon=2.0, planner=lambda host, start, horizon: np.zeros((3, 1, 3)))
    obs, _ = shield.reset(seed=0)
    with pytest.raises(ValueError, match="planner"):
        shield.step(PatrolController().act(obs, shield.unwrapped.host_view()))


def test_the_env_refuses_plans_that_do_not_start_with_the_action():
    env = _env()
    obs, _ = env.reset(seed=0)
    actions = {a: np.zeros(2, dtype=np.float32) for a in env.agents}
    env.set_safe_times(np.zeros(4), plans=np.array([[[0.1, 0.0, 1.0]]] * 4))
    with pytest.raises(ValueError, match="must start with the commands"):
        env.step(actions)


def test_the_path_run_is_the_plan_sent():
    """One robot, exact tracking, its packets lost after the first period: under ``hold`` it
    runs the whole plan it received, and its pose follows the plan (pymunk's sub-steps land
    on the arcs: the path certified is the path run)."""
    base = _env(n_robots=1, channel=Scripted(((0, 0.1, INF),)), max_cycles=40)
    ctrl = PatrolController()
    shield = SafeTimeShield(base, fallback="hold", plan_horizon=3.0, planner=ctrl.plan)
    obs, _ = shield.reset(seed=2)
    host = base.host_view()
    start = host.poses.copy()
    obs, *_ = shield.step(ctrl.act(obs, host))
    plan = shield.last_plans
    assert plan is not None
    for k in range(1, 35):
        obs, *_ = shield.step(ctrl.act(obs, base.host_view()))
        t = (k + 1) * host.dt
        want = poses_along(start, plan, np.array([t]))[0, 0]
        got = base.host_view().poses[0]
        assert np.allclose(got[:2], want[:2], atol=1e-6), (k, got, want)
    # 3.5 s: the plan (3 s) is over and the robot stands still
    assert np.allclose(base.host_view().velocities[0], 0.0, atol=1e-9)


def test_the_picture_draws_the_rest_of_the_plan_to_where_the_safe_time_ends():
    """An open-loop robot's path in the frame is its plan from where it is now (not the
    straight continuation of its command), ending at its safe time's end."""
    base = _env(n_robots=1, channel=Scripted(((0, 0.1, INF),)), max_cycles=40)
    ctrl = PatrolController()
    shield = SafeTimeShield(base, fallback=1.6, plan_horizon=3.0, planner=ctrl.plan)
    obs, _ = shield.reset(seed=2)
    start = base.host_view().poses.copy()
    obs, *_ = shield.step(ctrl.act(obs, base.host_view()))
    plan = shield.last_plans
    for _ in range(3):  # 0.8 s into the plan, open-loop since 0.2 s
        obs, *_ = shield.step(ctrl.act(obs, base.host_view()))
    frame = base.render_frame()
    path = frame.paths[0]
    assert frame.path_ends[0] and np.all(np.isfinite(path))
    want = poses_along(start, plan, np.array([0.8, 1.6]))[:, 0, :2]
    assert np.allclose(path[0], want[0], atol=1e-6) and np.allclose(path[-1], want[1], atol=1e-6)
    # the plan turns: the command's straight continuation ends elsewhere
    cmd = plan[:, :1, :] * [1, 1, 0] + [0, 0, INF]
    straight = poses_along(poses_along(start, plan, np.array([0.8]))[0], cmd, np.array([0.8]))[0, 0, :2]
    assert np.hypot(*(straight - want[1])) > 1e-3


def test_a_refused_set_safe_times_changes_nothing():
    """Every argument is checked before any is kept: plans that pass, with safe times that
    do not, leave the next packets as they were (no plan, the earlier safe times)."""
    env = _env()
    env.reset(seed=0)
    env.set_safe_times(np.full(4, 0.7))
    plans = np.array([[[0.0, 0.0, 1.0]]] * 4)
    with pytest.raises(ValueError, match="safe_times"):
        env.set_safe_times(np.full(4, np.nan), plans=plans)
    with pytest.raises(ValueError, match="ellipses"):
        env.set_safe_times(np.zeros(4), np.zeros((4, 4)), plans=plans)
    env.step({a: np.zeros(2, dtype=np.float32) for a in env.agents})  # no plan pending: no refusal
    assert env.host_view().last_safe_times.tolist() == [0.7] * 4
