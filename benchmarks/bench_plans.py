"""Benchmark: what plans in packets buy (issue 15), and how far they are from the bound.

    python benchmarks/bench_plans.py [--quick] [--seeds N] [--workers W]

The ablation's corridor (4 robots, patrol controller, 30 s episodes, the same seeds and
loss patterns for every row): single commands (``safe_time``) against plans
(``safe_time+plan``: the route ahead, :meth:`PatrolController.plan`) at horizons L = 2,
3, 4, 6 s, and the same plans certified against what the host sent the other robots
(``safe_time+plan+sent``, :mod:`safetime_env.commitments`) at L = 3, 4, 5, 6, 8 s,
under long outages (30 % loss in bursts of 25 packets, 5 s) and heavy loss
(50 %, bursts of 10), with ``stop`` and a perfect link for scale. Columns: waypoints per
robot-minute, the share of outage time the robots moved, the mean safe time sent.

A second table says what limits the safe times sent under long outages (L, a wall, or a
robot, and how far away that robot is).

The bound: a robot that starts an outage with safe time S moves for min(S, outage).
With every safe time at its cap L (no neighbour ever limiting) the moving share would be
E[min(L, B)] / E[B] for the channel's burst lengths B (geometric, in host periods), which
the last column gives; the plans' share is measured against it.
"""

from __future__ import annotations

import argparse
import math
import time
from typing import Any

import numpy as np

from safetime_env.ablation import run_ablation
from safetime_env.experiments import make_env, make_policy, run_episode
from safetime_env.grid import DROPOUTS, Dropout, Task
from safetime_env.report import markdown_table

SETTINGS = ("ge_loss0.3_burst25", "ge_loss0.5_burst10")
HORIZONS = (2.0, 3.0, 4.0, 6.0)
SENT_HORIZONS = (3.0, 4.0, 5.0, 6.0, 8.0)
#: every row's fallback and its horizons
ROWS = (("stop", (2.0,)), ("safe_time", HORIZONS), ("safe_time+plan", HORIZONS),
        ("safe_time+plan+sent", SENT_HORIZONS))
PERFECT = Dropout("perfect", {"kind": "perfect"}, 0.0, 0.0)


def moving_bound(horizon: float, mean_burst: float, dt: float) -> float:
    """E[min(L, B dt)] / E[B dt] for geometric bursts B >= 1 of mean ``mean_burst``
    periods: the moving share if every outage started with safe time L."""
    q = 1.0 - 1.0 / mean_burst  # P(B > k) = q^k
    whole = int(math.floor(horizon / dt + 1e-9))
    # E[min(L, B dt)] = dt sum_{k=0}^{whole-1} P(B > k) + (L - whole dt) P(B > whole)
    expected = dt * (1.0 - q**whole) / (1.0 - q) + (horizon - whole * dt) * q**whole
    return expected / (mean_burst * dt)


def _tasks(seeds: int, steps: int) -> list[Task]:
    tasks = []
    for setting in SETTINGS:
        dropout = DROPOUTS[setting]
        for seed in range(seeds):
            tasks.append(Task("stop", None, dropout, "patrol", seed, max_cycles=steps))
            for fallback, horizons in ROWS[1:]:
                for horizon in horizons:
                    tasks.append(Task(fallback, None, dropout, "patrol", seed, max_cycles=steps,
                                      env_options={"horizon": horizon}))
    tasks += [Task("stop", None, PERFECT, "patrol", seed, max_cycles=steps) for seed in range(seeds)]
    return tasks


def _mean(records: list[dict[str, Any]], key: str) -> float:
    values = [float(r[key]) for r in records if not math.isnan(float(r[key]))]
    return float(np.mean(values)) if values else math.nan


def limiter_rows(seeds: int, steps: int, horizon: float = 4.0) -> list[dict[str, Any]]:
    """What limits the safe times sent under long outages: the share of packets whose safe
    time is the horizon L, a wall, or another robot (its reachable set, or with ``sent``
    its commitments), and the median distance to that robot."""
    rows = []
    for fallback in ("safe_time", "safe_time+plan", "safe_time+plan+sent"):
        limiters, distances = [], []
        for seed in range(seeds):
            env = make_env("corridor", fallback=fallback, channel=DROPOUTS["ge_loss0.3_burst25"].spec,
                           max_cycles=steps, horizon=horizon)
            policy = make_policy("patrol")
            observations, _ = env.reset(seed=seed)
            while env.agents:
                host = env.unwrapped.host_view()
                observations, *_, infos = env.step(policy.act(observations, host))
                limiter = np.array([infos[agent]["safe_time_limiter"] for agent in host.agents])
                limiters.append(limiter)
                robots = np.flatnonzero(limiter >= 0)
                gap = host.poses[robots, :2] - host.poses[limiter[robots], :2]
                distances.extend(np.hypot(gap[:, 0], gap[:, 1]).tolist())
            env.close()
        lim = np.concatenate(limiters)
        rows.append({"fallback": fallback, "L (s)": horizon, "limited by L": round(float(np.mean(lim == -1)), 3),
                     "by a wall": round(float(np.mean(lim == -2)), 3), "by a robot": round(float(np.mean(lim >= 0)), 3),
                     "median distance to that robot (m)": round(float(np.median(distances)), 2) if distances else ""})
    return rows


def arena_rows(seeds: int, steps: int) -> list[dict[str, Any]]:
    """Liveness in a crowded open space: the arena with 20 robots, the patrol, a perfect link
    and long outages, plans against reachable sets (L = 4 s) and against what was sent (L =
    4 and 8 s): long commitments keep the others from stopping on their paths."""
    rows = []
    for dropout in (PERFECT, DROPOUTS["ge_loss0.3_burst25"]):
        for fallback, horizon in (("safe_time+plan", 4.0), ("safe_time+plan+sent", 4.0),
                                  ("safe_time+plan+sent", SENT_HORIZONS[-1])):
            metrics = [run_episode(make_env("arena", fallback=fallback, n_robots=20, channel=dropout.spec,
                                            max_cycles=steps, horizon=horizon), make_policy("patrol"), seed=seed)
                       for seed in range(seeds)]
            rows.append({"dropout": dropout.name, "fallback": fallback, "L (s)": horizon,
                         "waypoints / robot-min": round(float(np.mean([m.waypoints_per_robot_minute
                                                                       for m in metrics])), 2),
                         "longest standstill (s)": round(max(m.longest_standstill for m in metrics), 1),
                         "contacts": sum(m.collisions + m.wall_collisions for m in metrics)})
    return rows


def cost_rows(steps: int, repeats: int = 3) -> list[dict[str, Any]]:
    """The shield's own time per step (ms, min of ``repeats`` episodes of ``steps`` steps:
    the time outside the env's step), with plans against reachable sets and against what
    was sent, in the same run: the corridor (4 robots) and the arena (20), both at L = 4 s
    and the sent setting's L."""
    rows: list[dict[str, Any]] = []
    for scenario, n in (("corridor", 4), ("arena", 20)):
        for fallback, horizon in (("safe_time+plan", 4.0), ("safe_time+plan+sent", 4.0),
                                  ("safe_time+plan+sent", SENT_HORIZONS[-1])):
            best = math.inf
            for seed in range(repeats):
                env = make_env(scenario, fallback=fallback, n_robots=n, channel=DROPOUTS["ge_loss0.3_burst25"].spec,
                               max_cycles=steps, horizon=horizon)
                inner = env.env.step
                spent = [0.0]

                def timed(actions: Any, inner: Any = inner, spent: list[float] = spent) -> Any:
                    start = time.perf_counter()
                    out = inner(actions)
                    spent[0] += time.perf_counter() - start
                    return out

                env.env.step = timed
                policy = make_policy("patrol")
                observations, _ = env.reset(seed=seed)
                start = time.perf_counter()
                k = 0
                while env.agents:
                    observations, *_ = env.step(policy.act(observations, env.unwrapped.host_view()))
                    k += 1
                best = min(best, (time.perf_counter() - start - spent[0]) / k * 1e3)
                env.close()
            rows.append({"scenario": scenario, "robots": n, "fallback": fallback, "L (s)": horizon,
                         "shield ms / step": round(best, 2)})
    for row in rows:
        peer = next(r for r in rows if r["scenario"] == row["scenario"] and r["fallback"] == "safe_time+plan")
        row["vs safe_time+plan"] = f"{float(row['shield ms / step']) / float(peer['shield ms / step']):.2f}x"
    return rows


def _print(rows: list[dict[str, Any]]) -> None:
    headers = list(rows[0])
    print(markdown_table(headers, [[str(row[h]) for h in headers] for row in rows]))


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--quick", action="store_true", help="1 seed, 50 steps (a smoke run)")
    args = ap.parse_args(argv)
    seeds, steps = (1, 50) if args.quick else (args.seeds, args.steps)
    tasks = _tasks(seeds, steps)
    records = run_ablation(tasks, workers=args.workers, progress=False)
    for task, record in zip(tasks, records):
        record["horizon"] = task.env_options.get("horizon", 2.0)
    rows = []
    dt = 0.2  # the corridor's host period
    for setting in (*SETTINGS, "perfect"):
        for fallback, horizons in ROWS:
            for horizon in horizons:
                sel = [r for r in records if r["dropout"] == setting and r["fallback"] == fallback
                       and r["horizon"] == horizon]
                if not sel:
                    continue
                burst = DROPOUTS[setting].burst if setting in DROPOUTS else math.nan
                rows.append({
                    "dropout": setting, "fallback": fallback, "L (s)": horizon,
                    "waypoints / robot-min": round(_mean(sel, "waypoints_per_robot_minute"), 2),
                    "outage time moving": round(_mean(sel, "moving_outage_fraction"), 3),
                    "mean safe time (s)": round(_mean(sel, "mean_safe_time"), 2),
                    "contacts": sum(int(r["collisions"]) + int(r["wall_collisions"]) for r in sel),
                    "bound on moving (all safe times = L)": (
                        round(moving_bound(horizon, burst, dt), 3) if fallback != "stop" and not math.isnan(burst)
                        else ""),
                })
    print(f"corridor, 4 robots, patrol, {seeds} seeds x {steps} steps per row")
    _print(rows)
    limits = limiter_rows(min(seeds, 3), steps)
    print(f"\nwhat limits the safe times sent (long outages, {min(seeds, 3)} seeds, every packet)")
    _print(limits)
    arena_seeds = 1 if args.quick else min(seeds, 3)
    arena = arena_rows(arena_seeds, steps)
    print(f"\nthe arena, 20 robots, patrol ({arena_seeds} seeds x {steps} steps per row)")
    _print(arena)
    repeats = 1 if args.quick else 3
    costs = cost_rows(steps, repeats)
    print(f"\nthe shield's own time per step (the policy's and the env's excluded; min of {repeats} episodes of "
          f"{steps} steps, the patrol, long outages)")
    _print(costs)
    return rows + limits + arena + costs


if __name__ == "__main__":
    main()
