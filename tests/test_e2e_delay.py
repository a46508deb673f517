"""End to end under packet delay (E11, issue 14): delay with jitter above the host period
(packets overtake each other), bursty loss plus host outages, every scenario and host period,
the patrol and random+cbf, mixed teams: ``safe_time`` (the tube and the closed-loop guard of
safetime_env.delay) touches nothing. On the same grid ``hold`` and the delay-unaware safe
times (``CertifiedFallback(delay_aware=False)``: certified as if each packet took effect at
its stamp) do collide, so the test can fail; and the robots keep moving.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from safetime_env import patrol_v0
from safetime_env.agents import PatrolController, RandomPolicy
from safetime_env.experiments import run_episode
from safetime_env.wrappers.fallbacks import CertifiedFallback
from safetime_env.wrappers.safety import SafeTimeShield

SCENARIOS = {"corridor": (4, 6), "testbed": (4, 5), "arena": (12, 20)}
DTS = (0.05, 0.1, 0.2, 0.3)
# (mean, jitter) s: the first two spread wider than a host period of 0.05-0.1 s (reordering)
DELAYS = ((0.04, 0.11), (0.08, 0.07), (0.02, 0.03))
LOSSES = {
    "bursts+host outages": [{"kind": "gilbert_elliott", "mean_loss": 0.4, "mean_burst": 15.0},
                            {"kind": "host_outages", "mean_gap": 6.0, "mean_duration": 2.5}],
    "random outages": [{"kind": "random_outages", "mean_gap": 4.0, "mean_duration": 3.0}],
}
POLICIES = ("patrol", "random+cbf")
SEEDS = (0, 1)
SECONDS = 10.0


def _team(n: int, seed: int) -> dict:
    """A mixed team: radii 0.04-0.07 m, v_max 0.15-0.3 m/s (issue 14's range)."""
    rng = np.random.default_rng(seed)
    return {"radius": rng.uniform(0.04, 0.07, n).round(3).tolist(),
            "v_max": rng.uniform(0.15, 0.3, n).round(3).tolist()}


def episode(scenario: str, dt: float, policy: str, loss: str, seed: int, fallback: object = "safe_time",
            delay: tuple[float, float] | None = None, team: bool | None = None,
            accel: tuple[float | None, float | None] = (None, None)):
    n = SCENARIOS[scenario][seed % 2]
    mean, jitter = DELAYS[(seed + DTS.index(dt)) % len(DELAYS)] if delay is None else delay
    models = [*LOSSES[loss]] + ([{"kind": "delay", "mean": mean, "jitter": jitter}] if mean + jitter > 0 else [])
    team = (seed + POLICIES.index(policy)) % 2 == 1 if team is None else team
    env = patrol_v0.parallel_env(scenario=scenario, n_robots=n, dt=dt, channel={"kind": "compose", "models": models},
                                 max_delay=mean + jitter, max_cycles=int(round(SECONDS / dt)),
                                 team=_team(n, seed) if team else None, a_max=accel[0], alpha_max=accel[1])
    env = SafeTimeShield(env, fallback=fallback, filter="cbf" if policy == "random+cbf" else None)
    agent = PatrolController() if policy == "patrol" else RandomPolicy(seed=seed + 1000)
    return run_episode(env, agent, seed=seed)


def _contacts(m) -> int:
    return m.collisions + m.wall_collisions


@pytest.mark.slow
@pytest.mark.parametrize("scenario,dt", list(itertools.product(SCENARIOS, DTS)))
def test_safe_time_never_touches_anything_under_delay(scenario: str, dt: float) -> None:
    for seed in SEEDS:  # the policy and the loss turn with the seed and the host period
        policy = POLICIES[(seed + DTS.index(dt)) % 2]
        loss = list(LOSSES)[(seed + DTS.index(dt) // 2) % 2]
        m = episode(scenario, dt, policy, loss, seed)
        assert m.loss_rate > 0.1
        assert _contacts(m) == 0, (policy, loss, seed, m)
        assert m.filter_failures == 0, (policy, loss, seed, m)


@pytest.mark.slow
def test_hold_and_the_delay_unaware_safe_times_collide_on_the_same_grid() -> None:
    cells = list(itertools.product(("corridor", "testbed"), (0.05, 0.1, 0.2), POLICIES, SEEDS))
    unaware = CertifiedFallback(delay_aware=False)
    hold = sum(_contacts(episode(s, dt, p, "bursts+host outages", seed, fallback="hold"))
               for s, dt, p, seed in cells[::3])
    unaware_contacts = sum(_contacts(episode(s, dt, p, "bursts+host outages", seed, fallback=unaware))
                           for s, dt, p, seed in cells)
    assert hold > 0
    assert unaware_contacts > 0


@pytest.mark.slow
@pytest.mark.parametrize("scenario,n", [("corridor", 4), ("testbed", 4), ("arena", 20)])
def test_delay_alone_costs_little_liveness(scenario: str, n: int) -> None:
    """A link that delays by up to 0.15 s (jitter above the period) but loses nothing: the
    patrol keeps its waypoint rate (mean of two seeds) within 15 % of the undelayed one and
    nobody stands still for long (measured, undelayed -> delayed: corridor 19.3 -> 19.1,
    testbed 25.9 -> 25.5, arena 5.5 -> 4.8 waypoints/robot-min; standstill <= 0.8 s)."""
    rates = np.zeros((2, 2))
    for seed in (0, 1):
        for k, (channel, max_delay) in enumerate(((None, 0.0), ({"kind": "delay", "mean": 0.08, "jitter": 0.07},
                                                                0.15))):
            env = SafeTimeShield(patrol_v0.parallel_env(scenario=scenario, n_robots=n, dt=0.1, channel=channel,
                                                        max_delay=max_delay, max_cycles=400))
            m = run_episode(env, PatrolController(), seed=seed)
            assert _contacts(m) == 0
            assert m.longest_standstill <= 8.0, (channel, seed, m)
            rates[seed, k] = m.waypoints_per_robot_minute
    assert rates[:, 1].mean() >= 0.85 * rates[:, 0].mean(), rates


# ----------------------------------------------------------------------------- inertia (E12)
ACCELS = ((0.3, None), (0.6, 6.0), (1.0, 20.0))


@pytest.mark.slow
@pytest.mark.parametrize("scenario,accel", list(itertools.product(SCENARIOS, ACCELS)))
def test_safe_time_never_touches_anything_with_inertia(scenario: str, accel: tuple) -> None:
    """Braking robots (a_max 0.3-1 m/s^2), with and without delay, every host period."""
    for seed in SEEDS:  # the policy, dt and delay turn with the seed and the bound
        policy = POLICIES[(seed + ACCELS.index(accel)) % 2]
        dt = (0.05, 0.1, 0.2)[(seed + 2 * ACCELS.index(accel)) % 3]
        delay = (0.0, 0.0) if seed == 0 else DELAYS[1]
        m = episode(scenario, dt, policy, "bursts+host outages", seed, delay=delay, accel=accel)
        assert _contacts(m) == 0, (dt, policy, seed, delay, m)
        assert m.filter_failures == 0, (dt, policy, seed, m)


@pytest.mark.slow
def test_braking_unaware_safe_times_collide() -> None:
    """The control: the same safe times without the braking path (CertifiedFallback with
    delay_aware=False ignores delay and inertia alike) collide on the testbed."""
    unaware = CertifiedFallback(delay_aware=False)
    contacts = sum(_contacts(episode("testbed", dt, "patrol", "bursts+host outages", seed, fallback=unaware,
                                     delay=(0.0, 0.0), accel=(0.3, None))) for dt, seed in
                   itertools.product((0.05, 0.1), SEEDS))
    assert contacts > 0


@pytest.mark.slow
@pytest.mark.parametrize("scenario,n", [("corridor", 4), ("testbed", 4), ("arena", 20)])
def test_inertia_alone_leaves_the_patrol_moving(scenario: str, n: int) -> None:
    """A perfect link, braking robots: nobody stands still for long and the waypoint rate
    stays a fair share of the instant model's (benchmarks/bench_inertia.py, dt = 0.1 s, two
    seeds, instant -> a_max = 0.3 / 0.6 / 1.0: corridor 19.5 -> 14.2 / 19.5 / 19.5, testbed
    26.0 -> 14.0 / 19.5 / 26.0, arena 4.9 -> 2.0 / 3.5 / 4.4; the price of the certificate,
    docs/delay.md)."""
    floors = {0.3: 0.25, 1.0: 0.7}  # (arena, 30 s: 0.28 and 0.79 of the instant rate; 0.6: 0.55)
    for seed in (1,):
        base = None
        for a in (None, 0.3, 1.0):
            env = SafeTimeShield(patrol_v0.parallel_env(scenario=scenario, n_robots=n, dt=0.1, channel=None, a_max=a,
                                                        alpha_max=None if a is None else 10 * a, max_cycles=300))
            m = run_episode(env, PatrolController(), seed=seed)
            assert _contacts(m) == 0
            assert m.longest_standstill <= 5.0, (a, seed, m)
            if a is None:
                base = m.waypoints_per_robot_minute
            else:
                assert m.waypoints_per_robot_minute >= floors[a] * base, (a, seed, m.waypoints_per_robot_minute, base)


def test_packets_overtake_each_other_on_the_grid_s_channels() -> None:
    """Reordering happens: a packet stamped later arrives before an earlier one (channel
    truth, infos['delay']), and the firmware then runs the newer one."""
    env = patrol_v0.parallel_env(scenario="corridor", dt=0.05, max_delay=0.15, max_cycles=200,
                                 channel={"kind": "delay", "mean": 0.04, "jitter": 0.11})
    env = SafeTimeShield(env)
    obs, _ = env.reset(seed=0)
    policy = PatrolController()
    delays = []
    while env.agents:
        obs, _, _, _, infos = env.step(policy.act(obs, env.unwrapped.host_view()))
        delays.append([infos[a]["delay"] for a in env.unwrapped.possible_agents])
    d = np.array(delays)
    stamps = np.arange(len(d))[:, None] * 0.05
    arrival = stamps + d
    overtaken = arrival[:-1] > arrival[1:]
    assert overtaken.sum() > 10
    assert np.isfinite(d).all()  # a delay-only link loses nothing within max_delay


def test_a_delaying_channel_needs_max_delay() -> None:
    with pytest.raises(ValueError, match="max_delay"):
        patrol_v0.parallel_env(channel={"kind": "delay", "mean": 0.05})
    with pytest.raises(ValueError, match="max_delay must be a finite number >= 0"):
        patrol_v0.parallel_env(max_delay=-0.1)
    with pytest.raises(ValueError, match="max_delay"):  # the vector env checks alike
        patrol_v0.vector_env(2, channel={"kind": "delay", "mean": 0.05})
