"""Compile the package's numba kernels into their on-disk caches (``cache=True``) before
the tests run: `make test` runs this on the core that mypy leaves idle, so that the two
test workers load the compiled code instead of both compiling it (about 27 s of CPU each
on the 2-core test machine). Small real episodes, so that every signature the tests use is
compiled: the kernel on commands and on plans, walls, the barrier filter, the rays, the
vector env's scenes, the commitments' standing tails. Not a test (pytest collects ``test_*.py`` only)."""

from __future__ import annotations

import time

import numpy as np

from safetime_env import patrol_v0
from safetime_env.agents import PatrolController, RandomPolicy
from safetime_env.wrappers import SafeTimeShield


def main() -> None:
    start = time.perf_counter()
    for filter_, plan_horizon in (("cbf", 0.0), (None, 3.0)):
        env = patrol_v0.parallel_env(scenario="arena", n_robots=60, max_cycles=3)
        plans = {"plan_horizon": plan_horizon, "planner": PatrolController().plan} if plan_horizon else {}
        shield = SafeTimeShield(env, fallback="safe_time", filter=filter_, **plans)
        observations, _ = shield.reset(seed=0)
        policy = RandomPolicy(seed=0)
        while shield.agents:
            observations, *_ = shield.step(policy.act(observations, shield.unwrapped.host_view()))
    # the commitments' standing tails (neighbours="sent")
    env = patrol_v0.parallel_env(scenario="corridor", max_cycles=3)
    shield = SafeTimeShield(env, fallback="safe_time", plan_horizon=2.0, planner=PatrolController().plan,
                            neighbours="sent")
    observations, _ = shield.reset(seed=0)
    while shield.agents:
        observations, *_ = shield.step(PatrolController().act(observations, shield.unwrapped.host_view()))
    venv = patrol_v0.vector_env(2, scenario="corridor", fallback="safe_time", filter="cbf", max_cycles=3)
    venv.reset(seed=0)
    venv.step(np.zeros((2, venv.n_robots, 2)))
    print(f"numba kernels compiled (or loaded from their caches) in {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
