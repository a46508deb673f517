"""Benchmark of the safe-time kernel (:mod:`safetime_env.safetime`) against the thesis method.

The study itself lives in :mod:`safetime_env.scaling` (also ``safetime bench``): median wall
time of one ``safe_times`` call, certified kernel vs the thesis's method (Def 17 as printed),
their ratio, and how often the thesis's safe time is *later* than the certified one
("unsafe"; with the robots' radius, E1 + E2 + E3, and with radius 0, E1 + E2 only), for the
thesis's Figure 13 sweep (N = 1, 6, ..., 86 in a fixed box of side sqrt(86 / 2) = 6.56 m)
and N = 100, 1,000, 10,000 at 2 robots/m^2. GRITSBot numbers: v_max 0.254 m/s, w_max 2 pi
rad/s, L = 2 s, radius 0.05 m. This script pins the process to one CPU and one BLAS thread.

After the table, one row with per-robot limits (a mixed team, issue 14): N = 1,000 at 2
robots/m^2, each robot's v_max uniform in 0.15-0.3 m/s, w_max in 3.5-7 rad/s, radius in
0.04-0.07 m, its command uniform within its own limits; the same scenes with scalar limits
(the team's largest v_max and w_max, what a scalar kernel would have to assume) for
comparison. Target (issue 14): under 2 ms per call (numba).

Then one row with plans (issue 15): N = 1,000 at 2 robots/m^2 (GRITSBot limits), each
robot's open-loop path a plan of K = 8 arcs (``--plan K`` for another K), each arc's
command uniform in the limits and its duration uniform in 0-2L/K (so the plans end around
the horizon, some before it); the same scenes with the first arcs run as (N, 2) commands
for comparison. Target (issue 15): under 5 ms per call at K = 8 (numba).

Usage::

    python benchmarks/bench_safetime.py            # full table
    python benchmarks/bench_safetime.py --quick    # small, test-sized run
    python benchmarks/bench_safetime.py --mixed    # the per-robot limits row only
    python benchmarks/bench_safetime.py --plan 8   # the plans row only (K = 8 arcs)

Version history: v0 (initial); v1: the per-robot limits row; v2: the plans row, ``--plan K``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import functools  # noqa: E402

import numpy as np  # noqa: E402

from safetime_env.safetime import BACKENDS, default_backend, safe_times  # noqa: E402
from safetime_env.scaling import (  # noqa: E402
    DENSITY,
    HORIZON,
    RADIUS,
    V_MAX,
    format_scaling_table,
    median_time,
    random_scene,
    run_scaling,
)

#: The mixed team of the per-robot limits row (issue 14's ranges).
MIXED_V, MIXED_W, MIXED_R = (0.15, 0.3), (3.5, 7.0), (0.04, 0.07)


def _pin_one_cpu() -> str:
    try:
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        return f"pinned to CPU {cpu}"
    except (AttributeError, OSError):
        return "not pinned (no sched_setaffinity)"


def _median_time(fn: Callable[[], object], reps: int) -> float:
    fn()  # warm (the first numba call compiles or loads the cache)
    return median_time(fn, reps)


def run_mixed(n: int = 1000, scenes: int = 3, reps: int = 21, seed: int = 0) -> dict[str, Any]:
    """Median ms per call with per-robot limits (and with the team's largest limits as
    scalars, on the same scenes) at ``n`` robots, 2 robots/m^2, for each available backend."""
    rng = np.random.default_rng(seed)
    side = float(np.sqrt(n / DENSITY))
    backends = [b for b in BACKENDS if b == "numpy" or default_backend() == b]
    times: dict[tuple[str, str], list[float]] = {(b, kind): [] for b in backends for kind in ("mixed", "scalar")}
    limited = []
    for _ in range(scenes):
        poses, _ = random_scene(rng, n, side, radius=MIXED_R[1])
        vm, wm, radii = (rng.uniform(*span, n) for span in (MIXED_V, MIXED_W, MIXED_R))
        commands = np.c_[rng.uniform(-1, 1, n) * vm, rng.uniform(-1, 1, n) * wm]
        for kind, limits in (("mixed", dict(v_max=vm, w_max=wm)), ("scalar", dict(v_max=vm.max(), w_max=wm.max()))):
            kw = dict(radius=radii, horizon=HORIZON, **limits)
            for b in backends:
                times[b, kind].append(_median_time(functools.partial(safe_times, poses, commands, backend=b, **kw),
                                                   reps))
        s = safe_times(poses, commands, v_max=vm, w_max=wm, radius=radii, horizon=HORIZON)
        limited.append(np.mean(s < HORIZON))
    row = {"n": n, "side": side, "label": "per-robot limits", "backend": default_backend(),
           "limited": float(np.mean(limited))}
    for b in backends:
        suffix = "" if b == default_backend() else "_numpy"
        row["cert" + suffix] = float(np.median(times[b, "mixed"]))
        row["scalar" + suffix] = float(np.median(times[b, "scalar"]))
    return row


def random_plans(rng: np.random.Generator, n: int, k: int) -> np.ndarray:
    """``(n, k, 3)`` plans: commands uniform in the GRITSBot limits, durations uniform in
    ``0-2L/k``."""
    return np.stack((rng.uniform(-V_MAX, V_MAX, (n, k)), rng.uniform(-2 * np.pi, 2 * np.pi, (n, k)),
                     rng.uniform(0.0, 2.0 * HORIZON / k, (n, k))), axis=-1)


def run_plan(n: int = 1000, k: int = 8, scenes: int = 3, reps: int = 21, seed: int = 0) -> dict[str, Any]:
    """Median ms per call with plans of ``k`` arcs (and with their first arcs as (N, 2)
    commands, on the same scenes) at ``n`` robots, 2 robots/m^2, for each available backend."""
    rng = np.random.default_rng(seed)
    side = float(np.sqrt(n / DENSITY))
    backends = [b for b in BACKENDS if b == "numpy" or default_backend() == b]
    times: dict[tuple[str, str], list[float]] = {(b, kind): [] for b in backends for kind in ("plan", "arc")}
    limited = []
    kw: dict[str, Any] = dict(v_max=V_MAX, w_max=2 * np.pi, radius=RADIUS, horizon=HORIZON)
    for _ in range(scenes):
        poses, _ = random_scene(rng, n, side)
        plans = random_plans(rng, n, k)
        for kind, commands in (("plan", plans), ("arc", plans[:, 0, :2])):
            for b in backends:
                times[b, kind].append(_median_time(functools.partial(safe_times, poses, commands, backend=b, **kw),
                                                   reps))
        limited.append(np.mean(safe_times(poses, plans, **kw) < HORIZON))
    row = {"n": n, "k": k, "side": side, "label": "plans", "backend": default_backend(),
           "limited": float(np.mean(limited))}
    for b in backends:
        suffix = "" if b == default_backend() else "_numpy"
        row["cert" + suffix] = float(np.median(times[b, "plan"]))
        row["arc" + suffix] = float(np.median(times[b, "arc"]))
    return row


def format_plan_row(row: dict[str, Any]) -> str:
    backend = row["backend"]
    lines = [f"| N | K | scene | plans ms ({backend}) | first arcs (N, 2) ms ({backend}) | plans ms (NumPy) "
             "| first arcs ms (NumPy) | limited |", "|---|---|---|---|---|---|---|---|"]
    numpy = row.get("cert_numpy", row["cert"]), row.get("arc_numpy", row["arc"])
    lines.append(f"| {row['n']} | {row['k']} | {DENSITY:g}/m^2, {row['side']:.1f} m | {row['cert'] * 1e3:.3f} | "
                 f"{row['arc'] * 1e3:.3f} | {numpy[0] * 1e3:.3f} | {numpy[1] * 1e3:.3f} | {row['limited']:.0%} |")
    lines.append(f"plans: {row['k']} arcs per robot, commands uniform in the limits, durations uniform in "
                 f"0-{2 * HORIZON / row['k']:.2g} s; first arcs = the same scenes with each plan's first arc as an "
                 "(N, 2) command; target (issue 15): < 5 ms at K = 8 (numba)")
    return "\n".join(lines)


def format_mixed_row(row: dict[str, Any]) -> str:
    backend = row["backend"]
    lines = [f"| N | scene | per-robot limits ms ({backend}) | scalar (team max) ms ({backend}) | per-robot ms (NumPy) "
             "| scalar ms (NumPy) | limited |", "|---|---|---|---|---|---|---|"]
    numpy = row.get("cert_numpy", row["cert"]), row.get("scalar_numpy", row["scalar"])
    lines.append(f"| {row['n']} | {DENSITY:g}/m^2, {row['side']:.1f} m, mixed team | {row['cert'] * 1e3:.3f} | "
                 f"{row['scalar'] * 1e3:.3f} | {numpy[0] * 1e3:.3f} | {numpy[1] * 1e3:.3f} | {row['limited']:.0%} |")
    lines.append(f"mixed team: v_max {MIXED_V[0]}-{MIXED_V[1]} m/s, w_max {MIXED_W[0]}-{MIXED_W[1]} rad/s, radius "
                 f"{MIXED_R[0]}-{MIXED_R[1]} m per robot; scalar = the same scenes with the team's largest limits; "
                 "limited = robots whose safe time is below the horizon; target (issue 14): < 2 ms (numba)")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> list[dict[str, Any]]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="small, test-sized run")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--mixed", action="store_true", help="only the per-robot limits row (N = 1,000)")
    parser.add_argument("--plan", type=int, metavar="K", default=None,
                        help="only the plans row (N = 1,000, plans of K arcs)")
    args = parser.parse_args(argv)
    if args.plan is not None and args.plan < 1:
        parser.error("--plan K needs K >= 1")
    pin = _pin_one_cpu() if not args.quick else "not pinned (--quick)"
    n_quick = dict(scenes=1 if args.quick else 3, reps=3 if args.quick else 21, seed=args.seed)
    if args.plan is not None:
        print(f"safe-time kernel with plans; {pin}; 1 BLAS/OpenMP thread; median wall time per call"
              f"{' (quick)' if args.quick else ''}\n")
        plan = run_plan(1000, args.plan, **n_quick)
        print(format_plan_row(plan))
        return [plan]
    if args.mixed:
        print(f"safe-time kernel with per-robot limits; {pin}; 1 BLAS/OpenMP thread; median wall time per call"
              f"{' (quick)' if args.quick else ''}\n")
        mixed = run_mixed(1000, scenes=1 if args.quick else 3, reps=3 if args.quick else 21, seed=args.seed)
        print(format_mixed_row(mixed))
        return [mixed]
    print(f"safe-time kernel benchmark: v_max {V_MAX} m/s, w_max 2 pi rad/s, L {HORIZON} s, radius {RADIUS} m; "
          f"{pin}; 1 BLAS/OpenMP thread; median wall time per call (certified ms, thesis ms)"
          f"{' (quick)' if args.quick else ''}\n")
    rows = run_scaling(quick=args.quick, seed=args.seed)
    print(format_scaling_table(rows))
    mixed = run_mixed(1000, scenes=1 if args.quick else 3, reps=3 if args.quick else 21, seed=args.seed)
    print("\nper-robot limits (issue 14):\n" + format_mixed_row(mixed))
    plan = run_plan(1000, 8, **n_quick)
    print("\nplans (issue 15):\n" + format_plan_row(plan))
    return rows + [mixed, plan]


if __name__ == "__main__":
    main()
