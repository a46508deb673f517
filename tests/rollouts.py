"""Recorded rollouts: sha256 digests of whole trajectories (poses, observations, rewards and the
numeric infos of every step) for a grid of configurations, so that a change that must keep
every trajectory bit for bit (issue 14: delay and inertia off, no team) is checked against the
code as it was. ``python tests/rollouts.py`` prints the digests as JSON (record them with the
old code: ``PYTHONPATH=<old checkout> python tests/rollouts.py > tests/data/rollouts.json``).
"""

from __future__ import annotations

import hashlib
import json
import sys

import numpy as np

from safetime_env import patrol_v0
from safetime_env.agents import PatrolController, RandomPolicy
from safetime_env.wrappers import SafeTimeShield

# name -> (scenario, n, dt, fallback, filter, policy, channel, plans)
CONFIGS = {
    "corridor-safe_time-patrol": ("corridor", 4, 0.2, "safe_time", None, "patrol", "default", False),
    "corridor-safe_time-plan": ("corridor", 4, 0.2, "safe_time", None, "patrol", "default", True),
    "corridor-stop-random": ("corridor", 6, 0.1, "stop", "cbf", "random", "default", False),
    "corridor-hold-patrol": ("corridor", 4, 0.1, "hold", None, "patrol",
                             {"kind": "gilbert_elliott", "mean_loss": 0.4, "mean_burst": 10.0}, False),
    "testbed-safe_time-random": ("testbed", 4, 0.2, "safe_time", "cbf", "random",
                                 {"kind": "random_outages", "mean_gap": 3.0, "mean_duration": 2.0}, False),
    "testbed-thesis-patrol": ("testbed", 4, 0.2, "thesis", None, "patrol", "default", False),
    "testbed-timeout-patrol": ("testbed", 6, 0.05, 0.5, None, "patrol", "default", False),
    "arena-safe_time-patrol": ("arena", 20, 0.2, "safe_time", None, "patrol",
                               {"kind": "compose", "models": [
                                   {"kind": "bernoulli", "p": 0.3},
                                   {"kind": "host_outages", "mean_gap": 4.0, "mean_duration": 2.0}]}, False),
    "arena-bare-random": ("arena", 12, 0.1, None, None, "random", "default", False),
    "testbed-team-patrol": ("testbed", 4, 0.2, "safe_time", None, "patrol", "default", False),
}
TEAMS = {"testbed-team-patrol": {"radius": [0.04, 0.05, 0.065, 0.06], "v_max": [0.15, 0.3, 0.2, 0.25]}}
STEPS = 120


def digest(name: str) -> str:
    scenario, n, dt, fallback, filt, policy_name, channel, plans = CONFIGS[name]
    env = patrol_v0.parallel_env(scenario=scenario, n_robots=n, dt=dt, channel=channel, max_cycles=STEPS,
                                 team=TEAMS.get(name))
    policy = PatrolController() if policy_name == "patrol" else RandomPolicy(seed=7, smooth=0.8)
    if fallback is not None:
        kwargs = {"plan_horizon": 4.0, "planner": PatrolController().plan} if plans else {}
        env = SafeTimeShield(env, fallback=fallback, filter=filt, **kwargs)
    base = env.unwrapped
    policy.reset(3)
    observations, _ = env.reset(seed=3)
    h = hashlib.sha256()
    agents = base.possible_agents
    while env.agents:
        actions = policy.act(observations, base.host_view())
        observations, rewards, _, _, infos = env.step(actions)
        h.update(np.ascontiguousarray(base.state()).tobytes())
        h.update(np.stack([observations[a] for a in agents]).tobytes())
        h.update(np.array([rewards[a] for a in agents]).tobytes())
        # the infos every version has (new keys may be added; these must not change)
        for key in ("safe_time", "collisions", "wall_collisions", "collisions_open_loop", "waypoints", "stops",
                    "outage_time", "open_loop_time", "moving_outage_time"):
            h.update(np.array([float(infos[a][key]) for a in agents]).tobytes())
        h.update(" ".join(str(infos[a]["mode"]) + str(infos[a]["link"]) for a in agents).encode())
    return h.hexdigest()


if __name__ == "__main__":
    json.dump({name: digest(name) for name in CONFIGS}, sys.stdout, indent=1)
    print()
