"""The env and the shield refuse what they cannot do, with an error that names the bad
argument (issue 11, "The env and the shield accept what they cannot do"), and a refused
call changes nothing."""

from __future__ import annotations

import numpy as np
import pytest

from safetime_env import patrol_v0
from safetime_env.safetime import safe_times
from safetime_env.wrappers import SafeTimeShield


def _actions(env, rng):
    return {a: rng.uniform(-1.0, 1.0, 2).astype(np.float32) for a in env.agents}


def _digest(obs, rewards, infos) -> bytes:
    parts = []
    for a in sorted(obs):
        parts += [obs[a].tobytes(), np.float64(rewards[a]).tobytes(), repr(sorted(infos[a].items())).encode()]
    return b"".join(parts)


# ---------------------------------------------------------------- construction
@pytest.mark.parametrize("name,value", [
    ("collision_penalty", float("inf")), ("collision_penalty", -float("inf")), ("waypoint_bonus", float("nan")),
    ("collision_penalty", "10"), ("waypoint_bonus", True),
])
def test_reward_parameters_must_be_finite_numbers(name, value):
    with pytest.raises(ValueError, match=name):
        patrol_v0.parallel_env(**{name: value})


@pytest.mark.parametrize("name,value", [
    ("max_cycles", float("inf")), ("max_cycles", 300.0), ("max_cycles", "300"), ("max_cycles", True),
    ("max_cycles", 0), ("ray_range", "1"), ("ray_range", True), ("ray_range", 1j), ("ray_range", 0.0),
    ("waypoint_radius", "0.15"), ("neighbour_range", float("inf")), ("neighbour_range", "1"),
    ("n_rays", 8.0), ("n_rays", "8"), ("n_neighbours", -1), ("n_waypoints_obs", False),
])
def test_env_arguments_of_the_wrong_kind_are_refused_by_name(name, value):
    with pytest.raises(ValueError, match=name):
        patrol_v0.parallel_env(**{name: value})


def test_integral_numpy_values_are_still_accepted():
    env = patrol_v0.parallel_env(max_cycles=np.int64(7), ray_range=np.float32(0.5), n_rays=np.int32(4))
    assert env.max_cycles == 7 and env.ray_range == 0.5 and env.n_rays == 4


# ---------------------------------------------------------------- the shield
def test_shield_around_a_shield_is_refused_saying_what_to_pass():
    inner = SafeTimeShield(patrol_v0.parallel_env(), fallback="stop")
    with pytest.raises(ValueError, match="already shielded") as err:
        SafeTimeShield(inner, fallback="hold")
    assert "shield.env" in str(err.value) and "parallel_env" in str(err.value)


def test_shield_around_an_aec_env_is_refused_saying_what_to_pass():
    with pytest.raises(ValueError, match="parallel env") as err:
        SafeTimeShield(patrol_v0.env())
    assert "patrol_v0.parallel_env" in str(err.value) and "to_aec" in str(err.value)


def test_the_suggested_aec_view_of_the_shield_works():
    aec = patrol_v0.to_aec(SafeTimeShield(patrol_v0.parallel_env(max_cycles=3), fallback="hold"))
    aec.reset(seed=0)
    for _agent in aec.agent_iter():
        *_, terminated, truncated, info = aec.last()
        aec.step(None if terminated or truncated else np.zeros(2, np.float32))
    assert info["shield_fallback"] == "hold" and info["safe_time"] == float("inf")


@pytest.mark.parametrize("kwargs,name", [
    ({"margin": "0.1"}, "margin"), ({"margin": True}, "margin"), ({"margin": float("nan")}, "margin"),
    ({"filter": "cbf", "filter_params": "x"}, "filter_params"),
    ({"filter": "cbf", "filter_params": {"gamma": 1.0, "flux": 2}}, "flux"),
    ({"filter_params": {"gamma": 1.0}}, "filter_params"),
    ({"fallback": "0.5"}, "fallback"), ({"fallback": True}, "fallback"), ({"fallback": 1j}, "fallback"),
    ({"filter": ["cbf"]}, "filter"),
])
def test_shield_arguments_are_refused_at_construction(kwargs, name):
    with pytest.raises(ValueError, match=name):
        SafeTimeShield(patrol_v0.parallel_env(), **kwargs)


def test_filter_params_as_a_dict_of_fields():
    shield = SafeTimeShield(patrol_v0.parallel_env(), filter="cbf", filter_params={"gamma": 1.5})
    assert shield.filter_params.gamma == 1.5


def test_host_view_state_and_steps_before_reset_are_clear_runtime_errors():
    env = patrol_v0.parallel_env()
    for call in (env.host_view, env.state, env.render_frame):
        with pytest.raises(RuntimeError, match=r"before reset\(\)"):
            call()
    zeros = {a: np.zeros(2) for a in env.possible_agents}
    with pytest.raises(RuntimeError, match=r"before reset\(\)"):
        env.step(zeros)
    shield = SafeTimeShield(patrol_v0.parallel_env())
    with pytest.raises(RuntimeError, match=r"SafeTimeShield.step\(\) called before reset\(\)"):
        shield.step(zeros)


# ---------------------------------------------------------------- a refused reset changes nothing
@pytest.mark.parametrize("shielded", [False, True])
@pytest.mark.parametrize("bad", [
    {"seed": 123, "options": {"poses": np.zeros((2, 3))}},
    {"seed": 123, "options": {"poses": np.full((4, 3), np.nan)}},
    {"seed": 123, "options": {"poses": [["0", "0", "0"]] * 4}},
    {"seed": 123, "options": "poses"},
    {"seed": -1},
    {"seed": True},
])
def test_a_refused_reset_leaves_the_env_exactly_as_it_was(shielded, bad):
    def make():
        env = patrol_v0.parallel_env(max_cycles=40)
        return SafeTimeShield(env) if shielded else env

    reference, env = make(), make()
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    reference.reset(seed=1)
    env.reset(seed=1)
    for _ in range(5):
        reference.step(_actions(reference, rng_a))
        env.step(_actions(env, rng_b))
    rng_state = env.unwrapped.np_random.bit_generator.state
    with pytest.raises(ValueError, match="poses|options|seed"):
        env.reset(**bad)
    assert env.unwrapped.np_random.bit_generator.state == rng_state
    for _ in range(10):  # the old episode goes on, identically
        a = _digest(*[x for i, x in enumerate(reference.step(_actions(reference, rng_a))) if i in (0, 1, 4)])
        b = _digest(*[x for i, x in enumerate(env.step(_actions(env, rng_b))) if i in (0, 1, 4)])
        assert a == b


# ---------------------------------------------------------------- actions
@pytest.mark.parametrize("action,what", [
    (np.zeros((2, 1)), "shape"), (np.zeros((1, 2)), "shape"), (np.zeros(3), "shape"), (0.5, "shape"),
    (np.array([True, False]), "real"), ([True, 0.5], "real"), (np.array([1 + 1j, 0]), "real"),
    (np.array(["0.5", "0.1"]), "real"), (["0.5", "0.1"], "real"), ([None, 0.1], "real"),
])
def test_actions_other_than_two_real_numbers_are_refused_naming_the_agent(action, what):
    env = patrol_v0.parallel_env()
    env.reset(seed=0)
    actions = {a: np.zeros(2, np.float32) for a in env.agents}
    actions["robot_2"] = action
    with pytest.raises(ValueError, match=f"robot_2.*{what}"):
        env.step(actions)


def test_lists_and_integer_arrays_are_still_actions():
    env = patrol_v0.parallel_env()
    env.reset(seed=0)
    actions = {a: np.zeros(2, np.float32) for a in env.agents}
    actions["robot_0"] = [0.5, 1]
    actions["robot_1"] = np.array([1, 0])
    actions["robot_2"] = (np.float32(0.25), -0.5)
    env.step(actions)


def test_aec_env_checks_each_action_when_given_and_buffers_nothing_bad():
    rng = np.random.default_rng(3)
    plan = [{a: rng.uniform(-1, 1, 2).astype(np.float32) for a in patrol_v0.parallel_env().possible_agents}
            for _ in range(4)]

    def run(env, inject_bad):
        env.reset(seed=2)
        out = []
        for cycle in plan:
            for agent in list(env.agents):
                if inject_bad:
                    with pytest.raises(ValueError, match=f"{agent}.*shape"):
                        env.step(np.zeros((2, 1)))
                    with pytest.raises(ValueError, match=f"{agent}.*real"):
                        env.step(np.array([True, False]))
                env.step(cycle[agent])
                out.append(env.observe(agent).tobytes())
        return out

    assert run(patrol_v0.env(), True) == run(patrol_v0.env(), False)


# ---------------------------------------------------------------- the kernel's arguments
@pytest.mark.parametrize("name,value", [
    ("v_max", True), ("v_max", "0.254"), ("v_max", 0.3j), ("w_max", np.bool_(True)), ("horizon", "2"),
    ("margin", False), ("tol", "1e-6"), ("radius", True), ("radius", "0.05"),
])
def test_safe_times_refuses_bools_strings_and_complex_numbers(name, value):
    kw = dict(v_max=0.254, w_max=6.28, radius=0.05, horizon=2.0)
    kw[name] = value
    with pytest.raises(ValueError, match=name):
        safe_times(np.zeros((2, 3)) + [[0, 0, 0], [1, 0, 0]], np.zeros((2, 2)), **kw)


@pytest.mark.parametrize("name,array", [
    ("poses", np.array([[True, False, True]])), ("poses", np.array([["0", "0", "0"]])),
    ("commands", np.array([[1j, 0]])),
])
def test_safe_times_refuses_arrays_of_bools_strings_and_complex_numbers(name, array):
    args = {"poses": np.zeros((1, 3)), "commands": np.zeros((1, 2))}
    args[name] = array
    with pytest.raises(ValueError, match=name):
        safe_times(args["poses"], args["commands"], v_max=0.254, w_max=6.28, radius=0.05, horizon=2.0)


def test_host_view_actions_to_commands_is_as_strict():
    env = patrol_v0.parallel_env()
    env.reset(seed=0)
    host = env.host_view()
    good = host.commands_to_actions(np.zeros((4, 2)))
    assert np.array_equal(host.actions_to_commands(good), np.zeros((4, 2)))
    for bad in (np.zeros((2, 1)), np.array(["0", "0"]), np.array([True, False])):
        with pytest.raises(ValueError, match="robot_1"):
            host.actions_to_commands({**good, "robot_1": bad})
    with pytest.raises(ValueError, match="robot_3"):
        host.actions_to_commands({a: v for a, v in good.items() if a != "robot_3"})
