"""Benchmark of the safe-time kernel (:mod:`safetime_env.safetime`) against the thesis method.

The study itself lives in :mod:`safetime_env.scaling` (also ``safetime bench``): median wall
time of one ``safe_times`` call, certified kernel vs the thesis's method (Def 17 as printed),
their ratio, and how often the thesis's safe time is *later* than the certified one
("unsafe"; with the robots' radius, E1 + E2 + E3, and with radius 0, E1 + E2 only), for the
thesis's Figure 13 sweep (N = 1, 6, ..., 86 in a fixed box of side sqrt(86 / 2) = 6.56 m)
and N = 100, 1,000, 10,000 at 2 robots/m^2. GRITSBot numbers: v_max 0.254 m/s, w_max 2 pi
rad/s, L = 2 s, radius 0.05 m. This script pins the process to one CPU and one BLAS thread.

Usage::

    python benchmarks/bench_safetime.py            # full table
    python benchmarks/bench_safetime.py --quick    # small, test-sized run

Version history: v0 (initial).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402

from safetime_env.scaling import HORIZON, RADIUS, V_MAX, format_scaling_table, run_scaling  # noqa: E402


def _pin_one_cpu() -> str:
    try:
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        return f"pinned to CPU {cpu}"
    except (AttributeError, OSError):
        return "not pinned (no sched_setaffinity)"


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="small, test-sized run")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    pin = _pin_one_cpu() if not args.quick else "not pinned (--quick)"
    print(f"safe-time kernel benchmark: v_max {V_MAX} m/s, w_max 2 pi rad/s, L {HORIZON} s, radius {RADIUS} m; "
          f"{pin}; 1 BLAS/OpenMP thread; median wall time per call (certified ms, thesis ms)"
          f"{' (quick)' if args.quick else ''}\n")
    rows = run_scaling(quick=args.quick, seed=args.seed)
    print(format_scaling_table(rows))
    return rows


if __name__ == "__main__":
    main()
