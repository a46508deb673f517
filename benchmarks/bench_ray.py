"""Ray benchmark: ablation episodes per minute (local processes vs Ray tasks) and PPO
training throughput (RLlib vs the SB3 backend), on this machine.

1. **Ablation.** The same tasks (fallback x dropout x seeds, patrol controller, corridor,
   4 robots) through :func:`safetime_env.ablation.run_ablation` with ``workers=2`` local
   processes, then as Ray tasks (:func:`safetime_env.distributed.ray_map`) on a local Ray
   of 2 CPUs: "cold" is the first run (Ray's workers import the package), "warm" the same
   tasks again; local and warm runs alternate ``--repeats`` times (medians reported; each
   local run spawns its process pool anew, as ``safetime ablate`` does). Ray's start-up is
   timed apart. The records of every run must be identical.
   An episode is one ablation cell and one seed.
2. **PPO.** The same PPO work on the shielded corridor (4 robots, the env's default
   channel): rollouts of 1024 env steps (4096 robot-steps), minibatches of 256, 10 epochs
   (``--epochs``), an MLP of (64, 64), one torch thread in the learner's process. SB3 is
   :func:`safetime_env.training.train` (SuperSuit vec env, 4 env copies in process);
   RLlib is :func:`safetime_env.rllib.rllib_train` with 0 env runners (sampling in
   the driver, as SB3), 1 and 2 (Ray actors). Rates are env steps (team steps) per second
   of the training loop, sampling and learning together; "with setup" is the whole call
   (RLlib: starting a local Ray of 2 CPUs, building env runners and modules, the final
   checkpoint; SB3: building the vec env and model, saving it).

Usage::

    python benchmarks/bench_ray.py [--quick] [--seeds 4] [--steps 150] [--repeats 3] [--timesteps 16384]
        [--epochs 10] [--runners 0 1 2] [--out out/bench_ray]

``--quick`` is a smoke run (4 short episodes, one PPO iteration, one RLlib runner
setting): its rates mean little. Writes ``bench_ray.json`` into ``--out``; ``main(argv)``
returns the results dict. A benchmark, not a test: the full run takes several minutes.

Version history: v0 (initial).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from safetime_env.ablation import make_tasks, run_ablation
from safetime_env.distributed import ray_map, ray_session
from safetime_env.report import json_default, markdown_table
from safetime_env.rllib import rllib_train

T = TypeVar("T")
N_ROBOTS = 4
FRAGMENT = 256  # SB3 n_steps per robot-env: 256 * 4 copies = 1024 env steps per rollout, as RLlib's batch
N_COPIES = 4


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="smoke run: tiny grid, one PPO iteration")
    p.add_argument("--seeds", type=int, default=4, help="seeds per ablation cell")
    p.add_argument("--steps", type=int, default=150, help="steps per ablation episode")
    p.add_argument("--repeats", type=int, default=3, help="interleaved local / Ray runs (median reported)")
    p.add_argument("--timesteps", type=int, default=16_384, help="PPO budget in robot-steps (4096 per iteration)")
    p.add_argument("--epochs", type=int, default=10, help="PPO epochs per iteration")
    p.add_argument("--runners", type=int, nargs="+", default=[0, 1, 2], help="RLlib env runner counts")
    p.add_argument("--out", default="out/bench_ray")
    return p.parse_args(argv)


def _timed(fn: Callable[[], T]) -> tuple[T, float]:
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def bench_ablation(seeds: int, steps: int, repeats: int, quick: bool) -> dict[str, Any]:
    fallbacks = ["stop", "safe_time"] if quick else ["stop", "hold", 0.5, "thesis", "safe_time"]
    dropouts = ["ge_loss0.3_burst25"] if quick else ["ge_loss0.3_burst1", "ge_loss0.3_burst25"]
    tasks = make_tasks({"fallback": fallbacks, "filter": [None], "dropout": dropouts, "policy": ["patrol"]},
                       seeds=seeds, n_robots=N_ROBOTS, max_cycles=steps)
    t = time.perf_counter()
    local_s, warm_s, runs = [], [], []
    with ray_session("local", num_cpus=2):
        start_s = time.perf_counter() - t
        cold, cold_s = _timed(lambda: ray_map(tasks, address="local", progress=False))
        runs.append(cold)
        # Interleaved, so that the other load on a shared machine hits both executors alike.
        for _ in range(repeats):
            local, s = _timed(lambda: run_ablation(tasks, workers=2, progress=False))
            local_s.append(s)
            warm, s = _timed(lambda: ray_map(tasks, address="local", progress=False))
            warm_s.append(s)
            runs += [local, warm]
    same = all(json.dumps(r) == json.dumps(runs[0]) for r in runs)
    per_min = lambda s: 60.0 * len(tasks) / s  # noqa: E731
    local_med, warm_med = float(np.median(local_s)), float(np.median(warm_s))
    return {"episodes": len(tasks), "cells": len(tasks) // seeds, "steps": steps, "identical_records": same,
            "repeats": repeats, "local_runs_s": local_s, "ray_warm_runs_s": warm_s,
            "local_s": local_med, "ray_start_s": start_s, "ray_cold_s": cold_s, "ray_warm_s": warm_med,
            "local_per_min": per_min(local_med), "ray_cold_per_min": per_min(cold_s),
            "ray_warm_per_min": per_min(warm_med)}


def bench_sb3(timesteps: int, epochs: int, out: Path) -> dict[str, Any]:
    from safetime_env.training import train

    t = time.perf_counter()
    r = train(total_timesteps=timesteps, seed=0, shield=True, out_dir=out, n_robots=N_ROBOTS, n_envs=N_COPIES,
              progress_bar=False, log_formats=("csv",), torch_threads=1,
              ppo_kwargs={"n_steps": FRAGMENT, "batch_size": 256, "n_epochs": epochs,
                          "policy_kwargs": {"net_arch": [64, 64]}})
    total = time.perf_counter() - t
    env_steps = r.timesteps // N_ROBOTS
    return {"backend": "sb3", "runners": "in process", "agent_steps": r.timesteps, "env_steps": env_steps,
            "train_s": r.seconds, "total_s": total, "env_steps_per_s": env_steps / r.seconds,
            "env_steps_per_s_with_setup": env_steps / total}


def bench_rllib(timesteps: int, epochs: int, runners: int, out: Path) -> dict[str, Any]:
    t = time.perf_counter()
    r = rllib_train(total_timesteps=timesteps, seed=0, shield=True, out_dir=out, n_robots=N_ROBOTS,
                    num_env_runners=runners, train_batch_size=FRAGMENT * N_COPIES, minibatch_size=256,
                    num_epochs=epochs, eval_episodes=0, progress=False, torch_threads=1)
    loop_s = sum(row["iter_seconds"] for row in r.history)
    total = time.perf_counter() - t
    return {"backend": "rllib", "runners": runners, "agent_steps": r.timesteps, "env_steps": r.env_steps,
            "train_s": loop_s, "total_s": total, "env_steps_per_s": r.env_steps / loop_s,
            "env_steps_per_s_with_setup": r.env_steps / total, "setup_s": r.setup_seconds}


def format_tables(res: dict[str, Any]) -> str:
    a = res["ablation"]
    lines = [
        f"Ablation: {a['episodes']} episodes ({a['cells']} cells x {a['episodes'] // a['cells']} seeds, "
        f"{a['steps']} steps, 4 robots), records identical: {a['identical_records']}; "
        f"Ray start-up {a['ray_start_s']:.1f} s (not counted); median of {a['repeats']} interleaved runs "
        f"(local {', '.join(f'{x:.1f}' for x in a['local_runs_s'])} s; "
        f"Ray warm {', '.join(f'{x:.1f}' for x in a['ray_warm_runs_s'])} s)",
        "",
        markdown_table(["executor", "seconds", "episodes / min", "vs local"], [
            [name, f"{a[key + '_s']:.1f}", f"{a[key + '_per_min']:.1f}",
             f"{a[key + '_per_min'] / a['local_per_min']:.2f}"]
            for name, key in (("local processes (workers=2)", "local"), ("Ray tasks, cold (2 CPUs)", "ray_cold"),
                              ("Ray tasks, warm (2 CPUs)", "ray_warm"))]),
    ]
    p = res["ppo"]
    sb3 = p[0]
    lines += [
        "",
        f"PPO on the shielded corridor (4 robots): {res['timesteps']} robot-steps, rollouts of "
        f"{FRAGMENT * N_COPIES} env steps, {res['epochs']} epochs, minibatch 256, MLP (64, 64), 1 torch thread",
        "",
        markdown_table(["backend", "env runners", "env steps", "loop s", "env steps / s", "vs SB3", "with setup: s",
                        "env steps / s", "vs SB3"], [
            [str(r["backend"]), str(r["runners"]), str(r["env_steps"]), f"{r['train_s']:.1f}",
             f"{r['env_steps_per_s']:.0f}", f"{r['env_steps_per_s'] / sb3['env_steps_per_s']:.2f}",
             f"{r['total_s']:.1f}", f"{r['env_steps_per_s_with_setup']:.0f}",
             f"{r['env_steps_per_s_with_setup'] / sb3['env_steps_per_s_with_setup']:.2f}"] for r in p]),
    ]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    args = _parse(argv)
    if args.quick:
        args.seeds, args.steps, args.repeats, args.timesteps, args.epochs, args.runners = 2, 40, 1, 4096, 2, [1]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    res = {"quick": args.quick, "cpus": os.cpu_count(), "timesteps": args.timesteps, "epochs": args.epochs,
           "load_before": os.getloadavg()}
    res["ablation"] = bench_ablation(args.seeds, args.steps, args.repeats, args.quick)
    with tempfile.TemporaryDirectory() as tmp:
        ppo = [bench_sb3(args.timesteps, args.epochs, Path(tmp) / "sb3")]
        for n in args.runners:
            ppo.append(bench_rllib(args.timesteps, args.epochs, n, Path(tmp) / f"rllib{n}"))
    res["ppo"] = ppo
    res["load_after"] = os.getloadavg()
    table = format_tables(res)
    print(table)
    print(f"\nload average before / after: {res['load_before'][0]:.2f} / {res['load_after'][0]:.2f} "
          f"on {res['cpus']} CPUs")
    (out / "bench_ray.json").write_text(json.dumps(res, indent=1, default=json_default) + "\n")
    (out / "bench_ray.md").write_text(table + "\n")
    return res


if __name__ == "__main__":  # pragma: no cover
    main(sys.argv[1:])
    sys.exit(0)
