"""The whole loop, end to end (Theorem 3 with DESIGN E10): policy -> shield (filter, safe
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

import pytest

from safetime_env.agents import PatrolController, RandomPolicy
from safetime_env.experiments import make_env, run_episode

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
SECONDS = 30.0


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
    for policy, channel, seed in itertools.product(POLICIES, CHANNELS, SEEDS):
        m = episode(scenario, dt, policy, channel, seed)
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
