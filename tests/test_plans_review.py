"""Review of plans in packets (issue 15): holes found in review, each with its test.

Every robot's safe time certifies its own plan against the *neighbours' reachable sets*,
which assume each neighbour keeps its own limits (``|v| <= v_max_j``, ``|omega| <=
w_max_j``); the default margin assumes a path no longer than ``v_max L``. The env clips
actions to the limits, but a plan's later arcs went to the firmware (and pymunk, which
does not clip) as the planner made them: a planner faster than the robot broke the other
robots' certificates.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from safetime_env import patrol_v0
from safetime_env.agents import PatrolController
from safetime_env.comms import Scripted
from safetime_env.planning import build_plans
from safetime_env.wrappers.safety import SafeTimeShield

INF = math.inf
TEAM = {"radius": [0.05, 0.06, 0.05], "v_max": [0.1, 0.2, 0.15], "w_max": [1.0, 2.0, 1.5]}


def _too_fast(host, start, horizon):
    """A planner that ignores the robots' limits: 5 x v_max and 5 x w_max, both signs."""
    n = host.n_robots
    arcs = np.empty((n, 4, 3))
    arcs[:, :, 0] = 5.0 * np.asarray(host.v_max)[..., None] * np.array([1.0, -1.0, 1.0, -1.0])
    arcs[:, :, 1] = 5.0 * np.asarray(host.w_max)[..., None] * np.array([1.0, 1.0, -1.0, 0.0])
    arcs[:, :, 2] = horizon / 4
    return arcs


def test_build_plans_keeps_every_arc_within_each_robots_limits():
    env = patrol_v0.parallel_env(scenario="corridor", n_robots=3, team=TEAM)
    env.reset(seed=0)
    host = env.host_view()
    commands = PatrolController().commands(host)
    plans = build_plans(host, commands, 2.0, _too_fast)
    vm, wm = np.asarray(TEAM["v_max"])[:, None], np.asarray(TEAM["w_max"])[:, None]
    assert np.all(np.abs(plans[:, :, 0]) <= vm) and np.all(np.abs(plans[:, :, 1]) <= wm)
    assert np.array_equal(plans[:, 0, :2], commands)  # the period's command as it was
    assert np.any(np.abs(plans[:, 1:, 0]) == vm)  # clipped to the limit, not dropped


def test_the_env_refuses_plans_beyond_the_robots_limits():
    env = patrol_v0.parallel_env(scenario="corridor", n_robots=3, team=TEAM)
    env.reset(seed=0)
    plans = np.zeros((3, 2, 3))
    plans[:, :, 2] = 1.0
    plans[1, 1, 0] = 0.25  # robot 1's v_max is 0.2
    with pytest.raises(ValueError, match="limits"):
        env.set_safe_times(np.zeros(3), plans=plans)
    plans[1, 1, 0] = 0.2
    plans[2, 1, 1] = -1.6  # robot 2's w_max is 1.5
    with pytest.raises(ValueError, match="limits"):
        env.set_safe_times(np.zeros(3), plans=plans)
    plans[2, 1, 1] = -1.5
    env.set_safe_times(np.zeros(3), plans=plans)  # at the limits: fine


def test_a_robot_on_a_too_fast_plan_moves_no_faster_than_its_limit():
    """Its packets lost after the first period, under ``hold`` it runs the plan: at most
    v_max per second (before the fix, 5 v_max)."""
    base = patrol_v0.parallel_env(scenario="corridor", n_robots=1, channel=Scripted(((0, 0.1, INF),)),
                                  max_cycles=20)
    shield = SafeTimeShield(base, fallback="hold", plan_horizon=2.0, planner=_too_fast)
    obs, _ = shield.reset(seed=0)
    zero = {a: np.zeros(2, dtype=np.float32) for a in base.agents}
    v_max, dt = base.scenario.v_max, base.scenario.dt
    for _ in range(10):
        before = base.unwrapped._world.poses.copy()
        shield.step(zero)
        step = np.hypot(*(base.unwrapped._world.poses[0, :2] - before[0, :2]))
        assert step <= v_max * dt * (1 + 1e-9), step / (v_max * dt)
