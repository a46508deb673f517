"""Vector env speed: env-steps per second of ``patrol_v0.vector_env`` against VMAS ``navigation``.

One env-step is one copy's team stepping once: a vector step of ``B`` copies counts ``B``.
The peer, VMAS (package ``vmas``, its ``navigation`` scenario, 4 agents, continuous
actions, CPU, ``torch.set_num_threads(1)``), runs IN THE SAME PROCESS AND THE SAME RUN,
its blocks interleaved with ours: the machine may be shared and loaded, so the target is
judged by the ratio, not by absolute rates.

========================================  =====================  ==============================
case                                      peer                   target
========================================  =====================  ==============================
corridor N=4, ``fallback="safe_time"``,   VMAS navigation,       ratio >= 2
256 copies                                4 agents, 256 envs
corridor N=4, 1 / 16 / 64 / 1,024         VMAS at the same B     (reported)
copies; bare, ``safe_time``,
``safe_time`` + ``filter="cbf"``
arena N=20, 64 copies, bare and shielded  --                     (reported)
memory: 256 copies, 10^6 env-steps        --                     RSS growth < 20 MB
PPO (SB3, ``DEFAULT_PPO_KWARGS``) on the  SuperSuit backend,     (reported: end to end and
vector backend, 4 and 64 copies           4 copies               rollout collection alone)
========================================  =====================  ==============================

Method: each case builds its vector env once (VMAS: ``vmas.make_env``), resets it with
``--seed``, runs ``--warmup`` untimed steps, then ``--repeats`` timed blocks
(``time.perf_counter``) of about ``4000 * --scale`` env-steps each, interleaved round-robin
over the cases (block r of every case, then block r + 1), so that a change of load hits
all alike. A case's rate is the median over its blocks; a ratio is the median of the
paired block ratios. Actions are uniform in [-1, 1], drawn before timing. ``max_cycles``
is beyond the last timed step (no autoreset inside the timing; VMAS does not reset in
``step`` either). The default patrol channel (Gilbert-Elliott, 20 % loss, bursts of 5).
The memory check runs 256 shielded corridor copies (``max_cycles`` 500: autoresets
included) for ``--memory-steps`` env-steps after a warm-up and reports the growth of the
resident set (``/proc/self/statm``) from the end of the warm-up.

Usage::

    python benchmarks/bench_vector.py [--quick] [--repeats 5] [--warmup 20] [--seed 0]
        [--scale 1.0] [--memory-steps 1000000] [--ppo-timesteps 131072] [--json out/bench_vector.json]
        [--strict]

``--quick`` is a smoke run (one tiny block per case, copies 1 and 4, a short memory run:
its numbers mean nothing). ``main(argv)`` returns ``{"config": ..., "rows": [...],
"memory": {...}}``.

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
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

TARGET_RATIO = 2.0
MEMORY_LIMIT_MB = 20.0


@dataclass(frozen=True)
class Case:
    """One measured configuration: ``kind`` "patrol" or "vmas"; ``copies`` envs stepped
    together; for patrol, the scenario, team size, fallback and filter."""

    kind: str
    copies: int
    scenario: str = "corridor"
    n: int = 4
    fallback: str | None = None
    filter: str | None = None

    @property
    def label(self) -> str:
        if self.kind == "vmas":
            return f"VMAS navigation N={self.n}"
        shield = "bare" if self.fallback is None else self.fallback + ("+" + self.filter if self.filter else "")
        return f"{self.scenario} N={self.n} {shield}"

    @property
    def key(self) -> str:
        return f"{self.label} B={self.copies}"


def cases(quick: bool) -> list[Case]:
    sizes = (1, 4) if quick else (1, 16, 64, 256, 1024)
    out = []
    for b in sizes:
        out += [Case("patrol", b), Case("patrol", b, fallback="safe_time"),
                Case("patrol", b, fallback="safe_time", filter="cbf"), Case("vmas", b)]
    arena = 4 if quick else 64
    out += [Case("patrol", arena, "arena", 20), Case("patrol", arena, "arena", 20, "safe_time"),
            Case("patrol", arena, "arena", 20, "safe_time", "cbf")]
    return out


def peer_of(case: Case) -> str | None:
    """The VMAS case a corridor case is compared with (the same number of copies)."""
    if case.kind == "patrol" and case.scenario == "corridor":
        return Case("vmas", case.copies).key
    return None


def target_of(case: Case, quick: bool) -> float | None:
    big = 4 if quick else 256
    if case == Case("patrol", big, fallback="safe_time"):
        return TARGET_RATIO
    return None


def _vmas_env(copies: int, n: int, seed: int) -> tuple[Any, Callable[[], None]]:
    try:
        import torch
        import vmas
    except ImportError as err:
        raise SystemExit(f"the peer needs the package {err.name} (the bench extra: make install)") from None
    torch.set_num_threads(1)
    env = vmas.make_env("navigation", num_envs=copies, device="cpu", continuous_actions=True, n_agents=n,
                        seed=seed)
    env.reset()
    gen = torch.Generator().manual_seed(seed)
    pool = [[torch.rand(copies, 2, generator=gen) * 2 - 1 for _ in range(n)] for _ in range(8)]
    state = {"i": 0}

    def step() -> None:
        env.step(pool[state["i"] % len(pool)])
        state["i"] += 1

    return env, step


def _patrol_env(case: Case, seed: int, max_cycles: int) -> tuple[Any, Callable[[], None]]:
    from safetime_env import patrol_v0

    env = patrol_v0.vector_env(case.copies, scenario=case.scenario, n_robots=case.n, fallback=case.fallback,
                               filter=case.filter, max_cycles=max_cycles)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    pool = [rng.uniform(-1, 1, (case.copies, case.n, 2)) for _ in range(8)]
    state = {"i": 0}

    def step() -> None:
        env.step(pool[state["i"] % len(pool)])
        state["i"] += 1

    return env, step


def run(repeats: int, warmup: int, seed: int, scale: float, quick: bool) -> list[dict]:
    chosen = cases(quick)
    steps = {c.key: 2 if quick else max(5, round(4000 * scale / c.copies)) for c in chosen}
    horizon = warmup + repeats * max(steps.values()) + 10
    steppers = {}
    for c in chosen:
        env, step = _vmas_env(c.copies, c.n, seed) if c.kind == "vmas" else _patrol_env(c, seed, horizon)
        for _ in range(warmup):
            step()
        steppers[c.key] = (env, step)
    blocks: dict[str, list[float]] = {c.key: [] for c in chosen}
    for _ in range(repeats):
        for c in chosen:
            step = steppers[c.key][1]
            gc.collect()
            t0 = time.perf_counter()
            for _ in range(steps[c.key]):
                step()
            blocks[c.key].append(c.copies * steps[c.key] / (time.perf_counter() - t0))
    rows = []
    for c in chosen:
        peer = peer_of(c)
        ratio = None
        if peer is not None:
            ratio = float(np.median(np.asarray(blocks[c.key]) / np.asarray(blocks[peer])))
        target = target_of(c, quick)
        rows.append({"case": c.label, "copies": c.copies, "env_steps_per_s": float(np.median(blocks[c.key])),
                     "block_rates": blocks[c.key], "peer": peer, "ratio": ratio, "target": target,
                     "passed": None if target is None or ratio is None else bool(ratio >= target)})
    return rows


def ppo_throughput(timesteps: int, seed: int, quick: bool = False) -> list[dict]:
    """PPO (``training.DEFAULT_PPO_KWARGS``, one torch thread, the shielded corridor with 4
    robots) on both training backends: robot-steps per second end to end and in rollout
    collection alone (env + policy forward), SuperSuit with 4 copies (``safetime train``'s
    default) against the vector backend with 4 and 64 copies (``quick``: 1, 1 and 2 copies,
    rollouts of 32 steps and one epoch, a smoke run)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    from safetime_env.training import DEFAULT_PPO_KWARGS, make_vec_env

    torch.set_num_threads(1)
    rows: list[dict[str, Any]] = []
    kwargs = {**DEFAULT_PPO_KWARGS, **({"n_steps": 32, "batch_size": 64, "n_epochs": 1} if quick else {})}
    for backend, copies in (("supersuit", 1), ("vector", 1), ("vector", 2)) if quick else (
            ("supersuit", 4), ("vector", 4), ("vector", 64)):
        with make_vec_env(copies, seed, shield=True, backend=backend) as vec:
            model = PPO("MlpPolicy", VecMonitor(vec), seed=seed, device="cpu", verbose=0, **kwargs)
            collect = model.collect_rollouts
            spent = [0.0]

            def timed(*args: Any, _collect: Any = collect, spent: list[float] = spent, **kwargs: Any) -> Any:
                t0 = time.perf_counter()
                out = _collect(*args, **kwargs)
                spent[0] += time.perf_counter() - t0
                return out

            model.collect_rollouts = timed  # type: ignore[method-assign]
            t0 = time.perf_counter()
            model.learn(total_timesteps=timesteps)
            total = time.perf_counter() - t0
        rows.append({"backend": backend, "copies": copies, "robot_steps": int(model.num_timesteps),
                     "end_to_end": model.num_timesteps / total, "collection": model.num_timesteps / spent[0],
                     "update_share": 1.0 - spent[0] / total})
    ref = rows[0]
    for r in rows:
        r["ratio_end_to_end"] = r["end_to_end"] / ref["end_to_end"]
        r["ratio_collection"] = r["collection"] / ref["collection"]
    return rows


def format_ppo_table(rows: list[dict]) -> str:
    lines = ["| PPO backend | copies | robot-steps/s end to end | vs SuperSuit | collection robot-steps/s | "
             "vs SuperSuit | time in SB3's update |", "|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['backend']} | {r['copies']} | {r['end_to_end']:,.0f} | {r['ratio_end_to_end']:.2f}x | "
                     f"{r['collection']:,.0f} | {r['ratio_collection']:.2f}x | {100 * r['update_share']:.0f} % |")
    return "\n".join(lines)


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def memory(env_steps: int, copies: int, seed: int) -> dict:
    """RSS growth over ``env_steps`` env-steps of shielded corridor copies (autoresets included)."""
    from safetime_env import patrol_v0

    env = patrol_v0.vector_env(copies, fallback="safe_time")
    env.reset(seed=seed)
    pool = np.random.default_rng(seed).uniform(-1, 1, (8, copies, 4, 2))
    for i in range(600):  # past the first autoreset
        env.step(pool[i % 8])
    gc.collect()
    before = _rss_mb()
    steps = max(1, env_steps // copies)
    t0 = time.perf_counter()
    for i in range(steps):
        env.step(pool[i % 8])
    seconds = time.perf_counter() - t0
    gc.collect()
    grown = _rss_mb() - before
    return {"copies": copies, "env_steps": steps * copies, "rss_before_mb": before, "rss_growth_mb": grown,
            "seconds": seconds, "limit_mb": MEMORY_LIMIT_MB, "passed": bool(grown < MEMORY_LIMIT_MB)}


def format_table(rows: list[dict]) -> str:
    lines = ["| case | copies | env-steps/s | vs VMAS (same B) | target |", "|---|---:|---:|---:|---|"]
    for r in rows:
        ratio = "" if r["ratio"] is None else f"{r['ratio']:.2f}x"
        target = "" if r["target"] is None else f">= {r['target']:g}x " + ("ok" if r["passed"] else "FAILS")
        lines.append(f"| {r['case']} | {r['copies']} | {r['env_steps_per_s']:,.0f} | {ratio} | {target} |")
    return "\n".join(lines)


def _parse(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="smoke run: tiny blocks, copies 1 and 4")
    p.add_argument("--repeats", type=int, default=5, help="timed blocks per case (median)")
    p.add_argument("--warmup", type=int, default=20, help="untimed steps per case first")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scale", type=float, default=1.0, help="multiplies the env-steps per block (4000)")
    p.add_argument("--memory-steps", type=int, default=1_000_000, help="env-steps of the memory check")
    p.add_argument("--ppo-timesteps", type=int, default=131_072,
                   help="robot-steps of each PPO throughput run (0: skip them)")
    p.add_argument("--json", default=None, help="also write the results to this file")
    p.add_argument("--strict", action="store_true", help="exit status 1 when a target fails")
    args = p.parse_args(argv)
    for name in ("repeats", "warmup", "memory_steps", "ppo_timesteps"):
        low = 0 if name in ("warmup", "ppo_timesteps") else 1
        if getattr(args, name) < low:
            p.error(f"--{name.replace('_', '-')} must be >= {low}")
    if not args.scale > 0:
        p.error("--scale must be > 0")
    return args


def main(argv: list[str] | None = None) -> dict:
    args = _parse(argv)
    repeats, warmup = (1, 1) if args.quick else (args.repeats, args.warmup)
    config = {"quick": args.quick, "repeats": repeats, "warmup": warmup, "seed": args.seed, "scale": args.scale,
              "python": platform.python_version(), "numpy": np.__version__, "cpus": os.cpu_count(),
              "loadavg_before": list(os.getloadavg())}
    t0 = time.perf_counter()
    rows = run(repeats, warmup, args.seed, args.scale, args.quick)
    mem = memory(2_000 if args.quick else args.memory_steps, 4 if args.quick else 256, args.seed)
    ppo = (ppo_throughput(128 if args.quick else args.ppo_timesteps, args.seed, quick=args.quick)
           if args.ppo_timesteps else [])
    config["wall_s"] = time.perf_counter() - t0
    config["loadavg_after"] = list(os.getloadavg())
    print(format_table(rows))
    if ppo:
        print("\n" + format_ppo_table(ppo))
    print(f"\nmemory: {mem['copies']} copies, {mem['env_steps']:,} env-steps in {mem['seconds']:.1f} s: "
          f"RSS {mem['rss_before_mb']:.0f} MB, growth {mem['rss_growth_mb']:+.1f} MB "
          f"(limit {MEMORY_LIMIT_MB:g} MB: {'ok' if mem['passed'] else 'FAILS'})")
    print(f"{repeats} block(s) per case, median; ratios are medians of paired blocks. load average "
          f"before/after: {' '.join(f'{x:.2f}' for x in config['loadavg_before'])} / "
          f"{' '.join(f'{x:.2f}' for x in config['loadavg_after'])} on {config['cpus']} CPUs; "
          f"{config['wall_s']:.1f} s." + ("  (--quick: the numbers mean nothing)" if args.quick else ""))
    result = {"config": config, "rows": rows, "memory": mem, "ppo": ppo}
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(result, indent=2))
        tmp.replace(path)  # an old result is replaced only by a complete new one
    if args.strict and (any(r["passed"] is False for r in rows) or not mem["passed"]):
        sys.exit(1)
    return result


if __name__ == "__main__":
    main()
