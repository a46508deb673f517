"""Env speed: steps per second of patrol_v0 against PettingZoo MPE ``simple_spread``.

Steps the parallel API with seeded random actions (uniform over each agent's action
space, a pool drawn before timing) and reports steps per second, one env step being one
call of ``env.step`` for the whole team. The peer, MPE ``simple_spread`` (package
``mpe2``, continuous actions), runs IN THE SAME PROCESS AND THE SAME RUN: the machine may
be shared and loaded, so the targets are judged by ratios, not by absolute rates.

==================  ======  ==============================  ================================
scenario            N       peer                            target
==================  ======  ==============================  ================================
patrol corridor     4       simple_spread N = 3             ratio >= 1 (at least as fast)
patrol arena        20      simple_spread N = 20            ratio >= 10
patrol arena        100     --                              (scaling, reported only)
patrol arena        1,000   --                              (scaling, reported only)
simple_spread       3, 20   (the peers)
==================  ======  ==============================  ================================

Method: every scenario gets one env, reset with ``--seed``, ``--warmup`` untimed steps,
then ``--repeats`` timed blocks (``time.perf_counter``) of a fixed number of steps each.
The blocks are interleaved round-robin over the scenarios (block r of every scenario, then
block r + 1, ...), so that a change of machine load hits all of them alike; each
scenario's rate is the median over its blocks, and a ratio is the median over the blocks
of the paired ratio (block r of the scenario / block r of its peer). ``max_cycles`` is set
beyond the last timed step, so no episode ends (no reset) inside the timing. The default
patrol channel (Gilbert-Elliott, 20 % loss) is used, with no shield.

Usage::

    python benchmarks/bench_env.py [--quick] [--repeats 7] [--warmup 50] [--seed 0]
        [--scale 1.0] [--json out/bench_env.json] [--strict]

``--quick`` is a smoke run (a few steps per scenario, one block: its rates mean nothing);
``--scale`` multiplies the steps per block; ``--strict`` exits with status 1 when a target
fails. ``main(argv)`` returns ``{"config": ..., "rows": [...]}`` (one row per scenario:
``scenario, n, steps_per_s, block_rates, peer, ratio, target, passed``).

Version history: v0 (initial).
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

ACTION_POOL = 64  # distinct random action dicts per scenario, cycled during timing


@dataclass(frozen=True)
class Case:
    """One benchmarked scenario: ``kind`` is ``"patrol"`` or ``"mpe"``."""

    label: str
    kind: str
    name: str
    n: int
    steps: int                      # steps per timed block (full run)
    peer: str | None = None         # the peer case, named "<name> N=<n>"
    target: float | None = None     # required ratio vs the peer

    def __post_init__(self) -> None:
        if self.kind not in ("patrol", "mpe"):
            raise ValueError(f"kind must be 'patrol' or 'mpe', got {self.kind!r}")
        if self.n < 1 or self.steps < 1:
            raise ValueError(f"n and steps must be >= 1, got {self.n}, {self.steps}")


CASES = (
    Case("patrol corridor", "patrol", "corridor", 4, 600, peer="simple_spread N=3", target=1.0),
    Case("patrol arena", "patrol", "arena", 20, 400, peer="simple_spread N=20", target=10.0),
    Case("patrol arena", "patrol", "arena", 100, 120),
    Case("patrol arena", "patrol", "arena", 1000, 12),
    Case("simple_spread", "mpe", "simple_spread", 3, 600),
    Case("simple_spread", "mpe", "simple_spread", 20, 40),
)


def _key(case: Case) -> str:
    """How a peer is named: ``"<name> N=<n>"``, e.g. ``"simple_spread N=3"``."""
    return f"{case.name} N={case.n}"


def make_env(case: Case, max_cycles: int) -> Any:
    """The parallel env of ``case``, its episodes ``max_cycles`` steps long."""
    if case.kind == "patrol":
        from safetime_env import patrol_v0

        return patrol_v0.parallel_env(scenario=case.name, n_robots=case.n, max_cycles=max_cycles)
    return simple_spread_module().parallel_env(N=case.n, continuous_actions=True, max_cycles=max_cycles)


def simple_spread_module() -> ModuleType:
    """MPE's ``simple_spread`` module: ``simple_spread_v4`` (mpe2 >= 1.2, the same
    scenario renamed) or, from an older mpe2, ``simple_spread_v3``."""
    try:
        import mpe2
    except ImportError as err:  # the peer is part of the benchmark: no silent skip
        raise RuntimeError("the peer needs the package mpe2 (pip install mpe2)") from err
    import importlib

    for name in ("simple_spread_v4", "simple_spread_v3"):
        try:
            return importlib.import_module(f"mpe2.{name}")
        except ImportError:
            continue
    raise RuntimeError(f"mpe2 {getattr(mpe2, '__version__', '?')} has neither simple_spread_v4 "
                       "nor simple_spread_v3")


def action_pool(env: Any, rng: np.random.Generator, size: int) -> list[dict[str, np.ndarray]]:
    """``size`` dicts of uniform random actions within each agent's Box action space."""
    pool = []
    for _ in range(size):
        acts = {}
        for agent in env.agents:
            space = env.action_space(agent)
            acts[agent] = rng.uniform(space.low, space.high).astype(space.dtype)
        pool.append(acts)
    return pool


class _Runner:
    """An env, its action pool and its position in the pool."""

    def __init__(self, case: Case, steps: int, warmup: int, repeats: int, seed: int) -> None:
        self.case, self.steps = case, steps
        self.env = make_env(case, max_cycles=warmup + steps * repeats + 10)
        self.env.reset(seed=seed)
        self.pool = action_pool(self.env, np.random.default_rng(seed), min(ACTION_POOL, max(steps, 1)))
        self.k = 0
        self.rates: list[float] = []
        self._run(warmup)

    def _run(self, n_steps: int) -> None:
        env, pool, size = self.env, self.pool, len(self.pool)
        k = self.k
        for _ in range(n_steps):
            env.step(pool[k % size])
            k += 1
        self.k = k
        if not env.agents:  # max_cycles is set beyond the run: never inside the timing
            raise RuntimeError(f"{_key(self.case)}: the episode ended inside the benchmark")

    def block(self) -> None:
        gc.collect()
        t0 = time.perf_counter()
        self._run(self.steps)
        self.rates.append(self.steps / (time.perf_counter() - t0))

    def close(self) -> None:
        self.env.close()


def run(cases: Sequence[Case] = CASES, repeats: int = 7, warmup: int = 50, seed: int = 0, scale: float = 1.0,
        quick: bool = False) -> list[dict[str, Any]]:
    """Measure every case (see the module docstring); returns one row per case."""
    if quick:
        repeats, warmup = 1, 1
    if repeats < 1 or warmup < 0 or not scale > 0:
        raise ValueError(f"need repeats >= 1, warmup >= 0, scale > 0; got {repeats}, {warmup}, {scale}")
    keys = {_key(case) for case in cases}
    for case in cases:
        if case.peer is not None and case.peer not in keys:
            raise ValueError(f"{_key(case)}: its peer {case.peer!r} is not among the cases")
    runners = []
    for case in cases:
        steps = 3 if quick else max(1, int(round(case.steps * scale)))
        runners.append(_Runner(case, steps, warmup, repeats, seed))
    try:
        for _ in range(repeats):
            for r in runners:
                r.block()
    finally:
        for r in runners:
            r.close()
    by_key = {_key(r.case): r for r in runners}
    rows: list[dict[str, Any]] = []
    for r in runners:
        case = r.case
        row: dict[str, Any] = {
            "scenario": case.label, "n": case.n, "steps_per_block": r.steps,
            "steps_per_s": float(np.median(r.rates)), "block_rates": [float(x) for x in r.rates],
            "peer": case.peer, "ratio": None, "target": case.target, "passed": None,
        }
        if case.peer is not None:
            peer = by_key[case.peer]
            row["ratio"] = float(np.median(np.asarray(r.rates) / np.asarray(peer.rates)))
            row["passed"] = bool(row["ratio"] >= case.target)
        rows.append(row)
    return rows


def format_table(rows: list[dict[str, Any]]) -> str:
    head = f"{'scenario':<17} {'N':>5} {'steps/s':>10} {'ratio vs peer':>22} {'target':>8} {'result':>7}"
    lines = [head, "-" * len(head)]
    for row in rows:
        if row["peer"] is None:
            ratio, target, result = "-", "-", "-"
        else:
            ratio = f"{row['ratio']:.2f} ({row['peer'].replace('simple_spread', 'ss')})"
            target = f">= {row['target']:g}"
            result = "PASS" if row["passed"] else "FAIL"
        lines.append(f"{row['scenario']:<17} {row['n']:>5} {row['steps_per_s']:>10.1f} {ratio:>22} "
                     f"{target:>8} {result:>7}")
    return "\n".join(lines)


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="smoke run: 3 steps per scenario, one block")
    p.add_argument("--repeats", type=int, default=7, help="timed blocks per scenario (median)")
    p.add_argument("--warmup", type=int, default=50, help="untimed steps per scenario first")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scale", type=float, default=1.0, help="multiplies the steps per block")
    p.add_argument("--json", default=None, help="also write the results to this file")
    p.add_argument("--strict", action="store_true", help="exit status 1 when a target fails")
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    args = _parse(argv)
    config = {
        "quick": args.quick, "repeats": 1 if args.quick else args.repeats,
        "warmup": 1 if args.quick else args.warmup, "seed": args.seed, "scale": args.scale,
        "python": platform.python_version(), "numpy": np.__version__,
        "cpus": os.cpu_count(), "loadavg_before": list(os.getloadavg()),
    }
    t0 = time.perf_counter()
    rows = run(repeats=args.repeats, warmup=args.warmup, seed=args.seed, scale=args.scale,
               quick=args.quick)
    config["wall_s"] = time.perf_counter() - t0
    config["loadavg_after"] = list(os.getloadavg())
    print(format_table(rows))
    print(f"\n{config['repeats']} block(s) per scenario, median; ratios are medians of paired "
          f"blocks. load average before/after: "
          f"{' '.join(f'{x:.2f}' for x in config['loadavg_before'])} / "
          f"{' '.join(f'{x:.2f}' for x in config['loadavg_after'])} on {config['cpus']} CPUs; "
          f"{config['wall_s']:.1f} s." + ("  (--quick: the rates mean nothing)" if args.quick else ""))
    result = {"config": config, "rows": rows}
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(result, indent=2))
    if args.strict and any(row["passed"] is False for row in rows):
        sys.exit(1)
    return result


if __name__ == "__main__":
    main()
