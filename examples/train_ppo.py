"""Train shared-parameter PPO on the patrol corridor, then cross-evaluate with and without the shield.

Usage::

    python examples/train_ppo.py [--timesteps 200000] [--out out/ppo] [--seed 0]
        [--train-shield on|off|both] [--n-robots 4] [--n-envs 4] [--loss 0.2] [--burst 5]
        [--max-cycles N] [--eval-seeds 5] [--eval-max-cycles N] [--no-progress-bar]

For each training variant (``on``: inside :class:`~safetime_env.wrappers.SafeTimeShield`,
whose certified safe times let a robot that lost its link keep going; ``off``: the bare
env, which stops on loss) it writes ``OUT/<variant>/model.zip``, ``config.json`` and
``logs/progress.csv`` (:func:`safetime_env.training.train`); then it plays every trained
model with the shield and without it on the same seeds
(:func:`safetime_env.evaluation.cross_evaluate`), writes ``OUT/cross_eval.csv`` and prints
mean patrol progress, collisions, stops and reward per (trained, evaluated) cell.
The channel is Gilbert-Elliott bursty loss, ``--loss`` of the packets in bursts of mean
``--burst`` packets. ``main(argv)`` returns ``{"models": {...}, "records": path}``.

Version history: v0 (initial).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from safetime_env.evaluation import cross_evaluate, summarize, write_records
from safetime_env.training import train


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--timesteps", type=int, default=200_000, help="PPO timesteps (robot-steps) per model")
    p.add_argument("--out", default="out/ppo", help="output directory")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--train-shield", choices=("on", "off", "both"), default="on")
    p.add_argument("--n-robots", type=int, default=4)
    p.add_argument("--n-envs", type=int, default=4, help="env copies in the vector env")
    p.add_argument("--loss", type=float, default=0.2, help="mean packet loss of the Gilbert-Elliott channel")
    p.add_argument("--burst", type=float, default=5.0, help="mean burst length, packets")
    p.add_argument("--max-cycles", type=int, default=None, help="training episode length (default: scenario's)")
    p.add_argument("--eval-seeds", type=int, default=5, help="evaluation episodes per model and mode")
    p.add_argument("--eval-max-cycles", type=int, default=None, help="evaluation episode length")
    p.add_argument("--no-progress-bar", action="store_true")
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    args = _parse(argv)
    out = Path(args.out)
    channel = {"kind": "gilbert_elliott", "mean_loss": args.loss, "mean_burst": args.burst}
    variants = {"on": [True], "off": [False], "both": [True, False]}[args.train_shield]
    models = {}
    for shield in variants:
        name = "trained_shield" if shield else "trained_bare"
        result = train(total_timesteps=args.timesteps, seed=args.seed, shield=shield, out_dir=out / name,
                       n_robots=args.n_robots, channel=channel, max_cycles=args.max_cycles, n_envs=args.n_envs,
                       progress_bar=not args.no_progress_bar)
        print(f"{name}: {result.timesteps} timesteps in {result.seconds:.1f} s -> {result.model_path}"
              + "".join(f"\n  note: {n}" for n in result.notes))
        models[name] = result.model_path
    seeds = list(range(10_000, 10_000 + args.eval_seeds))
    records = cross_evaluate(models, seeds, n_robots=args.n_robots, channel=channel, max_cycles=args.eval_max_cycles)
    path = write_records(records, out / "cross_eval.csv")
    print(f"\n{'model':<16} {'evaluated':<10} {'waypoints/robot-min':>20} {'collisions':>11} {'wall':>6} "
          f"{'stops/robot-min':>16} {'reward':>8}")
    for s in summarize(records):
        mode = "shield" if s["evaluated_with_shield"] else "bare"
        print(f"{s['model']:<16} {mode:<10} {s['waypoints_per_robot_minute']:>20.2f} {s['collisions']:>11.1f} "
              f"{s['wall_collisions']:>6.1f} {s['stops_per_robot_minute']:>16.2f} {s['mean_reward']:>8.3f}")
    print(f"records: {path}")
    return {"models": models, "records": path}


if __name__ == "__main__":
    main(sys.argv[1:])
