"""Benchmark: what inertia costs the patrol (issue 14, E12; docs/delay.md).

    python benchmarks/bench_inertia.py [--quick] [--seeds N] [--seconds S]

The patrol controller under ``SafeTimeShield`` on a perfect link (dt = 0.1 s), in the
corridor (4 robots), the testbed (4) and the arena (20), with the instant model and with
bounded acceleration ``a_max`` = 0.3, 0.6, 1.0 m/s^2 (``alpha_max = 10 a_max``): waypoints
per robot-minute (mean over the seeds), the longest stretch a robot stood still, and
contacts (summed; 0 is the claim). Every cell runs the same seeds, so the same starts.
The braking certificate is :mod:`safetime_env.braking`'s.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from safetime_env import patrol_v0
from safetime_env.agents import PatrolController
from safetime_env.experiments import run_episode
from safetime_env.report import markdown_table
from safetime_env.wrappers.safety import SafeTimeShield

SCENARIOS = (("corridor", 4), ("testbed", 4), ("arena", 20))
ACCELS = (None, 0.3, 0.6, 1.0)


def measure(scenario: str, n: int, a_max: float | None, seeds: int, seconds: float) -> dict[str, Any]:
    rates, standstill, contacts = [], 0.0, 0
    for seed in range(seeds):
        env = SafeTimeShield(patrol_v0.parallel_env(
            scenario=scenario, n_robots=n, dt=0.1, channel=None, a_max=a_max,
            alpha_max=None if a_max is None else 10 * a_max, max_cycles=int(round(seconds / 0.1))))
        m = run_episode(env, PatrolController(), seed=seed)
        rates.append(m.waypoints_per_robot_minute)
        standstill = max(standstill, m.longest_standstill)
        contacts += m.collisions + m.wall_collisions
    return {"scenario": f"{scenario} ({n})", "a_max": a_max, "waypoints": float(np.mean(rates)),
            "standstill": standstill, "contacts": contacts}


def main(argv: list[str] | None = None) -> dict[str, list[dict[str, Any]]]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="one seed of 5 s, the corridor only")
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--seconds", type=float, default=30.0)
    args = parser.parse_args(argv)
    scenarios = SCENARIOS[:1] if args.quick else SCENARIOS
    seeds, seconds = (1, 5.0) if args.quick else (args.seeds, args.seconds)
    rows = [measure(s, n, a, seeds, seconds) for s, n in scenarios for a in ACCELS]
    print(f"patrol, perfect link, dt = 0.1 s, {seeds} seed(s) of {seconds:g} s; waypoints per robot-minute "
          "(longest standstill s, contacts)\n")
    table = []
    for s, n in scenarios:
        cells = [r for r in rows if r["scenario"] == f"{s} ({n})"]
        table.append([f"{s} ({n})"] + [f"{r['waypoints']:.1f} ({r['standstill']:.1f} s, {r['contacts']})"
                                       for r in cells])
    print(markdown_table(["scenario"] + ["instant" if a is None else f"a_max {a:g}" for a in ACCELS], table))
    return {"rows": rows}


if __name__ == "__main__":
    main()
