"""The ``safetime`` command (also ``python -m safetime_env``).

================  ==========================================================================
command           what it does
================  ==========================================================================
``demo``          the corridor patrol under bursty dropout with the shield: a GIF with the
                  Figure 14-16 overlays and a summary table against the naive fallbacks
``video``         ``stop``, ``hold`` and ``safe_time`` side by side on the same seed and the
                  same packet losses, with counters under each panel: GIF (and MP4)
``ablate``        the safety-shield ablation grid in parallel: CSV, JSON, plots, a table
                  and the check of the thesis's three claims
``bench``         the safe-time scaling study (Figure 13, up to N = 10,000): table and PNG
``train``         PPO with parameter sharing (SB3 + SuperSuit), with or without the shield
``evaluate``      the cross evaluation of trained models (with / without the shield)
================  ==========================================================================

Version history: v0 (initial).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

__all__ = ["main"]

#: The demo's dropout: bursts of about 10 packets (2 s) losing 30 %, plus host-wide outages.
DEMO_CHANNEL = {"kind": "compose", "models": [
    {"kind": "gilbert_elliott", "mean_loss": 0.3, "mean_burst": 10.0},
    {"kind": "host_outages", "mean_gap": 15.0, "mean_duration": 3.0},
]}


def _fallback(value: str):
    try:
        return float(value)
    except ValueError:
        return value


def _filter(value: str):
    return None if value in ("none", "None", "") else value


def _summary_table(rows: list[tuple[str, object]]) -> str:
    keys = ["collisions", "wall_collisions", "collisions_open_loop", "waypoints_per_robot_minute",
            "stops_per_robot_minute", "open_loop_fraction", "moving_outage_fraction", "loss_rate"]
    head = ["shield", *keys]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, m in rows:
        d = m.to_dict()
        lines.append("| " + " | ".join([name] + [f"{d[k]:.3f}" if isinstance(d[k], float) else str(d[k]) for k in keys]) + " |")
    return "\n".join(lines)


def cmd_demo(args) -> int:
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    from tqdm.auto import tqdm

    from .agents import PatrolController
    from .experiments import make_env, run_episode
    from .render import save_gif, save_png

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fallback = _fallback(args.fallback)
    env = make_env(args.scenario, fallback=fallback, filter=_filter(args.filter), channel=DEMO_CHANNEL,
                   max_cycles=args.steps, render_mode="rgb_array", render_fps=args.fps)
    frames = []
    bar = tqdm(total=args.steps, desc=f"demo ({args.scenario}, {fallback})", unit="step", disable=args.quiet)

    def grab(e):
        frames.append(e.render())
        bar.update(1)

    t0 = time.perf_counter()
    metrics = run_episode(env, PatrolController(), seed=args.seed, on_step=grab)
    bar.close()
    env.close()
    gif = save_gif(frames, out / "demo.gif", fps=args.fps)
    # A still of the busiest moment: the frame with the most robots without a link.
    png = save_png(frames[len(frames) // 2], out / "demo_frame.png")
    rows = [(str(fallback), metrics)]
    for other in args.compare:
        other_fb = _fallback(other)
        if str(other_fb) == str(fallback):
            continue
        e = make_env(args.scenario, fallback=other_fb, filter=_filter(args.filter), channel=DEMO_CHANNEL,
                     max_cycles=args.steps)
        rows.append((str(other_fb), run_episode(e, PatrolController(), seed=args.seed)))
    table = _summary_table(rows)
    (out / "demo_summary.md").write_text(table + "\n")
    print(f"\nwrote {gif} ({len(frames)} frames) and {png} in {time.perf_counter() - t0:.1f} s")
    print(f"scenario {args.scenario}, patrol controller, {args.steps} steps of {env.unwrapped.scenario.dt} s, "
          f"seed {args.seed}, dropout: 30 % loss in bursts of ~10 packets + host-wide outages\n")
    print(table)
    return 0


def cmd_video(args) -> int:
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    from .video import compare_video

    result = compare_video(Path(args.out) / "compare.gif", args.scenario, [_fallback(f) for f in args.fallbacks],
                           mp4=not args.no_mp4, progress=not args.quiet, seed=args.seed, steps=args.steps,
                           channel=DEMO_CHANNEL, filter=_filter(args.filter), fps=args.fps,
                           note="30 % loss in bursts + host-wide outages")
    print(f"\nwrote {result.gif}" + (f" and {result.mp4}" if result.mp4 else "") + f" ({result.frames} frames, "
          f"{result.playback_speed:g}x real time) in {result.seconds:.1f} s")
    if result.mp4_skipped:
        print(f"no MP4: {result.mp4_skipped}")
    print(f"scenario {args.scenario}, patrol controller, {args.steps} steps, seed {args.seed}, the same losses "
          f"in every panel\n")
    print("| fallback | contacts | waypoints | stop-and-go |\n|---|---|---|---|")
    for name, c in zip(result.fallbacks, result.counts):
        print(f"| {name} | {c.contacts} | {c.waypoints} | {c.stops} |")
    return 0


def cmd_ablate(args) -> int:
    from .ablation import check_claims, figure_tasks, format_table, make_tasks, run_ablation, summarize, write_outputs

    grid = {
        "fallback": [_fallback(f) for f in args.fallbacks],
        "filter": [_filter(f) for f in args.filters],
        "dropout": list(args.dropouts) if args.dropouts else None,
        "policy": list(args.policies),
    }
    grid = {k: v for k, v in grid.items() if v is not None}
    if args.quick:
        grid.setdefault("dropout", ["ge_loss0.3_burst1", "ge_loss0.3_burst25"])
    tasks = make_tasks(grid, seeds=args.seeds, scenario=args.scenario, n_robots=args.n_robots,
                       max_cycles=args.steps, model_path=args.model)
    # the figures' loss sweep: extra episodes for the plots only (the table keeps its cells)
    sweep = [] if args.no_plots else figure_tasks(tasks)
    print(f"{len(tasks)} episodes ({len(tasks) // args.seeds} cells x {args.seeds} seeds)"
          + (f" + {len(sweep)} for the figures' loss sweep" if sweep else "") + ", "
          f"{args.steps} steps each, on {'Ray at ' + args.ray if args.ray else f'{args.workers or os.cpu_count()} local processes'}")
    t0 = time.perf_counter()
    everything = run_ablation(tasks + sweep, workers=args.workers, progress=not args.quiet, ray_address=args.ray)
    records, sweep_records = everything[:len(tasks)], everything[len(tasks):]
    seconds = time.perf_counter() - t0
    paths = write_outputs(records, args.out, plots=not args.no_plots, sweep_records=sweep_records)
    rows = summarize(records)
    print(format_table(rows))
    print()
    failed = 0
    for c in check_claims(rows):
        print(f"[{'holds' if c['holds'] else 'FAILS'}] {c['claim']}: {c['detail']}")
        failed += not c["holds"]
    print(f"\n{len(everything)} episodes in {seconds:.1f} s; wrote " + ", ".join(str(p) for p in paths.values()))
    return 0


def cmd_bench(args) -> int:
    from .scaling import format_scaling_table, plot_scaling, run_scaling

    rows = run_scaling(quick=args.quick, max_n=args.max_n)
    print(format_scaling_table(rows))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = plot_scaling(rows, out / "scaling.png")
    (out / "scaling.json").write_text(json.dumps(rows, indent=1))
    print(f"\nwrote {path} and {out / 'scaling.json'}")
    return 0


def cmd_train(args) -> int:
    if args.backend == "rllib":
        from .distributed import rllib_train

        result = rllib_train(total_timesteps=args.timesteps, seed=args.seed, shield=not args.no_shield,
                             out_dir=args.out, scenario=args.scenario, n_robots=args.n_robots,
                             address=args.address, num_env_runners=args.num_env_runners,
                             progress=not args.quiet)
    else:
        from .training import train

        result = train(total_timesteps=args.timesteps, seed=args.seed, shield=not args.no_shield, out_dir=args.out,
                       scenario=args.scenario, n_robots=args.n_robots, n_envs=args.n_envs,
                       progress_bar=not args.quiet)
    print(f"saved {result.model_path} (logs in {result.log_dir}) after {result.seconds:.1f} s")
    return 0


def cmd_evaluate(args) -> int:
    from .training import cross_evaluate, summarize, write_records

    models = {}
    for m in args.models:
        path = Path(m)
        if not path.exists():
            raise SystemExit(f"safetime evaluate: no model at {m}")
        name = path.stem if path.is_file() else path.name
        if path.is_dir() and not (path / "model.zip").exists():
            from .distributed import load_policy  # an RLlib checkpoint directory

            models[name] = load_policy(str(path))
        else:
            models[name] = str(path)
    records = cross_evaluate(models, seeds=list(range(args.seeds)), scenario=args.scenario, n_robots=args.n_robots,
                             max_cycles=args.steps)
    out = Path(args.out)
    paths = [write_records(records, out / "evaluation.csv"), write_records(records, out / "evaluation.json")]
    keys = ["collisions", "wall_collisions", "collisions_open_loop", "waypoints_per_robot_minute",
            "stops_per_robot_minute", "mean_reward"]
    print("| model | trained with shield | evaluated with shield | episodes | " + " | ".join(keys) + " |")
    print("|" + "---|" * (4 + len(keys)))
    trained = {r["model"]: r.get("trained_with_shield") for r in records}
    for row in summarize(records):
        vals = [str(row["model"]), str(trained[row["model"]]), str(row["evaluated_with_shield"]), str(row["episodes"])]
        vals += [f"{row[k]:.3f}" for k in keys]
        print("| " + " | ".join(vals) + " |")
    print("\nwrote " + ", ".join(str(p) for p in paths))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="safetime", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("demo", help="corridor patrol under dropout with the shield: GIF + summary")
    d.add_argument("--scenario", default="corridor", choices=["corridor", "testbed", "arena"])
    d.add_argument("--out", default="out/demo")
    d.add_argument("--steps", type=int, default=300, help="host periods (0.2 s each)")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--fallback", default="safe_time")
    d.add_argument("--filter", default="none")
    d.add_argument("--fps", type=int, default=10)
    d.add_argument("--compare", nargs="*", default=["stop", "hold"], help="fallbacks for the summary table")
    d.add_argument("--quiet", action="store_true")
    d.set_defaults(func=cmd_demo)

    v = sub.add_parser("video", help="stop, hold and safe_time side by side, same seed and losses: GIF + MP4")
    v.add_argument("--scenario", default="corridor", choices=["corridor", "testbed", "arena"])
    v.add_argument("--fallbacks", nargs="+", default=["stop", "hold", "safe_time"])
    v.add_argument("--filter", default="none")
    v.add_argument("--out", default="out/video", help="writes compare.gif (and compare.mp4) here")
    v.add_argument("--steps", type=int, default=300, help="host periods (0.2 s each)")
    v.add_argument("--seed", type=int, default=0)
    v.add_argument("--fps", type=int, default=10)
    v.add_argument("--no-mp4", action="store_true", help="the GIF only")
    v.add_argument("--quiet", action="store_true")
    v.set_defaults(func=cmd_video)

    a = sub.add_parser("ablate", help="the safety-shield ablation grid")
    a.add_argument("--fallbacks", nargs="+", default=["stop", "hold", "0.5", "thesis", "safe_time"])
    a.add_argument("--filters", nargs="+", default=["none", "cbf"])
    a.add_argument("--dropouts", nargs="+", default=None, help="names from safetime_env.ablation.DROPOUTS")
    a.add_argument("--policies", nargs="+", default=["patrol", "random"])
    a.add_argument("--model", default=None, help="a trained SB3 model.zip to add as a policy")
    a.add_argument("--seeds", type=int, default=5)
    a.add_argument("--steps", type=int, default=150)
    a.add_argument("--scenario", default="corridor")
    a.add_argument("--n-robots", type=int, default=None)
    a.add_argument("--workers", type=int, default=None)
    a.add_argument("--ray", nargs="?", const="auto", default=None, metavar="ADDRESS",
                   help="run the episodes as Ray tasks (needs the ray extra): auto, ray://host:port or local")
    a.add_argument("--out", default="out/ablation")
    a.add_argument("--quick", action="store_true", help="only the short and long outage settings")
    a.add_argument("--no-plots", action="store_true")
    a.add_argument("--quiet", action="store_true")
    a.set_defaults(func=cmd_ablate)

    b = sub.add_parser("bench", help="safe-time scaling study (Figure 13 and up to N = 10,000)")
    b.add_argument("--out", default="out/bench")
    b.add_argument("--max-n", type=int, default=10_000)
    b.add_argument("--quick", action="store_true")
    b.set_defaults(func=cmd_bench)

    t = sub.add_parser("train", help="PPO with parameter sharing")
    t.add_argument("--backend", choices=["sb3", "rllib"], default="sb3")
    t.add_argument("--timesteps", type=int, default=200_000)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--no-shield", action="store_true", help="train on the bare env (stop on loss)")
    t.add_argument("--scenario", default="corridor")
    t.add_argument("--n-robots", type=int, default=4)
    t.add_argument("--n-envs", type=int, default=4)
    t.add_argument("--address", default=None, help="rllib: a Ray cluster address (auto, ray://...)")
    t.add_argument("--num-env-runners", type=int, default=1)
    t.add_argument("--out", default="out/train")
    t.add_argument("--quiet", action="store_true")
    t.set_defaults(func=cmd_train)

    e = sub.add_parser("evaluate", help="cross evaluation with / without the shield")
    e.add_argument("models", nargs="+", help="model.zip files (or RLlib checkpoints)")
    e.add_argument("--seeds", type=int, default=5)
    e.add_argument("--steps", type=int, default=300)
    e.add_argument("--scenario", default="corridor")
    e.add_argument("--n-robots", type=int, default=4)
    e.add_argument("--out", default="out/evaluate")
    e.set_defaults(func=cmd_evaluate)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
