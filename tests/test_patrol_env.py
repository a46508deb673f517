"""patrol_v0 follows PettingZoo's conventions and wires the testbed correctly."""

from __future__ import annotations

import gc
import os

import cloudpickle
import numpy as np
import pytest
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, render_test
from pettingzoo.test.state_test import state_test

from safetime_env import comms, firmware, patrol_v0, sensing
from safetime_env.host import HostView
from safetime_env.scenarios import TRACKING_SIGMAS
from safetime_env.unicycle import sinc


def _random_actions(env, rng):
    return {a: rng.uniform(-1.0, 1.0, 2).astype(np.float32) for a in env.agents}


def _rollout_digest(env, seed, steps, action_seed=0):
    """Concatenated observations, rewards and infos of a seeded rollout."""
    rng = np.random.default_rng(action_seed)
    obs, infos = env.reset(seed=seed)
    chunks = []
    for _ in range(steps):
        if not env.agents:
            obs, infos = env.reset()
        obs, rew, term, trunc, infos = env.step(_random_actions(env, rng))
        for a in sorted(obs):
            chunks.append(obs[a].tobytes())
            chunks.append(np.float64(rew[a]).tobytes())
            chunks.append(repr(sorted(infos[a].items())).encode())
    chunks.append(env.unwrapped.state().tobytes())
    return b"".join(chunks)


@pytest.mark.parametrize("scenario", ["corridor", "testbed", "arena"])
def test_parallel_api(scenario):
    parallel_api_test(patrol_v0.parallel_env(scenario=scenario, max_cycles=60), num_cycles=60)


def test_aec_api_and_max_cycles_and_state():
    api_test(patrol_v0.env(max_cycles=50), num_cycles=50)
    max_cycles_test(patrol_v0)
    state_test(patrol_v0.env(), patrol_v0.parallel_env())


def test_render_modes():
    render_test(lambda render_mode=None: patrol_v0.env(render_mode=render_mode, max_cycles=5))
    env = patrol_v0.parallel_env(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    env.close()


def test_registered_with_pettingzoo():
    import pettingzoo

    env = pettingzoo.make("parallel", "safetime_env/patrol-v0", scenario="testbed")
    assert env.unwrapped.scenario.name == "testbed"


def test_spaces_and_observations_bounded():
    env = patrol_v0.parallel_env(scenario="corridor", n_robots=6)
    obs, infos = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(200):
        for a, o in obs.items():
            assert env.observation_space(a).contains(o), a
        assert env.state_space.contains(env.state())
        obs, *_ = env.step(_random_actions(env, rng))
    with pytest.raises(ValueError, match="robot_99"):
        env.observation_space("robot_99")


def test_determinism_thousands_of_steps_with_dropout():
    """Same seed -> identical trajectories, bit for bit (PettingZoo's own seed test checks one step)."""
    make = lambda: patrol_v0.parallel_env(  # noqa: E731
        scenario="testbed", tracking_noise=0.005, max_cycles=500,
        channel={"kind": "compose", "models": [
            {"kind": "gilbert_elliott", "mean_loss": 0.3, "mean_burst": 8.0},
            {"kind": "host_outages", "mean_gap": 20.0, "mean_duration": 2.0}]},
    )
    a = _rollout_digest(make(), seed=42, steps=2500)
    b = _rollout_digest(make(), seed=42, steps=2500)
    c = _rollout_digest(make(), seed=43, steps=2500)
    assert a == b
    assert a != c


def test_global_rng_is_not_used():
    env = patrol_v0.parallel_env(scenario="arena", n_robots=10, tracking_noise=0.01)
    np.random.seed(1)
    a = _rollout_digest(env, seed=5, steps=200)
    np.random.seed(2)
    b = _rollout_digest(env, seed=5, steps=200)
    assert a == b


@pytest.mark.parametrize("sigma,sigma_heading", [(0.0, 0.0), (0.004, 0.0), (0.0, 0.02), (0.004, 0.02)])
def test_tracking_noise_has_the_configured_statistics(sigma, sigma_heading):
    """The host view's poses are the true ones plus N(0, tracking_noise) per coordinate and
    N(0, heading_noise) on the heading (exact when both are 0), seeded by reset."""
    env = patrol_v0.parallel_env(scenario="arena", n_robots=20, tracking_noise=sigma, heading_noise=sigma_heading)
    errs, again = [], []
    for copy in range(2):
        rng = np.random.default_rng(0)
        env.reset(seed=9)
        for _ in range(60):
            env.step(_random_actions(env, rng))
            err = env.host_view().poses - env.unwrapped._world.poses
            (errs if copy == 0 else again).append(err)
    errs = np.concatenate(errs)
    assert np.array_equal(errs, np.concatenate(again))  # same seed, same noise
    for k, want in ((0, sigma), (1, sigma), (2, sigma_heading)):
        if want == 0.0:
            assert np.all(errs[:, k] == 0.0)
        else:
            assert abs(errs[:, k].std() / want - 1.0) < 0.1 and abs(errs[:, k].mean()) < 0.1 * want
    assert env.host_view().heading_noise == sigma_heading


def test_tracked_position_errors_stay_within_the_bound_every_margin_assumes():
    """The margins assume a position error of at most TRACKING_SIGMAS sigma per robot in any
    direction; a per-axis clip (sensing v1) lets the error's length reach sqrt(2) times that."""
    sigma, n = 0.01, 400_000
    poses = np.zeros((n, 3))
    tracked = sensing.track(poses, sigma, 0.0, np.random.default_rng(3))
    bound = TRACKING_SIGMAS * sigma
    assert np.hypot(tracked[:, 0], tracked[:, 1]).max() <= bound * (1.0 + 1e-12)
    per_axis = np.clip(np.random.default_rng(3).normal(0.0, sigma, size=(n, 2)), -bound, bound)
    assert (np.hypot(per_axis[:, 0], per_axis[:, 1]) > bound).sum() > 10  # the v1 clip breaks it
    inside = np.hypot(per_axis[:, 0], per_axis[:, 1]) <= bound  # the same draws where within it
    assert np.array_equal(tracked[inside, :2], per_axis[inside])


def test_cloudpickle_round_trip_continues_identically():
    env = patrol_v0.parallel_env(scenario="corridor")
    env.reset(seed=7)
    rng = np.random.default_rng(1)
    for _ in range(30):
        env.step(_random_actions(env, rng))
    clone = cloudpickle.loads(cloudpickle.dumps(env))
    actions = [_random_actions(env, rng) for _ in range(100)]
    for act in actions:
        o1, r1, *_ , i1 = env.step(act)
        o2, r2, *_ , i2 = clone.step(act)
        assert all(np.array_equal(o1[a], o2[a]) for a in o1)
        assert r1 == r2 and i1 == i2


def test_bad_actions_raise_naming_the_agent():
    env = patrol_v0.parallel_env()
    env.reset(seed=0)
    good = {a: np.zeros(2, np.float32) for a in env.agents}
    with pytest.raises(ValueError, match="robot_1"):
        env.step({**good, "robot_1": np.array([np.nan, 0.0])})
    with pytest.raises(ValueError, match="robot_2"):
        env.step({**good, "robot_2": np.array([np.inf, 0.0])})
    with pytest.raises(ValueError, match="robot_0"):
        env.step({**good, "robot_0": np.zeros(3)})
    with pytest.raises(ValueError, match="robot_9"):
        env.step({**good, "robot_9": np.zeros(2)})
    missing = dict(good)
    missing.pop("robot_3")
    with pytest.raises(ValueError, match="robot_3"):
        env.step(missing)
    # out of range is clipped and reported, not an error
    _, _, _, _, infos = env.step({**good, "robot_0": np.array([5.0, -3.0])})
    assert infos["robot_0"]["clipped"] and not infos["robot_1"]["clipped"]


def test_bad_configuration_raises():
    with pytest.raises(ValueError, match="flux"):
        patrol_v0.parallel_env(flux_capacitor=1.0)
    with pytest.raises(ValueError, match="render_mode"):
        patrol_v0.parallel_env(render_mode="ascii")
    with pytest.raises(ValueError, match="kind"):
        patrol_v0.parallel_env(channel={"kind": "carrier_pigeon"})
    with pytest.warns(UserWarning, match="teleport"):
        patrol_v0.parallel_env().reset(seed=0, options={"teleport": True})
    with pytest.raises(ValueError, match="poses"):
        patrol_v0.parallel_env().reset(seed=0, options={"poses": np.zeros((2, 3))})


def test_collisions_counted_robot_robot_and_wall():
    env = patrol_v0.parallel_env(scenario="arena", n_robots=3, channel=None)
    sc = env.unwrapped.scenario
    xmin, ymin, xmax, ymax = sc.bounds
    cx, cy = 0.5 * (xmin + xmax), 0.5 * (ymin + ymax)
    poses = np.array([
        [cx - 0.3, cy, 0.0],          # robot_0 drives right ...
        [cx + 0.3, cy, np.pi],        # ... into robot_1 driving left
        [xmax - 0.3, ymin + 0.5, 0.0],  # robot_2 drives into the right wall
    ])
    env.reset(seed=0, options={"poses": poses})
    full = {a: np.array([1.0, 0.0], np.float32) for a in env.agents}
    costs = np.zeros(3)
    for _ in range(15):
        _, _, _, _, infos = env.step(full)
        costs += [infos[a]["cost"] for a in env.possible_agents]
    assert infos["robot_0"]["collisions"] >= 1 and infos["robot_1"]["collisions"] >= 1
    assert infos["robot_2"]["wall_collisions"] >= 1 and infos["robot_2"]["collisions"] == 0
    assert infos["robot_0"]["wall_collisions"] == 0
    assert costs.sum() >= 3
    # Robots standing apart never collide.
    env.reset(seed=0, options={"poses": poses})
    still = {a: np.zeros(2, np.float32) for a in env.agents}
    for _ in range(10):
        _, _, _, _, infos = env.step(still)
    assert all(infos[a]["collisions"] == 0 and infos[a]["wall_collisions"] == 0 for a in env.agents)


def test_firmware_fallback_timing_through_the_env():
    """A robot that loses its link runs its last command for exactly its safe time, then stops."""
    dt = 0.2
    env = patrol_v0.parallel_env(
        scenario="arena", n_robots=2, channel=comms.Scripted(schedule=[(0, 1.0, 3.0)]), dt=dt, substeps=5,
    )
    env.reset(seed=0)
    act = {a: np.array([0.3, 0.2], np.float32) for a in env.agents}
    modes, links, poses = [], [], []
    for _ in range(20):
        env.unwrapped.set_safe_times(np.array([0.9, 0.9]))
        _, _, _, _, infos = env.step(act)
        modes.append(infos["robot_0"]["mode"])
        links.append(infos["robot_0"]["link"])
        poses.append(env.unwrapped._world.poses[0].copy())
    # Packets at t = 1.0 ... 2.8 (k = 5 ... 14) are lost; the last received is stamped 0.8,
    # so the robot moves open-loop until 0.8 + 0.9 = 1.7 and is stopped from then on.
    assert links[:5] == [True] * 5 and links[5:15] == [False] * 10 and links[15:] == [True] * 5
    assert modes[:5] == ["closed_loop"] * 5
    assert modes[5:8] == ["open_loop"] * 3  # periods [1.0, 1.2), [1.2, 1.4), [1.4, 1.6)
    assert all(m == "stopped" for m in modes[8:15])  # [1.6, 1.8) stops mid-period
    assert modes[15:] == ["closed_loop"] * 5
    # Within [1.6, 1.8) the sub-steps ending at 1.64 and 1.68 <= 1.7 move, the rest do not.
    moved = [not np.allclose(poses[k], poses[k - 1], rtol=0, atol=1e-12) for k in range(1, 20)]
    assert moved[8 - 1] and not any(moved[9 - 1:14])
    step_len = np.hypot(*(poses[3][:2] - poses[2][:2]))  # one full period at speed
    last_len = np.hypot(*(poses[8][:2] - poses[7][:2]))
    w = 0.2 * env.unwrapped.scenario.w_max
    expected = step_len * (0.08 * sinc(w * 0.04)) / (0.2 * sinc(w * 0.1))  # chords of the same arc
    assert last_len == pytest.approx(expected, rel=1e-9)


def test_channel_statistics_in_infos():
    env = patrol_v0.parallel_env(scenario="arena", n_robots=50, max_cycles=2000,
                                 channel={"kind": "bernoulli", "p": 0.25})
    env.reset(seed=1)
    still = {a: np.zeros(2, np.float32) for a in env.agents}
    lost = 0
    for _ in range(400):
        _, _, _, _, infos = env.step(still)
        lost += sum(not infos[a]["link"] for a in env.agents)
    rate = lost / (400 * 50)
    assert abs(rate - 0.25) < 4 * np.sqrt(0.25 * 0.75 / 20000)


def test_host_view_has_no_channel_truth():
    env = patrol_v0.parallel_env()
    env.reset(seed=0)
    view = env.unwrapped.host_view()
    assert isinstance(view, HostView)
    fields = set(view.__dataclass_fields__)
    assert not any(word in f for f in fields for word in ("link", "deliver", "mode", "received"))
    assert view.poses.shape == (4, 3) and view.routes.shape[0] == 4


def test_stop_on_loss_is_the_bare_env_default():
    env = patrol_v0.parallel_env(scenario="arena", n_robots=1, channel=comms.Scripted(schedule=[(0, 0.4, 10.0)]))
    env.reset(seed=0)
    act = {"robot_0": np.array([1.0, 0.0], np.float32)}
    infos = [env.step(act)[4]["robot_0"] for _ in range(5)]
    assert [i["mode"] for i in infos] == ["closed_loop", "closed_loop", "stopped", "stopped", "stopped"]
    assert infos[-1]["safe_time"] == 0.0 and infos[-1]["stops"] == 1


def _rss_bytes():
    with open(f"/proc/{os.getpid()}/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


@pytest.mark.slow
def test_25k_steps_without_growth_in_memory_or_bodies():
    """25,000 steps in episodes of 500 (each reset builds a new pymunk Space): after a
    warm-up of 10,000 steps neither memory nor the live Space's bodies and shapes grow."""
    env = patrol_v0.parallel_env(scenario="corridor", max_cycles=500)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    pool = [_random_actions(env, rng) for _ in range(64)]
    bodies = shapes = rss0 = objects0 = None
    for k in range(25_000):
        if not env.agents:
            env.reset()
        env.step(pool[k % 64])
        if k == 10_000:
            gc.collect()
            space = env.unwrapped._world.space
            bodies, shapes, rss0, objects0 = len(space.bodies), len(space.shapes), _rss_bytes(), len(gc.get_objects())
    gc.collect()
    space = env.unwrapped._world.space
    assert len(space.bodies) == bodies and len(space.shapes) == shapes
    assert _rss_bytes() - rss0 < 16 * 2**20
    assert len(gc.get_objects()) - objects0 < 2000


def test_firmware_modes_codes_match_names():
    assert firmware.MODE_NAMES[firmware.CLOSED_LOOP] == "closed_loop"
    assert firmware.MODE_NAMES[firmware.OPEN_LOOP] == "open_loop"
    assert firmware.MODE_NAMES[firmware.STOPPED] == "stopped"
    # the pictures keep their own copy of the codes (frame.py does not import the simulation)
    from safetime_env import frame

    assert (frame.CLOSED_LOOP, frame.OPEN_LOOP, frame.STOPPED) == (
        firmware.CLOSED_LOOP, firmware.OPEN_LOOP, firmware.STOPPED)


def test_brute_force_and_kdtree_neighbours_agree(monkeypatch):
    """Small teams use an all-pairs search, large ones a cKDTree: same observations."""
    env = patrol_v0.parallel_env(scenario="arena", n_robots=40, tracking_noise=0.005)
    env.reset(seed=4)
    rng = np.random.default_rng(0)
    for _ in range(30):
        env.step(_random_actions(env, rng))
    brute = env.unwrapped._observation_array().copy()
    monkeypatch.setattr(sensing, "BRUTE_FORCE_NEIGHBOURS", 0)
    tree = env.unwrapped._observation_array().copy()
    np.testing.assert_array_equal(brute, tree)


@pytest.mark.parametrize("scenario", ["corridor", "testbed", "arena"])
def test_compiled_rays_give_the_numpy_bits(scenario):
    """The compiled ray casting (rays_jit) against the NumPy one on random poses, rays that
    graze wall ends and rays from outside the box included: the same bits."""
    env = patrol_v0.parallel_env(scenario=scenario)
    env.reset(seed=0)
    sense = env.unwrapped._sensing
    assert sense.compiled_rays  # make installs numba: the compiled path is the one in use
    rng = np.random.default_rng(1)
    lo, hi = np.asarray(env.unwrapped.scenario.bounds[:2]), np.asarray(env.unwrapped.scenario.bounds[2:])
    ends = sense.walls.reshape(-1, 2)
    poses = np.concatenate([
        np.column_stack((rng.uniform(lo - 0.2, hi + 0.2, (400, 2)), rng.uniform(-np.pi, np.pi, 400))),
        np.column_stack((ends + rng.normal(0, 1e-9, ends.shape), np.zeros(len(ends)))),
    ])
    n_rays = sense.layout.n_rays
    want = np.empty((len(poses), n_rays))
    sense._ray_distances(poses, out=want)
    got = np.empty_like(want)
    angles = poses[:, 2:3] + sense.ray_angles
    sense._ray_hits(poses[:, 0], poses[:, 1], np.cos(angles), np.sin(angles), sense.wall_rows, sense.ray_range, got)
    np.testing.assert_array_equal(got, want)
