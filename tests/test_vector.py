"""patrol_v0.vector_env: copy k is the single env (shielded alike) seeded seed + k, bit for bit,
step for step, across autoresets; one kernel and one filter call per step; clear refusals;
memory flat."""

from __future__ import annotations

import gc
import tracemalloc

import numpy as np
import pytest

from safetime_env import firmware, patrol_v0
from safetime_env.agents import PatrolController
from safetime_env.wrappers import SafeTimeShield

MODE_CODES = {"closed_loop": firmware.CLOSED_LOOP, "open_loop": firmware.OPEN_LOOP, "stopped": firmware.STOPPED}
GE = {"kind": "gilbert_elliott", "mean_loss": 0.4, "mean_burst": 8.0}
CHANNELS = {
    "default": "default",
    "perfect": None,
    "bernoulli": {"kind": "bernoulli", "p": 0.3},
    "gilbert_elliott": GE,
    "random_outages": {"kind": "random_outages", "mean_gap": 2.0, "mean_duration": 1.5},
    "compose": {"kind": "compose", "models": [GE, {"kind": "host_outages", "mean_gap": 3.0, "mean_duration": 1.0}]},
    "scripted": {"kind": "scripted", "schedule": [(0, 0.5, 2.0), (1, 1.0, 4.0)]},
}
# every scenario, channel kind, fallback and filter appears; the combinations are a cover
CASES = [
    ("corridor", "default", None, None, {}),
    ("corridor", "gilbert_elliott", "safe_time", None, {}),
    ("corridor", "compose", "safe_time", "cbf", {"dt": 0.1}),
    ("testbed", "random_outages", "stop", "cbf", {}),
    ("testbed", "bernoulli", "thesis", None, {"tracking_noise": 0.005}),
    ("arena", "perfect", "hold", None, {"n_robots": 12}),
    ("arena", "compose", "safe_time", "cbf", {"n_robots": 10, "tracking_noise": 0.003, "heading_noise": 0.01}),
    ("corridor", "scripted", 0.5, None, {"n_robots": 6}),
    ("arena", "bernoulli", None, None, {"n_robots": 40}),  # the neighbour tree, not brute force
    ("corridor", "compose", "safe_time", "cbf", {"dt": 0.1, "plan_horizon": 3.0}),  # plans in packets
    ("testbed", "gilbert_elliott", "hold", None, {"plan_horizon": 2.0}),
]


def _plan_kwargs(extra: dict) -> tuple[dict, dict]:
    """(env kwargs, shield kwargs): ``plan_horizon`` goes to the shield with the route planner."""
    env_kw = dict(extra)
    horizon = env_kw.pop("plan_horizon", 0.0)
    return env_kw, ({"plan_horizon": horizon, "planner": PatrolController().plan} if horizon else {})


def _singles(b, scenario, channel, fallback, filter, extra, max_cycles):
    envs = []
    env_kw, shield_kw = _plan_kwargs(extra)
    for _ in range(b):
        env = patrol_v0.parallel_env(scenario=scenario, channel=channel, max_cycles=max_cycles, **env_kw)
        envs.append(env if fallback is None else SafeTimeShield(env, fallback=fallback, filter=filter, **shield_kw))
    return envs


def _stack(values: dict, agents) -> np.ndarray:
    return np.stack([np.asarray(values[a]) for a in agents])


def _assert_info_equal(vinfo: dict, k: int, sinfo: dict, agents, where: str) -> None:
    for key, value in vinfo.items():
        if key in ("final_obs", "final_info", "_final_obs"):
            continue
        ref = [sinfo[a][key] for a in agents]
        if key == "mode":
            ref = [MODE_CODES[m] for m in ref]
        np.testing.assert_array_equal(value[k], np.asarray(ref), err_msg=f"{where}: info {key!r}")
    missing = set(sinfo[agents[0]]) - set(vinfo) - {"shield_fallback_picture"}
    assert not missing, f"{where}: vector infos lack {sorted(missing)}"


@pytest.mark.parametrize("scenario, channel, fallback, filter, extra", CASES,
                         ids=[f"{c[0]}-{c[1]}-{c[2]}-{c[3]}" for c in CASES])
def test_copy_k_is_the_single_env(scenario, channel, fallback, filter, extra):
    b, seed, max_cycles, steps = 3, 11, 45, 100  # two autoresets
    env_kw, shield_kw = _plan_kwargs(extra)
    venv = patrol_v0.vector_env(b, scenario=scenario, channel=CHANNELS[channel], fallback=fallback,
                                filter=filter, max_cycles=max_cycles, **env_kw, **shield_kw)
    singles = _singles(b, scenario, CHANNELS[channel], fallback, filter, extra, max_cycles)
    agents = venv.possible_agents
    vobs, vinfo = venv.reset(seed=seed)
    assert vobs.shape == (b, venv.n_robots, venv.observation_space.shape[0]) and vobs.dtype == np.float32
    for k, env in enumerate(singles):
        obs, info = env.reset(seed=seed + k)
        np.testing.assert_array_equal(vobs[k], _stack(obs, agents))
        _assert_info_equal(vinfo, k, info, agents, f"reset copy {k}")
    rng = np.random.default_rng(seed)
    finished = 0
    for step in range(steps):
        actions = rng.uniform(-1.2, 1.2, (b, venv.n_robots, 2)).astype(np.float32)
        vobs, vrew, vterm, vtrunc, vinfo = venv.step(actions)
        assert vrew.shape == vterm.shape == vtrunc.shape == (b, venv.n_robots)
        for k, env in enumerate(singles):
            where = f"step {step} copy {k}"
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
            else:
                assert "_final_obs" not in vinfo or not vinfo["_final_obs"][k]
            np.testing.assert_array_equal(vobs[k], _stack(obs, agents), err_msg=where)
            _assert_info_equal(vinfo, k, info, agents, where)
    assert finished == 2 * b


def test_same_seed_same_trajectory_and_seed_none():
    def run(seed):
        venv = patrol_v0.vector_env(4, fallback="safe_time", filter="cbf", max_cycles=30)
        out = [venv.reset(seed=seed)[0]]
        rng = np.random.default_rng(0)
        for _ in range(40):
            out.append(venv.step(rng.uniform(-1, 1, (4, venv.n_robots, 2)))[0])
        return np.stack(out)

    np.testing.assert_array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))
    a, b = run(None), run(None)
    assert not np.array_equal(a, b)  # fresh entropy
    assert not np.array_equal(a[0, 0], a[0, 1])  # and a different stream per copy


def test_one_kernel_and_one_filter_call_per_step(monkeypatch):
    from safetime_env.wrappers import cbf, fallbacks

    calls = {"kernel": 0, "filter": 0}
    kernel, barrier = fallbacks.safe_times_detailed, cbf.barrier_filter

    def counted_kernel(*args, **kwargs):
        calls["kernel"] += 1
        assert kwargs["scene_size"] == 4
        return kernel(*args, **kwargs)

    def counted_filter(*args, **kwargs):
        calls["filter"] += 1
        assert kwargs["scene_size"] == 4
        return barrier(*args, **kwargs)

    monkeypatch.setattr(fallbacks, "safe_times_detailed", counted_kernel)
    monkeypatch.setattr(cbf, "barrier_filter", counted_filter)
    venv = patrol_v0.vector_env(16, fallback="safe_time", filter="cbf")
    venv.reset(seed=0)
    for _ in range(5):
        venv.step(np.zeros((16, 4, 2)))
    assert calls == {"kernel": 5, "filter": 5}


def test_refusals_name_what_is_wrong():
    venv = patrol_v0.vector_env(2)
    with pytest.raises(RuntimeError, match="before reset"):
        venv.step(np.zeros((2, 4, 2)))
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2, 4, 2\)"):
        venv.step(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="NaN"):
        venv.step(np.full((2, 4, 2), np.nan))
    with pytest.raises(ValueError, match="real numbers"):
        venv.step(np.zeros((2, 4, 2), dtype=complex))
    with pytest.raises(ValueError, match="num_envs"):
        patrol_v0.vector_env(0)
    with pytest.raises(ValueError, match="num_envs"):
        patrol_v0.vector_env(True)
    with pytest.raises(ValueError, match="need the shield"):
        patrol_v0.vector_env(2, filter="cbf")
    with pytest.raises(ValueError, match="fallback"):
        patrol_v0.vector_env(2, fallback="nope")
    with pytest.raises(ValueError, match="scenario"):
        patrol_v0.vector_env(2, scenario="nope")
    with pytest.raises(ValueError, match="options"):
        venv.reset(seed=0, options={"poses": None})


def test_memory_stays_flat():
    """A smaller count than the benchmark's 10^6 env-steps: 64 copies x 400 steps (25,600
    env-steps, 8 autoresets) after a warm-up; the traced heap may not grow."""
    venv = patrol_v0.vector_env(64, fallback="safe_time", max_cycles=50)
    venv.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (8, 64, 4, 2))
    for i in range(100):
        venv.step(actions[i % 8])
    tracemalloc.start()
    try:
        # collect first: garbage waiting for the cyclic collector is not growth (it plateaus
        # near 600 KB uncollected, 180 KB live: measured), a leak would survive the collection
        gc.collect()
        before = tracemalloc.take_snapshot()
        for i in range(400):
            venv.step(actions[i % 8])
        gc.collect()
        after = tracemalloc.take_snapshot()
    finally:
        tracemalloc.stop()
    grown = sum(stat.size_diff for stat in after.compare_to(before, "filename"))
    assert grown < 256 * 1024, f"traced memory grew by {grown} bytes"


def _random_channel(draw_float, draw_kind):
    kind = draw_kind
    if kind == "perfect":
        return None
    if kind == "bernoulli":
        return {"kind": "bernoulli", "p": draw_float(0.0, 0.9)}
    if kind == "gilbert_elliott":
        loss = draw_float(0.05, 0.6)
        return {"kind": "gilbert_elliott", "mean_loss": loss,
                "mean_burst": max(1.0, loss / (1 - loss)) + draw_float(0.5, 20.0)}
    if kind == "random_outages":
        return {"kind": "random_outages", "mean_gap": draw_float(0.3, 4.0), "mean_duration": draw_float(0.2, 3.0)}
    return {"kind": "compose", "models": [
        {"kind": "gilbert_elliott", "mean_loss": 0.3, "mean_burst": draw_float(1.0, 15.0)},
        {"kind": "host_outages", "mean_gap": draw_float(0.5, 4.0), "mean_duration": draw_float(0.2, 2.0)}]}


def test_copy_k_is_the_single_env_on_drawn_configurations():
    """Hidden-config style: scenario, team size, host period, channel, fallback, filter,
    tracking noise, episode length and number of copies drawn by hypothesis."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    @settings(max_examples=12, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
    @given(data=st.data())
    def check(data):
        scenario = data.draw(st.sampled_from(["corridor", "testbed", "arena"]))
        top = {"corridor": 12, "testbed": 12, "arena": 30}[scenario]
        n = data.draw(st.integers(1, top))
        extra = {"n_robots": n, "dt": data.draw(st.sampled_from([0.05, 0.1, 0.2, 0.3])),
                 "tracking_noise": data.draw(st.sampled_from([0.0, 0.002])),
                 "heading_noise": data.draw(st.sampled_from([0.0, 0.01]))}

        def draw_float(lo, hi):
            return data.draw(st.floats(lo, hi, allow_nan=False))

        channel = _random_channel(draw_float, data.draw(st.sampled_from(
            ["perfect", "bernoulli", "gilbert_elliott", "random_outages", "compose"])))
        fallback = data.draw(st.sampled_from([None, "safe_time", "stop", "hold", "thesis", 0.3]))
        filt = None if fallback is None else data.draw(st.sampled_from([None, "cbf"]))
        b = data.draw(st.integers(1, 3))
        max_cycles = data.draw(st.integers(5, 30))
        seed = data.draw(st.integers(0, 2**31))
        venv = patrol_v0.vector_env(b, scenario=scenario, channel=channel, fallback=fallback, filter=filt,
                                    max_cycles=max_cycles, **extra)
        singles = _singles(b, scenario, channel, fallback, filt, extra, max_cycles)
        agents = venv.possible_agents
        vobs, _ = venv.reset(seed=seed)
        for k, env in enumerate(singles):
            np.testing.assert_array_equal(vobs[k], _stack(env.reset(seed=seed + k)[0], agents))
        rng = np.random.default_rng(seed)
        for step in range(max_cycles + 8):  # across an autoreset
            actions = rng.uniform(-1.2, 1.2, (b, n, 2))
            vobs, vrew, _, _, vinfo = venv.step(actions)
            for k, env in enumerate(singles):
                obs, rew, _, trunc, info = env.step({a: actions[k, i] for i, a in enumerate(agents)})
                if trunc[agents[0]]:
                    np.testing.assert_array_equal(vinfo["final_obs"][k], _stack(obs, agents))
                    obs, info = env.reset()
                np.testing.assert_array_equal(vobs[k], _stack(obs, agents), err_msg=f"step {step} copy {k}")
                np.testing.assert_array_equal(vrew[k], _stack(rew, agents), err_msg=f"step {step} copy {k}")
                _assert_info_equal(vinfo, k, info, agents, f"step {step} copy {k}")

    check()
