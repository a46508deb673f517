"""The shield's default margin under tracking noise (safetime_env.tracking_margin): safe
times certified from tracked poses off by the whole error bound, in the worst directions
drawn at random, are never later than the first contact of the *true* path with the *true*
neighbours' sets and the walls; the margin grows along the path, so short paths next to a
wall keep moving (on the testbed with heading noise and delay the constant margin froze
the patrol: 0 waypoints).
"""

from __future__ import annotations

import dataclasses
import doctest

import numpy as np
import pytest

from safetime_env import backend as backend_module
from safetime_env import patrol_v0, tracking_margin
from safetime_env import safetime as kernel
from safetime_env.agents import PatrolController, RandomPolicy
from safetime_env.delay import Tube
from safetime_env.experiments import run_episode
from safetime_env.host import HostView
from safetime_env.reachability import in_reachable_set
from safetime_env.scenarios import TRACKING_SIGMAS, make_scenario
from safetime_env.unicycle import arc_positions
from safetime_env.wrappers.fallbacks import CertifiedFallback
from safetime_env.wrappers.safety import SafeTimeShield

from geometry import segment_distance

V, W, L, R, DT = 0.254, 2 * np.pi, 2.0, 0.05, 0.1
SIDE = 1.2
WALLS = np.array([[[0, 0], [SIDE, 0]], [[SIDE, 0], [SIDE, SIDE]], [[SIDE, SIDE], [0, SIDE]], [[0, SIDE], [0, 0]]],
                 dtype=float)


@pytest.fixture(params=kernel.BACKENDS)
def backend(request, monkeypatch):
    """Both implementations of the certified kernel (for the tests that ask for it)."""
    monkeypatch.setattr(backend_module, "_DEFAULT", request.param)
    return request.param


def test_the_module_example_runs():
    assert doctest.testmod(tracking_margin).failed == 0


def _host(poses, sigma, sigma_h):
    n = len(poses)
    return HostView(agents=tuple(f"robot_{i}" for i in range(n)), time=0.0, dt=DT, poses=poses,
                    velocities=np.zeros((n, 2)), last_commands=np.zeros((n, 2)), last_safe_times=np.zeros(n),
                    radii=np.full(n, R), walls=WALLS, bounds=np.array([0.0, 0.0, SIDE, SIDE]), v_max=V, w_max=W,
                    horizon=L, routes=np.zeros((n, 1, 2)), next_waypoint=np.zeros(n, dtype=int),
                    tracking_noise=sigma, heading_noise=sigma_h, substeps=5)


def _scene(rng, n):
    """True poses, commands, and tracked poses off by the whole bound in random directions."""
    poses = np.c_[rng.uniform(0.1, SIDE - 0.1, (n, 2)), rng.uniform(-np.pi, np.pi, n)]
    commands = np.c_[rng.uniform(-V, V, n), rng.choice([0.0, 1.0], n, p=[0.3, 0.7]) * rng.uniform(-W, W, n)]
    sigma, sigma_h = float(rng.choice([0.0, 0.002])), float(rng.choice([0.01, 0.02, 0.03]))
    angle = rng.uniform(-np.pi, np.pi, n)
    tracked = poses.copy()
    tracked[:, :2] += TRACKING_SIGMAS * sigma * np.c_[np.cos(angle), np.sin(angle)]
    tracked[:, 2] += TRACKING_SIGMAS * sigma_h * rng.choice([-1.0, 1.0], n)
    return poses, commands, tracked, sigma, sigma_h


def _true_first_contact(poses, commands, mu):
    """The first grid time at which robot i's true centre is within 2 R of a neighbour's
    true set, or within R of a wall (inf: none)."""
    n = len(poses)
    path = arc_positions(poses, commands, mu)
    hit = segment_distance(path, WALLS).min(-1) <= R
    for j in range(n):
        others = np.arange(n) != j
        hit[others] |= in_reachable_set(path[others], mu[None, :], V, W, pose=poses[j][None, None, :],
                                        inflate=2 * R)
    return np.where(hit.any(1), mu[np.argmax(hit, axis=1)], np.inf)


def _safe_times(tracked, commands, sigma, sigma_h, margin=None):
    """The shield's default certificate from the tracked poses (or ``margin`` changed)."""
    host = _host(tracked, sigma, sigma_h)
    margin = tracking_margin.TrackingMargin.of(host) if margin is None else margin
    tube = Tube.exact(len(tracked)).with_tracking(margin)
    return CertifiedFallback().packets(host, commands, 0.0, tube=tube).times


def test_certified_from_tracked_poses_never_later_than_the_true_first_contact(backend):
    """Tracked poses off by the whole bound (4 sigma in position, in a random direction, and
    in heading, either sign): never late against the truth. The same scenes without the
    heading part's growth (the clearance at mu = 0 for every mu), or without any margin, are
    late: the growth is what covers a turned path."""
    rng = np.random.default_rng(0)
    mu = np.linspace(0.0, L, 2001)
    late = late_no_growth = late_none = robots = 0
    scenes = 0
    while scenes < 60:
        n = int(rng.integers(2, 5))
        poses, commands, tracked, sigma, sigma_h = _scene(rng, n)
        first = _true_first_contact(poses, commands, mu)
        if np.any(first == 0.0):
            continue  # touching at the start: not a scene (safe time 0, tested elsewhere)
        scenes += 1
        robots += n
        s = _safe_times(tracked, commands, sigma, sigma_h)
        late += int(np.sum(s > first + 1e-9))
        full = tracking_margin.TrackingMargin.of(_host(tracked, sigma, sigma_h))
        assert full is not None
        frozen = dataclasses.replace(full, own_growth=np.zeros(n), set_growth=0.0)
        late_no_growth += int(np.sum(_safe_times(tracked, commands, sigma, sigma_h, frozen) > first + 1e-9))
        nothing = dataclasses.replace(frozen, own_offset=np.zeros(n), set_offset=np.zeros(n))
        late_none += int(np.sum(_safe_times(tracked, commands, sigma, sigma_h, nothing) > first + 1e-9))
    assert late == 0
    # (the counts docs/safety.md cites; the same on both backends)
    assert (late_no_growth, late_none, robots) == (31, 65, 177)


def test_never_shorter_than_the_constant_margins_safe_time(backend):
    """The last level is the horizon, where the growing clearance from robots equals the
    constant margin (and the one from walls is smaller): every safe time is at least the
    constant margin's, and most are longer."""
    rng = np.random.default_rng(5)
    gains = []
    for _ in range(100):
        n = int(rng.integers(2, 8))
        _, commands, tracked, sigma, sigma_h = _scene(rng, n)
        constant = 2 * TRACKING_SIGMAS * (sigma + sigma_h * V * L)
        old = CertifiedFallback().packets(_host(tracked, sigma, sigma_h), commands, constant).times
        gains.append(_safe_times(tracked, commands, sigma, sigma_h) - old)
    gains = np.concatenate(gains)
    assert gains.min() >= -1e-12 and np.median(gains) > 0.05, (gains.min(), np.median(gains))


def test_the_growing_margin_equals_the_constant_one_at_the_horizon_and_is_smaller_before():
    for name, kw in (("testbed", {}), ("corridor", {"a_max": 0.5}), ("arena", {"n_robots": 6, "a_max": 0.3})):
        env = patrol_v0.parallel_env(scenario=name, tracking_noise=0.002, heading_noise=0.015, **kw)
        env.reset(seed=0)
        host, sc = env.host_view(), env.unwrapped.scenario
        margin = tracking_margin.TrackingMargin.of(host)
        assert margin is not None
        assert margin.pairs(sc.horizon) == pytest.approx(np.full(sc.n_robots, sc.shield_margin), rel=1e-12)
        assert np.all(margin.pairs(0.5 * sc.horizon) < sc.shield_margin)
        assert np.all(margin.walls(sc.horizon) < margin.pairs(sc.horizon))  # walls do not move
    assert make_scenario("testbed").shield_margin == 0.0
    # the README's figure: at 0.02 rad the constant margin is 0.144 m of the testbed's 0.16 m
    noisy = make_scenario("testbed", heading_noise=0.02)
    assert noisy.shield_margin == pytest.approx(0.144)
    assert noisy.corridor_width / 2 - noisy.radius - noisy.wall_radius == pytest.approx(0.16)


def test_a_margin_given_by_the_caller_is_the_whole_margin():
    env = patrol_v0.parallel_env(scenario="testbed", heading_noise=0.02)
    shield = SafeTimeShield(env, margin=0.05)
    shield.reset(seed=0)
    assert shield.tracking_margin is None and shield.margin == 0.05
    default = SafeTimeShield(patrol_v0.parallel_env(scenario="testbed", heading_noise=0.02))
    default.reset(seed=0)
    assert default.tracking_margin is not None
    assert default.margin == pytest.approx(default.unwrapped.scenario.shield_margin)


@pytest.mark.parametrize("policy", ["patrol", "random+cbf"])
def test_the_testbed_with_heading_noise_and_delay_moves_and_touches_nothing(policy):
    """The constant margin (0.144 m of the testbed's 0.16 m wall clearance at 0.02 rad)
    froze the patrol here under delay: 0.0 waypoints/robot-min on both seeds
    (`sensing v1`, `tracking_margin` absent); the growing one lets it patrol."""
    runs = []
    for seed in (0, 1):
        env = patrol_v0.parallel_env(
            scenario="testbed", dt=0.1, tracking_noise=0.0015, heading_noise=0.02, max_cycles=150,
            channel={"kind": "compose", "models": [{"kind": "gilbert_elliott", "mean_loss": 0.3, "mean_burst": 10.0},
                                                   {"kind": "delay", "mean": 0.05, "jitter": 0.04}]},
            max_delay=0.09)
        env = SafeTimeShield(env, filter="cbf" if policy == "random+cbf" else None)
        agent = PatrolController() if policy == "patrol" else RandomPolicy(seed=seed + 7, smooth=0.8)
        runs.append(run_episode(env, agent, seed=seed))
    assert sum(m.collisions + m.wall_collisions for m in runs) == 0
    if policy == "patrol":
        assert min(m.waypoints_per_robot_minute for m in runs) > 15.0


def test_a_rule_of_ones_own_keeps_the_constant_margin():
    """A rule written against the v1 tube (it reads offset and growth only) would lose the
    clearance round the neighbours' sets if handed the tracking as tube widths: it gets the
    constant margin instead, even when it certifies delay."""
    from safetime_env.wrappers.fallbacks import FallbackRule, PacketTimes

    class Recording(FallbackRule):
        name = "recording"
        certifies_delay = True

        def __init__(self) -> None:
            self.margins: list[float] = []

        def packets(self, host, commands, margin, scene_size=None, tube=None):
            self.margins.append(margin)
            return PacketTimes(np.zeros(host.n_robots), np.full(host.n_robots, -1))

    rule = Recording()
    env = SafeTimeShield(patrol_v0.parallel_env(scenario="testbed", heading_noise=0.02, max_delay=0.05,
                                                channel={"kind": "delay", "mean": 0.02, "jitter": 0.02}),
                         fallback=rule)
    env.reset(seed=0)
    env.step({agent: np.zeros(2, dtype=np.float32) for agent in env.agents})
    assert rule.margins and rule.margins == pytest.approx([env.unwrapped.scenario.shield_margin] * len(rule.margins))
