"""SafeTimeShield: the host's safety layer, and what each fallback does under dropout."""

from __future__ import annotations

import dataclasses

import cloudpickle
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from safetime_env import comms, patrol_v0
from safetime_env.agents import PatrolController, RandomPolicy
from safetime_env.experiments import make_env, run_episode
from safetime_env.wrappers import SafeTimeShield

#: The issue's heavy bursty dropout: Gilbert-Elliott with 30 % loss in bursts of about 10
#: packets (5-15), plus host-wide outages that cut every robot at once.
HEAVY = {"kind": "compose", "models": [
    {"kind": "gilbert_elliott", "mean_loss": 0.3, "mean_burst": 10.0},
    {"kind": "host_outages", "mean_gap": 15.0, "mean_duration": 3.0},
]}
SEEDS = range(30)
STEPS = 150  # 30 s of patrol per episode


def _sum(metrics, key):
    return sum(getattr(m, key) for m in metrics)


@pytest.mark.parametrize("fallback", ["safe_time", "thesis", "stop", "hold", 0.5])
def test_parallel_api_on_the_wrapped_env(fallback):
    parallel_api_test(SafeTimeShield(patrol_v0.parallel_env(max_cycles=40), fallback=fallback), num_cycles=40)


def test_parallel_api_with_filter():
    parallel_api_test(SafeTimeShield(patrol_v0.parallel_env(scenario="arena", max_cycles=30), filter="cbf"),
                      num_cycles=30)


def test_aec_view_of_the_shielded_env_passes_the_api_test():
    """AEC users wrap the shielded parallel env with PettingZoo's parallel_to_aec."""
    from pettingzoo.test import api_test
    from pettingzoo.utils.conversions import parallel_to_aec

    api_test(parallel_to_aec(SafeTimeShield(patrol_v0.parallel_env(max_cycles=30), filter="cbf")), num_cycles=30)


def test_bad_arguments():
    env = patrol_v0.parallel_env()
    for bad in ("sometimes", -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="fallback"):
            SafeTimeShield(env, fallback=bad)
    with pytest.raises(ValueError, match="filter"):
        SafeTimeShield(env, filter="mpc")
    with pytest.raises(ValueError, match="margin"):
        SafeTimeShield(env, margin=-0.1)


def _patrol_metrics(fallback, seeds=SEEDS):
    env = make_env("corridor", fallback=fallback, channel=HEAVY, max_cycles=STEPS)
    return [run_episode(env, PatrolController(), seed=s) for s in seeds]


@pytest.fixture(scope="module")
def safe_time_runs():
    return _patrol_metrics("safe_time")


@pytest.mark.slow
def test_safe_time_patrol_never_collides(safe_time_runs):
    """Theorem 3 with Definition 15 met by the patrol controller: zero contacts of any kind."""
    assert _sum(safe_time_runs, "collisions") == 0
    assert _sum(safe_time_runs, "wall_collisions") == 0
    assert _sum(safe_time_runs, "collisions_open_loop") == 0
    # The dropout was real and the robots did move open-loop during it.
    assert np.mean([m.loss_rate for m in safe_time_runs]) > 0.3
    assert np.mean([m.open_loop_fraction for m in safe_time_runs]) > 0.05


@pytest.mark.slow
def test_hold_collides_under_the_same_dropout():
    """Keeping the last command until the link returns is the hazard the shield removes."""
    hold = _patrol_metrics("hold", seeds=range(20))
    assert _sum(hold, "collisions") + _sum(hold, "wall_collisions") > 0
    assert _sum(hold, "collisions_open_loop") > 0


@pytest.mark.slow
def test_stop_is_jerkier_and_slower_than_safe_time(safe_time_runs):
    """The thesis's claims (1) and (2): safe times keep the patrol moving and smooth."""
    stop = _patrol_metrics("stop")
    assert _sum(stop, "collisions") + _sum(stop, "wall_collisions") == 0
    assert _sum(stop, "stops_per_robot_minute") > 1.5 * _sum(safe_time_runs, "stops_per_robot_minute")
    assert _sum(stop, "waypoints_per_robot_minute") < _sum(safe_time_runs, "waypoints_per_robot_minute")
    outage = {name: np.mean([m.moving_outage_fraction for m in runs]) for name, runs in
              (("stop", stop), ("safe_time", safe_time_runs))}
    assert outage["stop"] < outage["safe_time"]


@pytest.mark.slow
def test_random_policy_with_cbf_never_collides_open_loop():
    """A learned (here: random) policy meets Definition 15 through the barrier filter."""
    channel = {"kind": "gilbert_elliott", "mean_loss": 0.3, "mean_burst": 8.0}
    shielded = make_env("arena", n_robots=20, fallback="safe_time", filter="cbf", channel=channel, max_cycles=150)
    runs = [run_episode(shielded, RandomPolicy(smooth=0.8), seed=s) for s in range(12)]
    assert _sum(runs, "collisions_open_loop") == 0
    assert _sum(runs, "collisions") == 0 and _sum(runs, "wall_collisions") == 0
    assert np.mean([m.filter_interventions for m in runs]) > 0.0
    # Without the filter the same random robots collide in closed loop: Definition 15 matters.
    bare = make_env("arena", n_robots=20, fallback="safe_time", filter=None, channel=channel, max_cycles=150)
    runs = [run_episode(bare, RandomPolicy(smooth=0.8), seed=s) for s in range(12)]
    assert _sum(runs, "collisions") + _sum(runs, "wall_collisions") > 0


def _head_on(fallback):
    """robot_0 loses its link at t = 0.2 s while it and robot_1 drive straight at each other."""
    env = patrol_v0.parallel_env(scenario="arena", n_robots=2, channel=comms.Scripted(schedule=[(0, 0.2, 100.0)]),
                                 max_cycles=40)
    shield = SafeTimeShield(env, fallback=fallback)
    sc = env.scenario
    cx, cy = np.mean(np.reshape(sc.bounds, (2, 2)), axis=0)
    poses = np.array([[cx - 0.3, cy, 0.0], [cx + 0.3, cy, np.pi]])
    shield.reset(seed=0, options={"poses": poses})
    full = {a: np.array([1.0, 0.0], np.float32) for a in env.possible_agents}
    for _ in range(20):
        _, _, _, _, infos = shield.step(full)
    return infos


def _into_wall(fallback):
    """A lone robot loses its link 0.5 m before a wall it is heading for."""
    env = patrol_v0.parallel_env(scenario="arena", n_robots=1, channel=comms.Scripted(schedule=[(0, 0.2, 100.0)]),
                                 max_cycles=40)
    shield = SafeTimeShield(env, fallback=fallback)
    xmin, ymin, xmax, ymax = env.scenario.bounds
    shield.reset(seed=0, options={"poses": np.array([[xmax - 0.55, 0.5 * (ymin + ymax), 0.0]])})
    for _ in range(20):
        _, _, _, _, infos = shield.step({"robot_0": np.array([1.0, 0.0], np.float32)})
    return infos


def test_thesis_method_admits_collisions_the_certified_one_does_not():
    # Point robots (E3): the printed method lets robot_0 run into the approaching robot_1.
    thesis, certified = _head_on("thesis"), _head_on("safe_time")
    assert thesis["robot_0"]["collisions_open_loop"] >= 1
    assert certified["robot_0"]["collisions_open_loop"] == 0
    # No walls in the printed method (E4): the lone robot drives into the wall open-loop.
    thesis, certified = _into_wall("thesis"), _into_wall("safe_time")
    assert thesis["robot_0"]["wall_collisions"] >= 1 and thesis["robot_0"]["collisions_open_loop"] >= 1
    assert certified["robot_0"]["wall_collisions"] == 0
    assert 0.0 < certified["robot_0"]["safe_time"] < env_horizon()


def env_horizon():
    return patrol_v0.parallel_env(scenario="arena", n_robots=1).scenario.horizon


def test_fallbacks_write_the_documented_safe_times():
    for fallback, check in (("stop", lambda s: s == 0.0), ("hold", np.isinf), (0.5, lambda s: s == 0.5)):
        shield = make_env("corridor", fallback=fallback)
        shield.reset(seed=1)
        _, _, _, _, infos = shield.step({a: np.zeros(2, np.float32) for a in shield.agents})
        assert all(check(infos[a]["safe_time"]) for a in infos), fallback
        assert infos["robot_0"]["shield_fallback"] == (fallback if isinstance(fallback, str) else "timeout_0.5s")


def test_safe_times_stay_within_the_horizon_and_use_only_the_host_view():
    shield = make_env("corridor", fallback="safe_time", channel=HEAVY)
    obs, _ = shield.reset(seed=2)
    ctrl = PatrolController()
    base = shield.unwrapped
    for _ in range(50):
        obs, _, _, _, infos = shield.step(ctrl.act(obs, base.host_view()))
        s = np.array([infos[a]["safe_time"] for a in infos])
        assert np.all((s >= 0) & (s <= base.scenario.horizon))


def test_shield_resets_with_the_env_and_pickles():
    shield = make_env("corridor", fallback="safe_time", filter="cbf", channel=HEAVY)
    ctrl = PatrolController()
    obs, _ = shield.reset(seed=3)
    for _ in range(20):
        obs, *_ = shield.step(ctrl.act(obs, shield.unwrapped.host_view()))
    assert shield.last_report is not None
    obs, infos = shield.reset(seed=3)
    assert shield.last_report is None
    assert all(infos[a]["collisions"] == 0 and not infos[a]["filter_active"] for a in infos)

    for _ in range(10):
        obs, *_ = shield.step(ctrl.act(obs, shield.unwrapped.host_view()))
    clone = cloudpickle.loads(cloudpickle.dumps(shield))
    ctrl2 = cloudpickle.loads(cloudpickle.dumps(ctrl))
    obs2 = {a: o.copy() for a, o in obs.items()}
    for _ in range(30):
        a1 = ctrl.act(obs, shield.unwrapped.host_view())
        a2 = ctrl2.act(obs2, clone.unwrapped.host_view())
        obs, r1, _, _, i1 = shield.step(a1)
        obs2, r2, _, _, i2 = clone.step(a2)
        assert all(np.array_equal(obs[a], obs2[a]) for a in obs) and r1 == r2 and i1 == i2


def test_same_seed_same_trajectory_with_shield_and_filter():
    def digest():
        shield = make_env("corridor", fallback="safe_time", filter="cbf", channel=HEAVY, max_cycles=300)
        m = run_episode(shield, PatrolController(), seed=11)
        return m.to_dict(), shield.unwrapped.state().tobytes()

    assert digest() == digest()


@pytest.mark.parametrize("policy", ["patrol", "random"])
def test_thick_walls_are_kept_clear(policy, monkeypatch):
    """Walls of half thickness 3 cm (scenario wall_radius): the host view carries it, the
    safe times and the barrier filter keep r + wall_radius from each segment, so no robot
    touches a wall under the heavy dropout. A host that forgets the thickness does collide
    (the test can fail)."""
    def episodes(seeds):
        env = make_env("corridor", fallback="safe_time", filter="cbf", channel=HEAVY, max_cycles=STEPS,
                       wall_radius=0.03)
        make = (lambda s: PatrolController()) if policy == "patrol" else (lambda s: RandomPolicy(seed=s, smooth=0.8))
        return [run_episode(env, make(s), seed=s) for s in seeds]

    safe = episodes(range(12))
    assert _sum(safe, "wall_collisions") == 0 and _sum(safe, "collisions_open_loop") == 0
    assert np.mean([m.open_loop_fraction for m in safe]) > 0.05

    original = patrol_v0.PatrolEnv.host_view
    monkeypatch.setattr(patrol_v0.PatrolEnv, "host_view",
                        lambda self: dataclasses.replace(original(self), wall_radius=0.0))
    forgetful = episodes(range(12))
    assert _sum(forgetful, "wall_collisions") > 0


def test_default_margin_covers_position_and_heading_noise():
    """8 sigma of position (4 per robot) plus 8 sigma of heading times v_max L (a heading
    off by d moves an open-loop path and a neighbour's set by at most d v_max L each)."""
    env = SafeTimeShield(patrol_v0.parallel_env(tracking_noise=0.002, heading_noise=0.01))
    sc = env.unwrapped.scenario
    assert env.margin == pytest.approx(8 * 0.002 + 8 * 0.01 * sc.v_max * sc.horizon)
    assert SafeTimeShield(patrol_v0.parallel_env()).margin == 0.0
    assert SafeTimeShield(patrol_v0.parallel_env(heading_noise=0.01), margin=0.05).margin == 0.05


@pytest.mark.slow
def test_safe_time_stays_contact_free_with_heading_noise():
    """Tracked headings off by N(0, 0.03 rad) and positions by N(0, 2 mm), heavy dropout:
    the grown margins keep every robot clear, with the patrol and with random + cbf."""
    for policy in (lambda s: PatrolController(), lambda s: RandomPolicy(seed=s, smooth=0.8)):
        env = make_env("corridor", fallback="safe_time", filter="cbf", channel=HEAVY, max_cycles=STEPS,
                       tracking_noise=0.002, heading_noise=0.03)
        runs = [run_episode(env, policy(s), seed=s) for s in range(15)]
        assert _sum(runs, "collisions") + _sum(runs, "wall_collisions") == 0
        assert np.mean([m.open_loop_fraction for m in runs]) > 0.02
