"""Learning check: does PPO with the safe-time shield learn to patrol in a stated budget?

Trains a shared-parameter PPO policy (:func:`safetime_env.training.train`) inside
:class:`~safetime_env.wrappers.SafeTimeShield` on the corridor with 4 robots under moderate
bursty dropout (the env's default channel: Gilbert-Elliott, 20 % of packets lost, mean
burst 5 packets = 1 s), then plays the trained policy (deterministic), the smoothed
random policy (``RandomPolicy(smooth=0.8)``, the baseline) and, for reference, the
thesis's patrol controller on the same held-out seeds, all with the shield, and prints
per policy the mean and std over the seeds of patrol progress (waypoints per
robot-minute), robot-robot and robot-wall collisions and the mean reward per robot-step,
then the PPO / random ratio of patrol progress.

The claim checked: PPO reaches clearly more patrol progress than the random policy,
read as: ratio >= 2 and a one-sided Welch t-test p < 0.01 over the evaluation seeds.

Usage::

    python benchmarks/bench_learning.py [--timesteps 300000] [--seed 0] [--eval-seeds 10]
        [--out out/bench_learning] [--n-envs 4] [--n-steps 256] [--batch-size 256]
        [--lr 3e-4] [--gamma 0.99] [--ent-coef 0.0] [--no-progress-bar]

Writes ``model.zip``, ``config.json``, ``logs/progress.csv`` (training) and
``eval.csv``, ``summary.json`` (evaluation) into ``--out``. ``main(argv)`` returns the
summary dict. This is a benchmark, not a unit test: it takes minutes.

Version history: v0 (initial).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from safetime_env.agents import PatrolController, RandomPolicy
from safetime_env.evaluation import Model, cross_evaluate, summarize, write_records
from safetime_env.report import json_default
from safetime_env.training import train

EVAL_SEED0 = 10_000  # evaluation seeds start here, away from the training seeds (seed + k)


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--timesteps", type=int, default=300_000, help="PPO budget in robot-steps")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-seeds", type=int, default=10, help="evaluation episodes (seeds 10000, 10001, ...)")
    p.add_argument("--out", default="out/bench_learning")
    p.add_argument("--n-envs", type=int, default=4)
    p.add_argument("--n-steps", type=int, default=256)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--ent-coef", type=float, default=0.0)
    p.add_argument("--no-progress-bar", action="store_true")
    return p.parse_args(argv)


def _row(name: str, s: Mapping[str, Any]) -> str:
    def ms(key: str, fmt: str) -> str:
        return f"{s[key]:{fmt}} +- {s[key + '_std']:{fmt}}"

    return (f"{name:<8} {ms('waypoints_per_robot_minute', '6.2f'):>18} {ms('collisions', '5.1f'):>14} "
            f"{ms('wall_collisions', '5.1f'):>14} {ms('mean_reward', '7.3f'):>18}")


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    args = _parse(argv)
    out = Path(args.out)
    ppo_kwargs: dict[str, Any] = {"n_steps": args.n_steps, "batch_size": args.batch_size, "learning_rate": args.lr,
                  "gamma": args.gamma, "ent_coef": args.ent_coef}
    env: dict[str, Any] = {"scenario": "corridor", "n_robots": 4, "channel": "default"}
    print(f"training PPO with the shield: corridor, N=4, GE 20 % loss / bursts of 5, {args.timesteps} timesteps, "
          f"seed {args.seed}, n_envs {args.n_envs}, {ppo_kwargs}", flush=True)
    result = train(total_timesteps=args.timesteps, seed=args.seed, shield=True, out_dir=out, n_envs=args.n_envs,
                   progress_bar=not args.no_progress_bar, ppo_kwargs=ppo_kwargs, **env)
    print(f"trained {result.timesteps} timesteps in {result.seconds:.0f} s "
          f"({result.timesteps / result.seconds:.0f} timesteps/s); {' '.join(result.notes)}", flush=True)

    seeds = list(range(EVAL_SEED0, EVAL_SEED0 + args.eval_seeds))
    start = time.perf_counter()
    policies: dict[str, Model] = {"ppo": result.model_path, "random": RandomPolicy(smooth=0.8),
                                  "patrol": PatrolController()}
    records = cross_evaluate(policies, seeds, modes=(True,), **env)
    print(f"evaluated {len(records)} episodes of {records[0]['steps']} steps in {time.perf_counter() - start:.0f} s")
    write_records(records, out / "eval.csv")
    summary = {row["model"]: row for row in summarize(records, by=("model",))}

    print(f"\nwith shield, {len(seeds)} seeds ({seeds[0]}..{seeds[-1]}), mean +- std over seeds")
    print(f"{'policy':<8} {'waypoints/robot-min':>18} {'collisions':>14} {'wall coll.':>14} {'reward/robot-step':>18}")
    for name in ("ppo", "random", "patrol"):
        print(_row(name, summary[name]))
    wp = {name: np.array([r["waypoints_per_robot_minute"] for r in records if r["model"] == name]) for name in summary}
    ratio = summary["ppo"]["waypoints_per_robot_minute"] / max(summary["random"]["waypoints_per_robot_minute"], 1e-12)
    test = stats.ttest_ind(wp["ppo"], wp["random"], equal_var=False, alternative="greater")
    holds = bool(ratio >= 2.0 and test.pvalue < 0.01)
    vs_patrol = summary["ppo"]["waypoints_per_robot_minute"] / summary["patrol"]["waypoints_per_robot_minute"]
    print(f"\nPPO / random patrol progress: {ratio:.2f}x (Welch one-sided p = {test.pvalue:.2g}); "
          f"PPO / patrol controller: {vs_patrol:.2f}")
    print(f"claim 'PPO with the shield clearly beats random on patrol progress in {result.timesteps} timesteps': "
          f"{'HOLDS' if holds else 'DOES NOT HOLD'}")
    report = {"timesteps": result.timesteps, "train_seconds": result.seconds, "ppo_kwargs": ppo_kwargs,
              "seeds": seeds, "ratio": ratio, "p_value": float(test.pvalue), "claim_holds": holds,
              "summary": summary}
    (out / "summary.json").write_text(json.dumps(report, indent=1, default=json_default) + "\n")
    return report


if __name__ == "__main__":
    main(sys.argv[1:])
