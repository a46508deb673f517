"""Benchmark: what tracking noise costs the patrol, with the shield's two margins
(safetime_env.tracking_margin).

    python benchmarks/bench_noise.py [--quick] [--seeds N] [--seconds S]

The patrol controller under ``SafeTimeShield`` (dt = 0.1 s, 30 % loss in bursts of 10
packets), in the corridor (4 robots), the testbed (4) and the arena (12), with tracking
noise of 1.5 mm and a heading noise of 0.01 or 0.02 rad, on the link alone and with a
delay of 0.05 +- 0.04 s (the firmware's strict deadlines). Two margins in the same run, on
the same seeds (the same starts and losses):

* ``constant``: ``Scenario.shield_margin`` for every path and at walls too (passed as
  ``margin=``: the shield's margin before the tracking margin, from this version's starts,
  ``Scenario.start_gap`` v3);
* ``growing``: the default, the clearance at each level of the path
  (:class:`safetime_env.tracking_margin.TrackingMargin`).

Waypoints per robot-minute (mean over the seeds), the longest stretch a robot stood
still, and contacts (summed; 0 is the claim), then the ratio growing / constant.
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

SCENARIOS = (("corridor", 4), ("testbed", 4), ("arena", 12))
HEADING_NOISE = (0.01, 0.02)
TRACKING_NOISE = 0.0015
LOSS = {"kind": "gilbert_elliott", "mean_loss": 0.3, "mean_burst": 10.0}
DELAY_MEAN, DELAY_JITTER = 0.05, 0.04
DELAY = {"kind": "delay", "mean": DELAY_MEAN, "jitter": DELAY_JITTER}
MARGINS = ("constant", "growing")


def measure(scenario: str, n: int, heading: float, delay: bool, margin: str, seeds: int,
            seconds: float) -> dict[str, Any]:
    rates, standstill, contacts = [], 0.0, 0
    models = [LOSS, DELAY] if delay else [LOSS]
    for seed in range(seeds):
        env = patrol_v0.parallel_env(
            scenario=scenario, n_robots=n, dt=0.1, channel={"kind": "compose", "models": models},
            max_delay=DELAY_MEAN + DELAY_JITTER if delay else 0.0, tracking_noise=TRACKING_NOISE,
            heading_noise=heading, max_cycles=int(round(seconds / 0.1)))
        given = float(env.unwrapped.scenario.shield_margin) if margin == "constant" else None
        m = run_episode(SafeTimeShield(env, margin=given), PatrolController(), seed=seed)
        rates.append(m.waypoints_per_robot_minute)
        standstill = max(standstill, m.longest_standstill)
        contacts += m.collisions + m.wall_collisions
    return {"scenario": f"{scenario} ({n})", "heading_noise": heading, "delay": delay, "margin": margin,
            "waypoints": float(np.mean(rates)), "standstill": standstill, "contacts": contacts}


def main(argv: list[str] | None = None) -> dict[str, list[dict[str, Any]]]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="one seed of 5 s, the testbed at 0.02 rad only")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=30.0)
    args = parser.parse_args(argv)
    scenarios = SCENARIOS[1:2] if args.quick else SCENARIOS
    headings = HEADING_NOISE[1:] if args.quick else HEADING_NOISE
    seeds, seconds = (1, 5.0) if args.quick else (args.seeds, args.seconds)
    rows = [measure(s, n, h, d, m, seeds, seconds)
            for s, n in scenarios for h in headings for d in (False, True) for m in MARGINS]
    print(f"patrol, 30 % loss in bursts of 10, dt = 0.1 s, tracking noise {TRACKING_NOISE * 1e3:g} mm, "
          f"{seeds} seed(s) of {seconds:g} s; waypoints per robot-minute (longest standstill s, contacts)\n")
    table = []
    for i in range(0, len(rows), 2):
        const, grow = rows[i], rows[i + 1]
        ratio = grow["waypoints"] / const["waypoints"] if const["waypoints"] > 0 else float("inf")
        table.append([const["scenario"], f"{const['heading_noise']:g}",
                      f"{DELAY_MEAN:g} +- {DELAY_JITTER:g} s" if const["delay"] else "none"]
                     + [f"{r['waypoints']:.1f} ({r['standstill']:.1f} s, {r['contacts']})" for r in (const, grow)]
                     + [f"{ratio:.2f}" if np.isfinite(ratio) else "from 0"])
    print(markdown_table(["scenario", "heading noise (rad)", "delay", "constant margin", "growing margin",
                          "growing / constant"], table))
    return {"rows": rows}


if __name__ == "__main__":
    main()
