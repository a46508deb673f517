"""patrol_v0.vector_env under packet delay and inertia (E11, E12): copy k is the single env
(shielded alike) seeded seed + k, bit for bit, step for step, across autoresets: the
observations, rewards, infos (``delay`` and ``delay_guard`` included), the true poses and
the firmware's velocities; for delay with jitter above the host period composed with bursty
loss (late packets lost), inertia with and without delay, every kind of fallback (the
certified one with and without the filter, ``stop``, ``hold``, a timeout, ``thesis``, the
bare env), plans in packets, a mixed team and tracking noise."""

from __future__ import annotations

import numpy as np
import pytest
from test_vector import _assert_info_equal, _stack

from safetime_env import patrol_v0
from safetime_env.agents import PatrolController
from safetime_env.wrappers import SafeTimeShield

GE = {"kind": "gilbert_elliott", "mean_loss": 0.3, "mean_burst": 6.0}
# jitter 0.12 s above the host period 0.1 s (packets overtake each other); max_delay below
# mean + jitter, so that some packets arrive too late and are lost
DELAY = {"kind": "compose", "models": [GE, {"kind": "delay", "mean": 0.06, "jitter": 0.12}]}
DELAYED = {"dt": 0.1, "channel": DELAY, "max_delay": 0.15}
INERTIA = {"a_max": 0.5, "alpha_max": 5.0}
TEAM = {"radius": [0.05, 0.06, 0.045, 0.07], "v_max": [0.2, 0.25, 0.15, 0.3]}
NOISE = {"tracking_noise": 0.001, "heading_noise": 0.015}

CASES = {
    "delay-safe_time": ("corridor", DELAYED, "safe_time", None, {}),
    "delay-safe_time+cbf": ("testbed", DELAYED, "safe_time", "cbf", {}),
    "delay-stop": ("corridor", DELAYED, "stop", None, {}),
    "delay-hold": ("testbed", DELAYED, "hold", None, {}),
    "delay-bare": ("corridor", DELAYED, None, None, {}),
    "inertia-safe_time": ("corridor", {"dt": 0.1, "channel": GE, **INERTIA}, "safe_time", None, {}),
    "inertia-safe_time+cbf": ("testbed", {"dt": 0.1, "channel": GE, **INERTIA}, "safe_time", "cbf", {}),
    "inertia+delay-safe_time": ("corridor", {**DELAYED, **INERTIA}, "safe_time", None, {}),
    "inertia+delay-bare": ("corridor", {**DELAYED, **INERTIA}, None, None, {}),
    "delay-plans-safe_time": ("corridor", DELAYED, "safe_time", None, {"plan_horizon": 2.0}),
    "inertia+delay-plans-safe_time+cbf": ("testbed", {**DELAYED, **INERTIA}, "safe_time", "cbf",
                                          {"plan_horizon": 1.5}),
    "team-inertia+delay-safe_time": ("corridor", {**DELAYED, **INERTIA, "team": TEAM}, "safe_time", None, {}),
    # tracking noise: the growing margin as tube widths (safetime_env.tracking_margin)
    "noise+delay-plans-safe_time": ("testbed", {**DELAYED, **NOISE}, "safe_time", None, {"plan_horizon": 1.5}),
    "noise+team-inertia-safe_time+cbf": ("corridor", {"dt": 0.1, "channel": GE, **INERTIA, **NOISE, "team": TEAM},
                                         "safe_time", "cbf", {}),
}


def _shield_kwargs(extra: dict) -> dict:
    horizon = extra.get("plan_horizon", 0.0)
    return {"plan_horizon": horizon, "planner": PatrolController().plan} if horizon else {}


def _assert_state_equal(venv, k: int, env, where: str) -> None:
    """The true poses and the firmware's velocities (inertia) of copy k and the single env."""
    n = venv.n_robots
    base = env.unwrapped
    np.testing.assert_array_equal(venv._world.poses.reshape(-1, n, 3)[k], base._world.poses,
                                  err_msg=f"{where}: poses")
    vel, ref = venv._fw.velocity, base._fw.velocity
    if vel is not None or ref is not None:
        rows = slice(k * n, (k + 1) * n)
        np.testing.assert_array_equal(np.zeros((n, 2)) if vel is None else vel[rows],
                                      np.zeros((n, 2)) if ref is None else ref, err_msg=f"{where}: velocity")


@pytest.mark.parametrize("name", list(CASES))
def test_copy_k_is_the_single_env_under_delay_and_inertia(name):
    scenario, env_kw, fallback, filt, extra = CASES[name]
    b, seed, max_cycles, steps = 2, 5, 15, 60  # four autoresets per copy
    shield_kw = _shield_kwargs(extra)
    venv = patrol_v0.vector_env(b, scenario=scenario, fallback=fallback, filter=filt, max_cycles=max_cycles,
                                **env_kw, **shield_kw)
    singles = []
    for _ in range(b):
        env = patrol_v0.parallel_env(scenario=scenario, max_cycles=max_cycles, **env_kw)
        singles.append(env if fallback is None else SafeTimeShield(env, fallback=fallback, filter=filt,
                                                                   **_shield_kwargs(extra)))
    agents = venv.possible_agents
    vobs, vinfo = venv.reset(seed=seed)
    for k, env in enumerate(singles):
        obs, info = env.reset(seed=seed + k)
        np.testing.assert_array_equal(vobs[k], _stack(obs, agents))
        _assert_info_equal(vinfo, k, info, agents, f"reset copy {k}")
        _assert_state_equal(venv, k, env, f"reset copy {k}")
    rng = np.random.default_rng(seed)
    finished = 0
    seen = {"late": 0, "lost": 0, "delayed": 0, "guarded": 0, "open_loop": 0}
    for step in range(steps):
        # mostly forward (the robots meet and the guard has work), some beyond the range (clipped)
        actions = rng.uniform(-1.2, 1.2, (b, venv.n_robots, 2)).astype(np.float32)
        actions[..., 0] = np.abs(actions[..., 0])
        vobs, vrew, vterm, vtrunc, vinfo = venv.step(actions)
        delay, link = vinfo["delay"], vinfo["link"]
        seen["late"] += int((np.isfinite(delay) & ~link).sum())
        seen["lost"] += int(np.isinf(delay).sum())
        seen["delayed"] += int((delay > 0.1).sum())
        seen["open_loop"] += int((vinfo["mode"] == 1).sum())
        if "delay_guard" in vinfo:
            seen["guarded"] += int(vinfo["delay_guard"].sum())
        for k, env in enumerate(singles):
            where = f"{name} step {step} copy {k}"
            obs, rew, term, trunc, info = env.step({a: actions[k, i] for i, a in enumerate(agents)})
            np.testing.assert_array_equal(vrew[k], _stack(rew, agents), err_msg=where)
            np.testing.assert_array_equal(vterm[k], _stack(term, agents), err_msg=where)
            np.testing.assert_array_equal(vtrunc[k], _stack(trunc, agents), err_msg=where)
            if trunc[agents[0]]:
                finished += 1
                assert vinfo["_final_obs"][k]
                np.testing.assert_array_equal(vinfo["final_obs"][k], _stack(obs, agents), err_msg=where)
                _assert_info_equal(vinfo["final_info"], k, info, agents, where + " (final)")
                obs, info = env.reset()  # the copy's own stream, as the vector env's autoreset
            np.testing.assert_array_equal(vobs[k], _stack(obs, agents), err_msg=where)
            _assert_info_equal(vinfo, k, info, agents, where)
            _assert_state_equal(venv, k, env, where)
    assert finished == (steps // max_cycles) * b  # four autoresets per copy
    # the cases exercise what they name
    assert seen["lost"] > 0
    if fallback not in (None, "stop"):  # (these stop, or run only their window dt + D')
        assert seen["open_loop"] > 0
    if "delay" in name:
        assert seen["late"] > 0 and seen["delayed"] > 0
    if fallback == "safe_time":
        assert seen["guarded"] > 0


def test_the_host_view_carries_the_delay_bound_and_the_acceleration_limits():
    venv = patrol_v0.vector_env(2, fallback="safe_time", **DELAYED, **INERTIA)
    venv.reset(seed=0)
    host = venv._host_view()
    single = patrol_v0.parallel_env(**DELAYED, **INERTIA)
    single.reset(seed=0)
    ref = single.unwrapped.host_view()
    assert (host.max_delay, host.a_max, host.alpha_max) == (ref.max_delay, ref.a_max, ref.alpha_max)
    assert host.effect_delay == ref.effect_delay and host.certifies_timing


def test_sent_packets_per_robot_times_match_the_scalar_times():
    """SentPackets.box_at and record with (N,) times: row i as with the scalar time t[i]."""
    from safetime_env.delay import SentPackets
    from safetime_env.plans import single_arc

    rng = np.random.default_rng(0)
    n = 5
    per_row = SentPackets(n, 0.1, 0.15, 3.0, (0.5, 5.0), 0.02, (0.3, 2.0))
    offsets = rng.uniform(0.0, 4.0, n)
    scalars = [SentPackets(n, 0.1, 0.15, 3.0, (0.5, 5.0), 0.02, (0.3, 2.0)) for _ in range(n)]
    for step in range(30):
        commands = rng.uniform(-0.3, 0.3, (n, 2))
        times = rng.uniform(0.0, 0.4, n)
        t = offsets + 0.1 * step
        per_row.record(t, single_arc(commands), times)
        for i, s in enumerate(scalars):
            s.record(float(t[i]), single_arc(commands), times)
        box = per_row.box_at(t + 0.05)
        for i, s in enumerate(scalars):
            np.testing.assert_array_equal(box[i], s.box_at(float(t[i]) + 0.05)[i])
    per_row.reset(np.array([1, 3]))
    box = per_row.box_at(t)
    np.testing.assert_array_equal(box[[1, 3]], 0.0)
    np.testing.assert_array_equal(box[[0, 2, 4]], np.stack([scalars[i].box_at(float(t[i]))[i] for i in (0, 2, 4)]))
