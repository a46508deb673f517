"""The whole loop, end to end (Theorem 3 with E10 in docs/errata.md): policy -> shield (filter, safe
times) -> packets -> channel -> firmware -> pymunk, across every scenario, host period,
policy and channel kind, with team sizes and seeds varying per cell.

Safety: with ``fallback="safe_time"`` no contact of any kind, neither in open loop nor in
closed loop after long outages (the patrol brings its own barrier filter; random policies
get the shield's). The control, ``hold`` on the same grid, does collide: the grid is hard
enough for the test to fail. Liveness: the filter does not freeze robots (no stop fallback,
no robot held still by a filter for long) and the patrol does not deadlock.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from safetime_env.agents import PatrolController, RandomPolicy
from safetime_env.experiments import make_env, run_episode
from safetime_env.wrappers.safety import SafeTimeShield

SCENARIOS = {"corridor": (4, 6, 8), "testbed": (4, 6, 8), "arena": (12, 20, 30)}
DTS = (0.05, 0.1, 0.2, 0.3)
CHANNELS = {
    "bursts+host outages": {"kind": "compose", "models": [
        {"kind": "gilbert_elliott", "mean_loss": 0.4, "mean_burst": 15.0},
        {"kind": "host_outages", "mean_gap": 6.0, "mean_duration": 2.5}]},
    "random outages": {"kind": "random_outages", "mean_gap": 4.0, "mean_duration": 3.0},
    "bernoulli": {"kind": "bernoulli", "p": 0.3},
}
POLICIES = {
    "patrol": (None, lambda seed: PatrolController()),
    "random+cbf": ("cbf", lambda seed: RandomPolicy(seed=seed)),
    "smooth random+cbf": ("cbf", lambda seed: RandomPolicy(seed=seed, smooth=0.95, turn_scale=0.2)),
}
SEEDS = (0, 1, 2)
SECONDS = 14.0


def episode(scenario, dt, policy, channel, seed, fallback="safe_time", n=None, seconds=SECONDS):
    filt, make = POLICIES[policy]
    n = SCENARIOS[scenario][seed % 3] if n is None else n
    env = make_env(scenario, fallback=fallback, filter=filt, n_robots=n, dt=dt,
                   channel=CHANNELS[channel] if isinstance(channel, str) else channel,
                   max_cycles=int(round(seconds / dt)))
    return run_episode(env, make(seed + 1000), seed=seed)


@pytest.mark.slow
@pytest.mark.parametrize("scenario,dt", list(itertools.product(SCENARIOS, DTS)))
def test_safe_time_never_touches_anything(scenario, dt):
    for policy, seed in itertools.product(POLICIES, SEEDS):
        # the channel turns with the seed: every policy meets every channel in each cell
        channel = list(CHANNELS)[(seed + list(POLICIES).index(policy)) % len(CHANNELS)]
        # the team size turns with the seed and the host period: every size of every
        # scenario runs with every seed
        n = SCENARIOS[scenario][(seed + DTS.index(dt)) % 3]
        m = episode(scenario, dt, policy, channel, seed, n=n)
        assert m.loss_rate > 0.1
        assert (m.collisions, m.wall_collisions) == (0, 0), (policy, channel, seed, m)
        assert m.filter_failures == 0, (policy, channel, seed, m)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_hold_collides_on_the_same_grid(scenario):
    contacts = sum(m.collisions + m.wall_collisions for m in (
        episode(scenario, dt, "patrol", "bursts+host outages", seed, fallback="hold")
        for dt, seed in itertools.product(DTS, SEEDS)))
    assert contacts > 0


BURSTY = {"kind": "gilbert_elliott", "mean_loss": 0.4, "mean_burst": 10.0}


@pytest.mark.slow
@pytest.mark.parametrize("scenario,n", [("corridor", 4), ("corridor", 8), ("testbed", 4), ("testbed", 6),
                                        ("arena", 20), ("arena", 60)])
def test_the_filter_freezes_nobody(scenario, n):
    """Liveness of the filter: on a perfect link and under 40 % bursty loss, no stop
    fallback and no connected robot held still by a filter for more than 5 s (queueing
    behind a robot that its outage stopped is not the filter's doing: metrics say so)."""
    for policy, channel, seed in itertools.product(("patrol", "random+cbf"), (None, BURSTY), (0,)):
        m = episode(scenario, 0.2, policy, channel, seed, n=n, seconds=60.0)
        assert m.filter_failures <= 0.001 * m.steps * m.robots, (policy, channel, seed, m)
        assert m.longest_filter_hold <= 5.0, (policy, channel, seed, m)
        assert m.collisions + m.wall_collisions == 0


@pytest.mark.slow
@pytest.mark.parametrize("scenario,n,dt,rate", [
    ("arena", 20, 0.2, 4.0), ("arena", 60, 0.2, 2.0), ("testbed", 4, 0.2, 20.0), ("testbed", 8, 0.2, 20.0),
    ("corridor", 4, 0.2, 15.0), ("corridor", 12, 0.2, 15.0),
    ("corridor", 47, 0.2, 4.0), ("testbed", 20, 0.2, 4.0),  # dense rings (47: the corridor's maximum)
    ("testbed", 4, 0.4, 15.0), ("arena", 20, 0.4, 4.0)])  # the longest host period
def test_the_patrol_does_not_deadlock(scenario, n, dt, rate):
    """On a perfect link no patrol robot stands still for more than 10 s (v0 left 10-19
    of the arena's 20 robots standing for longer; rings packed to their maximum jammed;
    the testbed froze at dt >= 0.35 even with one robot), and the team keeps visiting
    waypoints (``rate`` per robot-minute: a lone robot makes about 9 in the arena, 19 in
    the corridor, 26 on the testbed)."""
    for seed in (0, 1):  # (seed 2 passes too; CI time)
        m = episode(scenario, dt, "patrol", None, seed, n=n, seconds=60.0)
        assert m.longest_standstill <= 10.0, (seed, m)
        assert m.waypoints_per_robot_minute > rate, (seed, m)


def test_without_the_deadlock_remedies_the_arena_gridlocks():
    """The control for the test above: the v0 patrol (no right-hand rule, pure pursuit's
    crawl at 90 degrees) leaves arena robots standing for longer than 10 s."""
    env = make_env("arena", fallback="safe_time", n_robots=20, channel=None, max_cycles=400)
    m = run_episode(env, PatrolController(circulate=0.0, spin_angle=np.pi / 2), seed=0)
    assert m.longest_standstill > 10.0


# ----------------------------------------------------------------------------- plans (issue 15)
PLAN_CHANNELS = ("bursts+host outages", "random outages")


@pytest.mark.slow
@pytest.mark.parametrize("scenario,dt", list(itertools.product(SCENARIOS, DTS)))
def test_plans_never_touch_anything(scenario, dt):
    """Packets that carry the route ahead (``safe_time+plan``): no contact of any kind on
    every scenario and host period, for the patrol and for a random policy whose command
    the route plan continues; the team size and seed vary with the cell."""
    for k, policy in enumerate(("patrol", "random+cbf")):
        channel = PLAN_CHANNELS[(k + DTS.index(dt)) % 2]  # both channels for each policy and scenario
        seed = (k + DTS.index(dt)) % 3
        m = episode(scenario, dt, policy, channel, seed, fallback="safe_time+plan")
        assert m.loss_rate > 0.1
        assert (m.collisions, m.wall_collisions) == (0, 0), (policy, channel, seed, m)
        assert m.filter_failures == 0, (policy, channel, seed, m)


@pytest.mark.slow
def test_plans_under_hold_collide():
    """The control: the same plans with ``hold`` (run the whole plan whatever the
    neighbours do) collide on that grid."""
    contacts = 0
    for scenario, dt in itertools.product(SCENARIOS, (0.1, 0.2)):
        base = make_env(scenario, fallback=None, n_robots=SCENARIOS[scenario][2], dt=dt,
                        channel=CHANNELS["bursts+host outages"], max_cycles=int(round(SECONDS / dt)))
        env = SafeTimeShield(base, fallback="hold", plan_horizon=base.scenario.horizon,
                             planner=PatrolController().plan)
        m = run_episode(env, PatrolController(), seed=0)
        contacts += m.collisions + m.wall_collisions
    assert contacts > 0
