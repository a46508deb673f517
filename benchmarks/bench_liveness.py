"""Benchmark: liveness of the safety layer (issue 10, docs/errata.md E10), measured with safety.

    python benchmarks/bench_liveness.py [--quick] [--seeds N]

Three tables, every row from episodes of the same seeds (so the same starts and the same
loss pattern for every variant):

1. The patrol controller, v0 settings (no right-hand rule, pure pursuit down to 90 degrees
   off: ``PatrolController(circulate=0, spin_angle=pi/2)``) against the default (v1), with
   the shield's certified safe times: arena with 20 robots on a perfect link and under 30 %
   bursty loss, and the corridor (4 robots, short outages: 30 % loss, bursts of 1) where
   the patrol must not get worse. Waypoints per robot-minute, the longest stretch a robot
   stood still, the longest stretch a connected robot was held still by the filter,
   contacts. (Both rows use the v2 filter: v1's filter is gone; v0's patrol settings are
   the "before" of the controller.)
2. The composition (item 4 of the issue): the safe-time kernel certifies bodies, the
   filter (v2) is sound from every collision-free state, so reconnection may find
   ``h < 0`` and the filter leads the robot back. The alternative, safe times that keep
   open-loop robots inside the filter's safe set, is measured by the margins that
   guarantee it (bodies ``D + 2 l`` apart keep look-ahead points ``D`` apart: robots
   ``4 l + safety_margin`` farther, walls ``2 l + wall_margin``): the mean safe time it
   would send on the same states of the ablation's long-outage setting, against ours.
3. The barrier filter's cost per call at N = 20 on states of patrol and random+cbf runs
   under loss (so states outside the safe set are included), compiled and NumPy.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np

from safetime_env.agents import PatrolController, RandomPolicy
from safetime_env.experiments import make_env, run_episode
from safetime_env.report import markdown_table
from safetime_env.wrappers import cbf
from safetime_env.wrappers.cbf import BarrierParams

PERFECT = None
BURSTY = {"kind": "gilbert_elliott", "mean_loss": 0.3, "mean_burst": 10.0}
SHORT = {"kind": "gilbert_elliott", "mean_loss": 0.3, "mean_burst": 1.0}
LONG = {"kind": "gilbert_elliott", "mean_loss": 0.3, "mean_burst": 25.0}
CONTROLLERS: dict[str, dict[str, Any]] = {
    "v0 settings (circulate=0, spin_angle=pi/2)": dict(circulate=0.0, spin_angle=np.pi / 2),
    "v1 (default)": {},
}


def patrol_rows(seeds: int, seconds: float) -> list[dict[str, Any]]:
    rows = []
    for scenario, n, channel_name, channel in (("arena", 20, "perfect link", PERFECT),
                                               ("arena", 20, "30 % loss, bursts of 10", BURSTY),
                                               ("corridor", 4, "30 % loss, bursts of 1", SHORT)):
        for name, kw in CONTROLLERS.items():
            runs = []
            for seed in range(seeds):
                env = make_env(scenario, fallback="safe_time", n_robots=n, channel=channel,
                               max_cycles=int(seconds / 0.2))
                runs.append(run_episode(env, PatrolController(**kw), seed=seed))
            rows.append({
                "setting": f"{scenario} N={n}, {channel_name}", "patrol": name,
                "waypoints": statistics.mean(m.waypoints_per_robot_minute for m in runs),
                "standstill": max(m.longest_standstill for m in runs),
                "hold": max(m.longest_filter_hold for m in runs),
                "contacts": sum(m.collisions + m.wall_collisions for m in runs),
            })
    return rows


def composition_rows(seeds: int, seconds: float) -> list[dict[str, Any]]:
    """Mean safe time sent on the ablation's long-outage setting, and what the same states
    would get if safe times had to keep open-loop robots in the filter's safe set: robots
    ``4 l + safety_margin`` farther apart (bodies ``D + 2 l`` apart keep look-ahead points
    ``D`` apart) and ``2 l + wall_margin`` farther from walls (a wall's bound is one robot's
    share, so each robot's wall term is its safe time alone in the scene)."""
    from safetime_env.safetime import safe_times

    params = BarrierParams()
    pair_extra = 4.0 * params.lookahead + params.safety_margin
    wall_extra = 2.0 * params.lookahead + params.wall_margin
    ours, kept, metrics = [], [], []
    for seed in range(seeds):
        env = make_env("corridor", fallback="safe_time", channel=LONG, max_cycles=int(seconds / 0.2))
        ctrl = PatrolController()
        obs, _ = env.reset(seed=seed)
        base = env.unwrapped
        while env.agents:
            host = base.host_view()
            actions = ctrl.act(obs, host)
            commands = np.stack([actions[a] for a in host.agents]).astype(float) * [host.v_max, host.w_max]
            common = dict(v_max=host.v_max, w_max=host.w_max, radius=host.radii, horizon=host.horizon)
            robots = safe_times(host.poses, commands, margin=env.margin + pair_extra, **common)
            walls = [safe_times(host.poses[i:i + 1], commands[i:i + 1], walls=host.walls,
                                margin=env.margin + wall_extra, wall_radius=host.wall_radius,
                                v_max=host.v_max, w_max=host.w_max, radius=host.radii[i:i + 1],
                                horizon=host.horizon)[0] for i in range(host.n_robots)]
            kept.append(np.minimum(robots, walls).mean())
            obs, _, _, _, infos = env.step(actions)
            ours.append(np.mean([infos[a]["safe_time"] for a in host.agents]))
        metrics.append(run_episode(make_env("corridor", fallback="safe_time", channel=LONG,
                                            max_cycles=int(seconds / 0.2)), PatrolController(), seed=seed))
    return [{"variant": "safe times keep bodies apart, the v2 filter recovers (ours)",
             "mean safe time": float(np.mean(ours)),
             "waypoints": statistics.mean(m.waypoints_per_robot_minute for m in metrics),
             "moving": statistics.mean(m.moving_outage_fraction for m in metrics)},
            {"variant": f"safe times keep the filter's safe set (robots + {pair_extra:.2f} m, walls + "
                        f"{wall_extra:.3f} m), same states", "mean safe time": float(np.mean(kept))}]


def _states(n: int, steps: int) -> list[tuple[Any, ...]]:
    """(poses, nominal, params, ...) of patrol and random+cbf runs under bursty loss."""
    states = []
    for policy in ("patrol", "random"):
        env = make_env("arena", fallback="safe_time", filter=None if policy == "patrol" else "cbf",
                       n_robots=n, channel=BURSTY, max_cycles=10**9)
        obs, _ = env.reset(seed=0)
        ctrl = PatrolController() if policy == "patrol" else RandomPolicy(seed=0, smooth=0.8)
        for _ in range(steps):
            host = env.unwrapped.host_view()
            if isinstance(ctrl, PatrolController):
                nominal = ctrl.nominal(host)
                actions = ctrl.act(obs, host)
            else:
                nominal = np.stack([a for a in ctrl.act(obs, host).values()]) * np.array([host.v_max, host.w_max])
                actions = host.commands_to_actions(nominal)
            states.append((host, nominal))
            obs, *_ = env.step(actions)
    return states


def filter_rows(n: int, steps: int, repeats: int) -> list[dict[str, Any]]:
    states = _states(n, steps)
    params = BarrierParams()
    recovering = 0
    rows = []
    variants: tuple[tuple[str, Literal[False] | None], ...] = (("compiled (numba)", None), ("NumPy", False))
    for name, jit in variants:
        saved = cbf._JIT_FILTER
        cbf._JIT_FILTER = jit
        try:
            if name.startswith("compiled") and cbf._compiled_filter() is None:
                continue
            times = []
            for _ in range(repeats):
                t = time.perf_counter()
                for host, nominal in states:
                    _, rep = cbf.barrier_filter(host.poses, nominal, radii=host.radii, walls=host.walls,
                                                v_max=host.v_max, w_max=host.w_max, dt=host.dt, params=params)
                    recovering += int(rep.recovering.sum())
                times.append((time.perf_counter() - t) / len(states))
            rows.append({"implementation": name, "ms": 1e3 * statistics.median(times)})
        finally:
            cbf._JIT_FILTER = saved
    share = recovering / (len(rows) * repeats * len(states) * n)
    for r in rows:
        r["recovering share"] = share
    return rows


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="tiny episodes (a smoke test, not a measurement)")
    parser.add_argument("--seeds", type=int, default=5, help="episodes per row (default 5)")
    args = parser.parse_args(argv)
    seeds, seconds, steps, repeats = (1, 4.0, 10, 1) if args.quick else (args.seeds, 80.0, 200, 5)

    patrol = patrol_rows(seeds, seconds)
    print(f"patrol with safe_time, {seeds} seeds x {seconds:.0f} s: waypoints / robot-min (mean), "
          "longest standstill and longest filter hold (max over robots and seeds), contacts")
    print(markdown_table(
        ["setting", "patrol", "waypoints / robot-min", "longest standstill (s)", "longest filter hold (s)", "contacts"],
        [[r["setting"], r["patrol"], f"{r['waypoints']:.2f}", f"{r['standstill']:.1f}", f"{r['hold']:.1f}",
          str(r["contacts"])] for r in patrol]))

    comp = composition_rows(seeds, seconds)
    print(f"\ncomposition, corridor N = 4, 30 % loss in bursts of 25 (long outages), patrol, {seeds} seeds")
    print(markdown_table(
        ["variant", "mean safe time (s)", "waypoints / robot-min", "outage time moving"],
        [[r["variant"], f"{r['mean safe time']:.3f}",
          *((f"{r['waypoints']:.2f}", f"{100 * r['moving']:.0f} %") if "waypoints" in r else ("not run", "not run"))]
         for r in comp]))
    print(f"keeping the filter's set would cut the mean safe time by "
          f"{100 * (1 - comp[1]['mean safe time'] / comp[0]['mean safe time']):.0f} %")

    filt = filter_rows(20, steps, repeats)
    print(f"\nbarrier filter per call, arena N = 20, states of patrol and random+cbf runs under 30 % bursty "
          f"loss ({100 * filt[0]['recovering share']:.1f} % of robot-states outside the safe set)")
    print(markdown_table(["implementation", "ms per call"], [[r["implementation"], f"{r['ms']:.3f}"] for r in filt]))
    return {"patrol": patrol, "composition": comp, "filter": filt}


if __name__ == "__main__":
    main()
