"""Mixed teams (issue 14 item 3): per-robot radius and limits through the env, the shield,
the filter, the controller, the observations and the vector env; zero contacts with
``safe_time`` on a hidden-config style grid, and a team-unaware shield that collides on it."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from safetime_env import patrol_v0
from safetime_env.agents import PatrolController, RandomPolicy
from safetime_env.experiments import run_episode
from safetime_env.host import HostView
from safetime_env.team import Team
from safetime_env.wrappers import SafeTimeShield
from safetime_env.wrappers.fallbacks import CertifiedFallback, PacketTimes


def team_of(n: int, seed: int) -> dict:
    """Radii 0.04-0.07 m, v_max 0.15-0.3 m/s, w_max 3-6.3 rad/s (the issue's ranges)."""
    rng = np.random.default_rng(seed)
    return {"radius": rng.uniform(0.04, 0.07, n).tolist(), "v_max": rng.uniform(0.15, 0.3, n).tolist(),
            "w_max": rng.uniform(3.0, 2 * np.pi, n).tolist()}


BURSTS_AND_OUTAGES = {"kind": "compose", "models": [
    {"kind": "gilbert_elliott", "mean_loss": 0.4, "mean_burst": 15.0},
    {"kind": "host_outages", "mean_gap": 6.0, "mean_duration": 2.5}]}
POLICIES = {"patrol": (None, lambda seed: PatrolController()),
            "random+cbf": ("cbf", lambda seed: RandomPolicy(seed=seed, smooth=0.9))}
SIZES = {"corridor": 6, "testbed": 5, "arena": 14}


class TeamUnawareFallback(CertifiedFallback):
    """The control: certified safe times computed as if every robot were as small and as
    slow as the smallest and slowest of the team (a shield that knows one robot type)."""

    name = "team_unaware"

    def packets(self, host: HostView, commands: np.ndarray, margin: float,
                scene_size: int | None = None) -> PacketTimes:
        slow = dataclasses.replace(host, v_max=float(np.min(host.v_max)), w_max=float(np.min(host.w_max)),
                                   radii=np.full(host.n_robots, float(np.min(host.radii))))
        return super().packets(slow, commands, margin, scene_size)


def episode(scenario, policy, seed, fallback="safe_time", seconds=20.0, plan_horizon=0.0):
    filt, make = POLICIES[policy]
    n = SIZES[scenario]
    extra = {"horizon": plan_horizon} if plan_horizon else {}
    env = patrol_v0.parallel_env(scenario=scenario, n_robots=n, team=team_of(n, seed), channel=BURSTS_AND_OUTAGES,
                                 max_cycles=int(seconds / 0.2), **extra)
    plans = {"plan_horizon": plan_horizon, "planner": PatrolController().plan} if plan_horizon else {}
    return run_episode(SafeTimeShield(env, fallback=fallback, filter=filt, **plans), make(seed + 7), seed=seed)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", list(SIZES))
def test_mixed_teams_with_plans_never_touch_anything(scenario):
    """Plans in packets (issue 15) for a mixed team: each robot's plan within its own
    limits, certified against each neighbour's own set, L = 4 s."""
    for policy, seed in zip(POLICIES, (3, 4)):
        m = episode(scenario, policy, seed, plan_horizon=4.0)
        assert m.loss_rate > 0.2
        assert (m.collisions, m.wall_collisions) == (0, 0), (policy, seed, m)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", list(SIZES))
def test_mixed_teams_never_touch_anything_with_safe_time(scenario):
    for policy, seed in itertools.product(POLICIES, (0, 1, 2)):
        m = episode(scenario, policy, seed)
        assert m.loss_rate > 0.2
        assert (m.collisions, m.wall_collisions) == (0, 0), (policy, seed, m)
        assert m.waypoints_per_robot_minute > 0.5 or policy != "patrol", (policy, seed, m)


@pytest.mark.slow
def test_a_team_unaware_shield_and_hold_collide_on_the_same_grid():
    """The controls: the same grid (every scenario, both policies, the same seeds) with a
    shield that knows one robot type, and with ``hold``, has contacts (open-loop ones)."""
    unaware = [episode(scenario, policy, seed, fallback=TeamUnawareFallback())
               for scenario, policy, seed in itertools.product(SIZES, POLICIES, (0, 1, 2))]
    assert sum(m.collisions_open_loop for m in unaware) > 0
    assert sum(m.collisions_open_loop for m in (episode("testbed", "patrol", seed, fallback="hold")
                                                for seed in (0, 1, 2))) > 0


def test_a_uniform_team_is_the_plain_env_bit_for_bit():
    plain = patrol_v0.parallel_env(scenario="testbed", channel={"kind": "bernoulli", "p": 0.3})
    same = patrol_v0.parallel_env(scenario="testbed", channel={"kind": "bernoulli", "p": 0.3},
                                  team={"radius": [0.065] * 4, "v_max": [0.3] * 4})
    assert not same.unwrapped.mixed_team
    a, b = SafeTimeShield(plain, fallback="safe_time", filter="cbf"), SafeTimeShield(same, fallback="safe_time",
                                                                                       filter="cbf")
    oa, _ = a.reset(seed=3)
    ob, _ = b.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(60):
        act = {agent: rng.uniform(-1, 1, 2).astype(np.float32) for agent in a.possible_agents}
        oa, ra, *_ = a.step(act)
        ob, rb, *_ = b.step(act)
        for agent in oa:
            np.testing.assert_array_equal(oa[agent], ob[agent])
            assert ra[agent] == rb[agent]


def test_each_robot_runs_and_reports_in_its_own_limits():
    team = {"radius": [0.04, 0.05, 0.06, 0.07], "v_max": [0.15, 0.2, 0.25, 0.3], "w_max": [3.0, 4.0, 5.0, 6.0]}
    env = patrol_v0.parallel_env(team=team, channel=None)
    base = env.unwrapped
    assert base.scenario.radius == 0.07 and base.scenario.v_max == 0.3  # the bounding scenario
    env.reset(seed=0)
    np.testing.assert_array_equal(base.host_view().radii, team["radius"])
    np.testing.assert_array_equal(base.host_view().limits, np.column_stack((team["v_max"], team["w_max"])))
    obs, *_ = env.step({a: np.array([1.0, 0.0], np.float32) for a in env.agents})
    obs, *_ = env.step({a: np.array([1.0, 0.0], np.float32) for a in env.agents})
    # full speed is 1 in every robot's own units (velocity column 4, command column 6)
    np.testing.assert_allclose([o[4] for o in obs.values()], 1.0, atol=1e-6)
    np.testing.assert_array_equal([o[6] for o in obs.values()], 1.0)


def test_the_vector_env_takes_the_team_bit_for_bit():
    team = team_of(5, 1)
    venv = patrol_v0.vector_env(2, scenario="testbed", n_robots=5, team=team, fallback="safe_time", filter="cbf",
                                max_cycles=30)
    singles = [SafeTimeShield(patrol_v0.parallel_env(scenario="testbed", n_robots=5, team=team, max_cycles=30),
                              fallback="safe_time", filter="cbf") for _ in range(2)]
    vobs, _ = venv.reset(seed=4)
    for k, env in enumerate(singles):
        np.testing.assert_array_equal(vobs[k], np.stack(list(env.reset(seed=4 + k)[0].values())))
    rng = np.random.default_rng(1)
    for step in range(40):
        actions = rng.uniform(-1, 1, (2, 5, 2))
        vobs, vrew, *_ = venv.step(actions)
        for k, env in enumerate(singles):
            obs, rew, _, trunc, _ = env.step({a: actions[k, i] for i, a in enumerate(env.possible_agents)})
            if trunc["robot_0"]:
                obs, _ = env.reset()
            np.testing.assert_array_equal(vobs[k], np.stack(list(obs.values())), err_msg=f"step {step}")
            np.testing.assert_array_equal(vrew[k], np.array(list(rew.values())), err_msg=f"step {step}")


def test_bad_teams_are_refused_by_name():
    with pytest.raises(ValueError, match="one value per robot"):
        patrol_v0.parallel_env(team={"radius": [0.05] * 3})
    with pytest.raises(ValueError, match="unknown team key"):
        patrol_v0.parallel_env(team={"mass": [1.0] * 4})
    with pytest.raises(ValueError, match="finite and > 0"):
        patrol_v0.parallel_env(team={"v_max": [0.2, 0.2, -0.1, 0.2]})
    with pytest.raises(ValueError, match="team"):
        patrol_v0.parallel_env(team=[0.05] * 4)
    with pytest.raises(ValueError, match="real"):
        patrol_v0.parallel_env(team={"w_max": ["a", "b", "c", "d"]})
    assert Team.of(patrol_v0.parallel_env().unwrapped.scenario, None).uniform
