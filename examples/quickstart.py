"""Quick start: make the env, wrap it in the safety shield, step it with the patrol controller.

    python examples/quickstart.py [--steps 300] [--seed 0]
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

from safetime_env import patrol_v0
from safetime_env.agents import PatrolController
from safetime_env.wrappers import SafeTimeShield


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    env = patrol_v0.parallel_env(
        scenario="corridor", n_robots=4, max_cycles=args.steps,
        # 30 % of packets lost, in bursts of about 10 packets (2 s at 5 Hz)
        channel={"kind": "gilbert_elliott", "mean_loss": 0.3, "mean_burst": 10.0},
    )
    env = SafeTimeShield(env, fallback="safe_time")  # the thesis's safe times, certified
    controller = PatrolController()  # centralized: reads the host's view, not the channel

    observations, infos = env.reset(seed=args.seed)
    while env.agents:
        actions = controller.act(observations, env.unwrapped.host_view())
        observations, rewards, terminations, truncations, infos = env.step(actions)

    totals = {key: sum(info[key] for info in infos.values())
              for key in ("waypoints", "collisions", "wall_collisions", "collisions_open_loop", "stops")}
    totals["collisions"] //= 2  # a robot-robot contact is counted for both robots
    print(f"after {args.steps} steps ({args.steps * env.unwrapped.scenario.dt:.0f} s):", totals)
    env.close()
    return totals


if __name__ == "__main__":
    main()
