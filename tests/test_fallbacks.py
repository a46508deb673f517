"""The shield's fallbacks as rules (safetime_env.wrappers.fallbacks): each writes the safe
times its name promises, the shield runs any rule, and a rule of one's own plugs in."""

from __future__ import annotations

import math

import numpy as np
import pytest

from safetime_env import patrol_v0
from safetime_env.agents import PatrolController
from safetime_env.wrappers import SafeTimeShield
from safetime_env.wrappers.fallbacks import (
    CertifiedFallback,
    FallbackRule,
    HoldFallback,
    PacketTimes,
    StopFallback,
    ThesisFallback,
    TimeoutFallback,
    make_fallback,
)


@pytest.mark.parametrize("spec,cls,name", [("safe_time", CertifiedFallback, "safe_time"),
                                           ("thesis", ThesisFallback, "thesis"), ("stop", StopFallback, "stop"),
                                           ("hold", HoldFallback, "hold"), (0.5, TimeoutFallback, "timeout_0.5s"),
                                           (2, TimeoutFallback, "timeout_2s")])
def test_make_fallback(spec, cls, name):
    rule = make_fallback(spec)
    assert type(rule) is cls and rule.name == name and make_fallback(rule) is rule


@pytest.mark.parametrize("spec", ["nope", -1.0, math.nan, math.inf, True, "0.5"])
def test_bad_fallbacks_are_refused(spec):
    with pytest.raises(ValueError, match="fallback"):
        make_fallback(spec)


def test_rules_write_what_they_promise():
    env = patrol_v0.parallel_env(scenario="corridor", n_robots=4)
    env.reset(seed=0)
    host = env.host_view()
    commands = np.tile([[host.v_max, 0.0]], (4, 1))
    assert np.all(StopFallback().packets(host, commands, 0.0).times == 0.0)
    assert np.all(np.isinf(HoldFallback().packets(host, commands, 0.0).times))
    assert np.all(TimeoutFallback(0.7).packets(host, commands, 0.0).times == 0.7)
    certified = CertifiedFallback().packets(host, commands, 0.01)
    assert certified.report is not None and np.all((0 <= certified.times) & (certified.times <= host.horizon))
    assert certified.ellipses.shape == (4, 5) and certified.limit_walls.shape == (4,)


def test_a_rule_of_ones_own_plugs_into_the_shield():
    class Half(FallbackRule):
        name = "half_horizon"

        def packets(self, host, commands, margin, scene_size=None):
            return PacketTimes(np.full(host.n_robots, 0.5 * host.horizon), np.full(host.n_robots, -1))

    env = SafeTimeShield(patrol_v0.parallel_env(scenario="corridor", max_cycles=5), fallback=Half())
    obs, infos = env.reset(seed=0)
    ctrl = PatrolController()
    for _ in range(3):
        obs, _, _, _, infos = env.step(ctrl.act(obs, env.unwrapped.host_view()))
        assert all(i["safe_time"] == 1.0 and i["shield_fallback"] == "half_horizon" for i in infos.values())
    assert env.unwrapped.render_fallback.describe() == "on loss: run on for the safe time of half_horizon, then stop"
