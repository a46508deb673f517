"""The ``safetime`` command (also ``python -m safetime_env``).

================  ==========================================================================
command           what it does
================  ==========================================================================
``demo``          the corridor patrol under bursty dropout with the shield: a GIF with the
                  Figure 14-16 overlays and a summary table against the naive fallbacks
``video``         ``stop``, ``hold`` and ``safe_time`` side by side on the same seed and the
                  same packet losses, with counters under each panel: GIF (and MP4)
``ablate``        the safety-shield ablation grid in parallel: CSV, JSON, plots, a table
                  and the check of the thesis's claims (``--check``: exit 1 if one fails)
``bench``         the safe-time scaling study (Figure 13, up to N = 10,000): table and PNG
``train``         PPO with parameter sharing (SB3 + SuperSuit), with or without the shield
``evaluate``      the cross evaluation of trained models (with / without the shield)
================  ==========================================================================

Every command checks all of its arguments before any work (building the envs and loading
the models it will use): a bad value is a usage error, exit code 2, with argparse's
message naming the option and no traceback. Results are written only after the work has
succeeded, each file whole to a temporary file in its directory and then renamed over the
old one (:mod:`safetime_env.outputs`): a failed or refused run leaves earlier results as
they were. ``evaluate`` keys the models by unique labels (``--label``, else the file stem,
or the folders where stems collide: ``a/model.zip b/model.zip`` are ``a`` and ``b``).
``demo``, ``ablate``, ``evaluate`` and ``bench`` show progress on stderr (tqdm, if
installed; ``--quiet`` hides it).

The CLI is the top of the face layer: it imports every face module it runs (the heavy
ones, which need an extra or import torch or Ray, only inside the command that uses them,
so that ``safetime --help`` and the commands without that extra work) and nothing imports
it. The face modules import one way (each only from those above it in this list)::

    outputs, progress, report            (leaves: no other module of the package)
    experiments                          (envs, policies, episodes)
    grid                                 (the ablation's tasks)
    evaluation, figures, distributed, scaling, video
    ablation                             (grid, distributed, figures)
    training                             (evaluation)
    rllib                                (distributed: imports Ray at the top)
    cli

Version history: v0 (initial); v1: argument checks before any work, staged outputs,
unique model labels, ``ablate --check``, progress, documented options; v2: one table writer
(:func:`safetime_env.report.markdown_table`), RLlib from :mod:`safetime_env.rllib`.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import sys
import time
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from .ablation import (
    ALL_DROPOUTS,
    DELAY_DROPOUTS,
    DROPOUTS,
    check_claims,
    check_tasks,
    default_grid,
    figure_tasks,
    format_table,
    make_tasks,
    run_ablation,
    write_outputs,
)
from .ablation import summarize as summarize_cells
from .agents import PatrolController
from .agents.loading import load_policy, trained_with_shield
from .evaluation import cross_evaluate, write_records
from .evaluation import summarize as summarize_records
from .experiments import POLICIES, SHIELD_SETTINGS, EpisodeMetrics, make_env, make_policy, run_episode
from .outputs import StagedFiles, check_output_dir
from .progress import progress_bar
from .report import markdown_table
from .scaling import format_scaling_table, plot_scaling, run_scaling
from .scenarios import list_scenarios

__all__ = ["main", "build_parser", "model_labels"]

#: The demo's dropout: bursts of about 10 packets (2 s) losing 30 %, plus host-wide outages.
DEMO_CHANNEL = {"kind": "compose", "models": [
    {"kind": "gilbert_elliott", "mean_loss": 0.3, "mean_burst": 10.0},
    {"kind": "host_outages", "mean_gap": 15.0, "mean_duration": 3.0},
]}
#: The shield's named settings: the fallbacks and safe_time+plan (a number of seconds is a
#: fixed timeout).
FALLBACK_NAMES = SHIELD_SETTINGS
FILTER_NAMES = ("none", "cbf")
POLICY_NAMES = POLICIES


# ------------------------------------------------------------------ argument types
def _integer(low: int) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer >= {low}, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be an integer >= {low}, got {text!r}")
        return value

    return parse


def _fallback(text: str) -> str | float:
    """A named fallback or a timeout in seconds (a finite number >= 0)."""
    if text in FALLBACK_NAMES:
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"unknown fallback {text!r}; known: {', '.join(FALLBACK_NAMES)} or a timeout in seconds") from None
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"a timeout must be a finite number of seconds >= 0, got {text!r}")
    return value


def _filter(name: str) -> str | None:
    return None if name == "none" else name


def _option(parser: Any, *flags: str, help: str,
            **kwargs: Any) -> None:
    """``add_argument`` with the default spelled out in the help (unless the help already
    says it): every option of ``--help`` shows what it does and its default."""
    if "default" not in help:
        default = kwargs.get("default")
        if kwargs.get("action") == "store_true":
            shown = "off"
        elif isinstance(default, (list, tuple)):
            shown = " ".join(map(str, default))
        else:
            shown = str(default)
        help = f"{help} (default: {shown})"
    parser.add_argument(*flags, help=help, **kwargs)


# ------------------------------------------------------------------ checks before any work
def _needs(parser: argparse.ArgumentParser, what: str, extra: str, *modules: str) -> None:
    missing = [m for m in modules if importlib.util.find_spec(m) is None]
    if missing:
        parser.error(f"{what} needs {', '.join(missing)}, which is not installed "
                     f"(pip install 'safetime_env[{extra}]')")


def _out_dir(parser: argparse.ArgumentParser, value: str) -> Path:
    try:
        return check_output_dir(value, "--out")
    except ValueError as err:
        parser.error(str(err))


def _probe_env(parser: argparse.ArgumentParser, option: str, **kwargs: Any) -> None:
    """Build (and close) the env a command will use: its own checks name what is wrong."""
    try:
        make_env(**kwargs).close()
    except ValueError as err:
        parser.error(f"{option}: {err}")


def model_labels(paths: Sequence[str | os.PathLike]) -> list[str]:
    """Unique labels for model paths: the file stem (a directory's name), or where those
    collide the shortest tail of the folders that tells them apart (``a/model.zip`` and
    ``b/model.zip`` are ``a`` and ``b``), else the full path. The same file twice is a
    ValueError."""
    resolved = [Path(p).resolve() for p in paths]
    twice = sorted(str(p) for p, k in Counter(resolved).items() if k > 1)
    if twice:
        raise ValueError(f"models given more than once: {twice}")

    def label(p: Path, depth: int) -> str:
        if depth == 0:
            return p.stem if p.is_file() else p.name
        folders = [a.name for a in p.parents if a.name][:depth]
        if len(folders) < depth:  # no more folders: the full path is unique
            return str(p)
        return "/".join(reversed(folders))

    depth = [0] * len(resolved)
    labels = [label(p, 0) for p in resolved]
    while True:
        counts = Counter(labels)
        colliding = [k for k, name in enumerate(labels) if counts[name] > 1]
        if not colliding:
            return labels
        for k in colliding:
            depth[k] += 1
            labels[k] = label(resolved[k], depth[k])


# ------------------------------------------------------------------ commands
def _summary_table(rows: list[tuple[str, EpisodeMetrics]]) -> str:
    keys = ["collisions", "wall_collisions", "collisions_open_loop", "waypoints_per_robot_minute",
            "stops_per_robot_minute", "open_loop_fraction", "moving_outage_fraction", "loss_rate"]
    cells = []
    for name, m in rows:
        d = m.to_dict()
        cells.append([name] + [f"{d[k]:.3f}" if isinstance(d[k], float) else str(d[k]) for k in keys])
    return markdown_table(["shield", *keys], cells)


def cmd_demo(args: argparse.Namespace) -> int:
    parser = args.parser
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    _needs(parser, "demo", "render", "pygame", "imageio")
    out = _out_dir(parser, args.out)
    others = [fb for fb in dict.fromkeys(args.compare) if str(fb) != str(args.fallback)]
    env_kwargs = dict(scenario=args.scenario, filter=_filter(args.filter), channel=DEMO_CHANNEL, max_cycles=args.steps)
    for fb in [args.fallback, *others]:
        _probe_env(parser, "--fallback" if fb is args.fallback else "--compare", fallback=fb, **env_kwargs)

    from .render import save_gif, save_png  # pygame and imageio: the render extra

    env = make_env(fallback=args.fallback, render_mode="rgb_array", render_fps=args.fps, **env_kwargs)
    frames: list[Any] = []
    t0 = time.perf_counter()
    with progress_bar(args.steps * (1 + len(others)), f"demo ({args.scenario}, {args.fallback})", "step",
                      not args.quiet) as bar:
        def grab(e: Any) -> None:
            frames.append(e.render())
            bar.update(1)

        metrics = run_episode(env, PatrolController(), seed=args.seed, on_step=grab)
        env.close()
        rows = [(str(args.fallback), metrics)]
        for fb in others:
            e = make_env(fallback=fb, **env_kwargs)
            rows.append((str(fb), run_episode(e, PatrolController(), seed=args.seed, on_step=lambda _: bar.update(1))))
            e.close()
    table = _summary_table(rows)
    with StagedFiles(out) as files:
        save_gif(frames, files.path("demo.gif"), fps=args.fps)
        # A still from the middle of the run.
        save_png(frames[len(frames) // 2], files.path("demo_frame.png"))
        files.path("demo_summary.md").write_text(table + "\n")
    print(f"\nwrote {out / 'demo.gif'} ({len(frames)} frames) and {out / 'demo_frame.png'} "
          f"in {time.perf_counter() - t0:.1f} s")
    print(f"scenario {args.scenario}, patrol controller, {args.steps} steps of {env.unwrapped.scenario.dt} s, "
          f"seed {args.seed}, dropout: 30 % loss in bursts of ~10 packets + host-wide outages\n")
    print(table)
    return 0


def cmd_video(args: argparse.Namespace) -> int:
    parser = args.parser
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    _needs(parser, "video", "render", "pygame", "imageio")
    out = _out_dir(parser, args.out)
    fallbacks = list(dict.fromkeys(args.fallbacks))
    for fb in fallbacks:
        _probe_env(parser, "--fallbacks", scenario=args.scenario, fallback=fb, filter=_filter(args.filter),
                   channel=DEMO_CHANNEL, max_cycles=args.steps)
    from .video import compare_video  # pygame and imageio: the render extra

    result = compare_video(out / "compare.gif", args.scenario, fallbacks, mp4=not args.no_mp4,
                           progress=not args.quiet, seed=args.seed, steps=args.steps, channel=DEMO_CHANNEL,
                           filter=_filter(args.filter), fps=args.fps,
                           note="30 % loss in bursts + host-wide outages")
    print(f"\nwrote {result.gif}" + (f" and {result.mp4}" if result.mp4 else "") + f" ({result.frames} frames, "
          f"{result.playback_speed:g}x real time) in {result.seconds:.1f} s")
    if result.mp4_skipped:
        print(f"no MP4: {result.mp4_skipped}")
    print(f"scenario {args.scenario}, patrol controller, {args.steps} steps, seed {args.seed}, the same losses "
          f"in every panel\n")
    print(markdown_table(["fallback", "contacts", "waypoints", "stop-and-go"],
                         [[name, str(c.contacts), str(c.waypoints), str(c.stops)]
                          for name, c in zip(result.fallbacks, result.counts)]))
    return 0


def cmd_ablate(args: argparse.Namespace) -> int:
    parser = args.parser
    out = _out_dir(parser, args.out)
    if args.ray is not None and args.workers is not None:
        parser.error("--workers sets local processes; with --ray the cluster decides (drop one of them)")
    if args.ray is not None:
        _needs(parser, "--ray", "ray", "ray")
    if not args.no_plots:
        _needs(parser, "the plots (or pass --no-plots)", "render", "matplotlib")
    grid = {"fallback": list(dict.fromkeys(args.fallbacks)),
            "filter": [_filter(f) for f in dict.fromkeys(args.filters)],
            "policy": list(dict.fromkeys(args.policies))}
    if args.dropouts:
        grid["dropout"] = list(dict.fromkeys(args.dropouts))
    elif args.quick:
        grid["dropout"] = ["ge_loss0.3_burst1", "ge_loss0.3_burst25"]
    _probe_env(parser, "--scenario/--n-robots/--steps", scenario=args.scenario, n_robots=args.n_robots,
               max_cycles=args.steps, fallback=None)
    if args.model is not None:
        try:
            make_policy("model", model_path=args.model)
        except Exception as err:  # noqa: BLE001 - any failure to load is this argument's fault
            parser.error(f"--model: cannot load {args.model!r}: {type(err).__name__}: {err}")
    try:
        tasks = make_tasks(grid, seeds=args.seeds, scenario=args.scenario, n_robots=args.n_robots,
                           max_cycles=args.steps, model_path=args.model)
        check_tasks(tasks)  # every env of the grid once: any other bad combination fails here
    except ValueError as err:
        parser.error(str(err))

    # the figures' loss sweep: extra episodes for the plots only (the table keeps its cells)
    sweep = [] if args.no_plots else figure_tasks(tasks)
    workers = args.workers or os.cpu_count() or 1
    print(f"{len(tasks)} episodes ({len(tasks) // args.seeds} cells x {args.seeds} seeds)"
          + (f" + {len(sweep)} for the figures' loss sweep" if sweep else "") + ", "
          f"{args.steps} steps each, on {'Ray at ' + args.ray if args.ray else f'{workers} local processes'}")
    t0 = time.perf_counter()
    everything = run_ablation(tasks + sweep, workers=workers, progress=not args.quiet, ray_address=args.ray,
                              check=False)
    records, sweep_records = everything[:len(tasks)], everything[len(tasks):]
    seconds = time.perf_counter() - t0
    paths = write_outputs(records, out, plots=not args.no_plots, sweep_records=sweep_records)
    rows = summarize_cells(records)
    print(format_table(rows))
    print()
    claims = check_claims(rows)
    for c in claims:
        print(f"[{'holds' if c['holds'] else 'FAILS'}] {c['claim']}: {c['detail']}")
    print(f"\n{len(everything)} episodes in {seconds:.1f} s; wrote " + ", ".join(str(p) for p in paths.values()))
    failed = [c for c in claims if not c["holds"]]
    if args.check and (failed or not claims):
        print(f"safetime ablate --check: {len(failed)} of {len(claims)} claims fail" if claims else
              "safetime ablate --check: no claim applies to this grid (it needs e.g. the safe_time fallback)",
              file=sys.stderr)
        return 1
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    parser = args.parser
    out = _out_dir(parser, args.out)
    _needs(parser, "bench", "render", "matplotlib")
    rows = run_scaling(quick=args.quick, max_n=args.max_n, progress=not args.quiet)
    print(format_scaling_table(rows))
    with StagedFiles(out) as files:
        plot_scaling(rows, files.path("scaling.png"))
        files.path("scaling.json").write_text(json.dumps(rows, indent=1))
    print(f"\nwrote {out / 'scaling.png'} and {out / 'scaling.json'}")
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    parser = args.parser
    _out_dir(parser, args.out)
    shield = not args.no_shield
    if args.backend == "rllib":
        _needs(parser, "--backend rllib", "ray", "ray")
    elif args.address is not None:
        parser.error(f"--address is for --backend rllib (a Ray cluster); the {args.backend} backend runs here")
    _needs(parser, "train", "train", "stable_baselines3", "supersuit", "torch")
    _probe_env(parser, "--scenario/--n-robots", scenario=args.scenario, n_robots=args.n_robots,
               fallback="safe_time" if shield else None)
    if args.backend == "rllib":
        from .rllib import rllib_train  # imports Ray

        ran = rllib_train(total_timesteps=args.timesteps, seed=args.seed, shield=shield,
                          out_dir=args.out, scenario=args.scenario, n_robots=args.n_robots,
                          address=args.address, num_env_runners=args.num_env_runners,
                          progress=not args.quiet)
        model_path, log_dir, seconds = ran.model_path, ran.log_dir, ran.seconds
    else:
        from .training import TrainConfig, train  # imports torch, SB3, SuperSuit

        try:
            TrainConfig(total_timesteps=args.timesteps, seed=args.seed, shield=shield, scenario=args.scenario,
                        n_robots=args.n_robots, n_envs=args.n_envs, backend=args.backend)
        except ValueError as err:
            parser.error(str(err))
        result = train(total_timesteps=args.timesteps, seed=args.seed, shield=shield, out_dir=args.out,
                       scenario=args.scenario, n_robots=args.n_robots, n_envs=args.n_envs,
                       progress_bar=not args.quiet, backend=args.backend)
        model_path, log_dir, seconds = result.model_path, result.log_dir, result.seconds
    print(f"saved {model_path} (logs in {log_dir}) after {seconds:.1f} s")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    parser = args.parser
    out = _out_dir(parser, args.out)
    for m in args.models:
        if not Path(m).exists():
            parser.error(f"models: no model at {m!r}")
    if args.label is not None:
        if len(args.label) != len(args.models):
            parser.error(f"--label: {len(args.label)} labels for {len(args.models)} models (one --label per model)")
        repeated = sorted(name for name, k in Counter(args.label).items() if k > 1)
        if repeated or any(not name for name in args.label):
            parser.error(f"--label: labels must be unique and not empty, got {args.label}")
        labels = list(args.label)
    else:
        try:
            labels = model_labels(args.models)
        except ValueError as err:
            parser.error(f"models: {err}")
    _probe_env(parser, "--scenario/--n-robots/--steps", scenario=args.scenario, n_robots=args.n_robots,
               max_cycles=args.steps, fallback="safe_time")
    _needs(parser, "evaluate", "train", "stable_baselines3", "torch")

    models: dict[str, Any] = {}
    trained: dict[str, bool | None] = {}
    for label, m in zip(labels, args.models):
        try:  # every model loads before the first episode
            models[label] = load_policy(m)
        except Exception as err:  # noqa: BLE001 - any failure to load is this argument's fault
            parser.error(f"models: cannot load {m!r}: {type(err).__name__}: {err}")
        trained[label] = trained_with_shield(m)
    for label, m in zip(labels, args.models):
        print(f"model {label!r}: {m}")
    records = cross_evaluate(models, seeds=list(range(args.seeds)), scenario=args.scenario, n_robots=args.n_robots,
                             max_cycles=args.steps, progress=not args.quiet, trained=trained)
    with StagedFiles(out) as files:
        write_records(records, files.path("evaluation.csv"))
        write_records(records, files.path("evaluation.json"))
    keys = ["collisions", "wall_collisions", "collisions_open_loop", "waypoints_per_robot_minute",
            "stops_per_robot_minute", "mean_reward"]
    table = [[str(row["model"]), str(trained[row["model"]]), str(row["evaluated_with_shield"]), str(row["episodes"]),
              *(f"{row[k]:.3f}" for k in keys)] for row in summarize_records(records)]
    print(markdown_table(["model", "trained with shield", "evaluated with shield", "episodes", *keys], table))
    print(f"\nwrote {out / 'evaluation.csv'}, {out / 'evaluation.json'}")
    return 0


DESCRIPTION = """\
The safety-shield testbed from the command line; `safetime COMMAND --help` describes
each command and every option (with its default and choices).

  demo      the corridor patrol under bursty dropout with the shield: a GIF and a
            summary table against the naive fallbacks
  ablate    the safety-shield ablation grid in parallel: CSV, JSON, plots, a table
            and the thesis's claims (--check: exit code 1 when one fails)
  bench     the safe-time scaling study (Figure 13, up to N = 10,000)
  train     PPO with parameter sharing (SB3 or RLlib), with or without the shield
  evaluate  the cross evaluation of trained models, with and without the shield

Arguments are checked before any work (usage errors exit with 2); results replace
earlier files only once complete. After `make`, run it as .venv/bin/safetime (or
`source .venv/bin/activate` first)."""


# ------------------------------------------------------------------ the parser
def build_parser() -> argparse.ArgumentParser:
    scenarios = list(list_scenarios())
    p = argparse.ArgumentParser(prog="safetime", formatter_class=argparse.RawDescriptionHelpFormatter,
                                description=DESCRIPTION)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def command(name: str, func: Callable, help: str, description: str) -> argparse.ArgumentParser:
        c = sub.add_parser(name, help=help, description=description)
        c.set_defaults(func=func, parser=c)
        return c

    d = command("demo", cmd_demo, "corridor patrol under dropout with the shield: GIF + summary",
                "The patrol controller under bursty dropout (30 % loss in bursts of about 10 packets plus "
                "host-wide outages) with the shield: demo.gif (the thesis's Figures 14-16), demo_frame.png and "
                "demo_summary.md (the run against the --compare fallbacks) in --out.")
    _option(d, "--scenario", default="corridor", choices=scenarios, help="the preset testbed")
    _option(d, "--out", default="out/demo", help="directory for demo.gif, demo_frame.png, demo_summary.md")
    _option(d, "--steps", type=_integer(1), default=300, help="host periods (0.2 s each)")
    _option(d, "--seed", type=_integer(0), default=0, help="seed of the episode (channel, scene)")
    _option(d, "--fallback", type=_fallback, default="safe_time", metavar="FALLBACK",
                   help=f"the shield's fallback: {', '.join(FALLBACK_NAMES)} or a timeout in seconds")
    _option(d, "--filter", default="none", choices=FILTER_NAMES, help="barrier filter on the commands")
    _option(d, "--fps", type=_integer(1), default=10, help="frames per second of the GIF")
    _option(d, "--compare", nargs="*", type=_fallback, default=["stop", "hold"], metavar="FALLBACK",
                   help="fallbacks run with the same seed for the summary table (same values as --fallback)")
    _option(d, "--quiet", action="store_true", help="no progress bar")

    v = command("video", cmd_video, "stop, hold and safe_time side by side, same seed and losses: GIF + MP4",
                "The patrol controller under the demo's dropout with each --fallbacks fallback, side by side "
                "on the same seed and the same packet losses, counters of contacts, waypoints and stop-and-go "
                "under each panel: compare.gif (and compare.mp4 through imageio-ffmpeg) in --out.")
    _option(v, "--scenario", default="corridor", choices=scenarios, help="the preset testbed")
    _option(v, "--fallbacks", nargs="+", type=_fallback, default=["stop", "hold", "safe_time"], metavar="FALLBACK",
            help=f"one panel each: {', '.join(FALLBACK_NAMES)} or a timeout in seconds")
    _option(v, "--filter", default="none", choices=FILTER_NAMES, help="barrier filter on the commands")
    _option(v, "--out", default="out/video", help="directory for compare.gif (and compare.mp4)")
    _option(v, "--steps", type=_integer(1), default=300, help="host periods (0.2 s each)")
    _option(v, "--seed", type=_integer(0), default=0, help="seed of the episode (channel, scene)")
    _option(v, "--fps", type=_integer(1), default=10, help="frames per second of the GIF and MP4")
    _option(v, "--no-mp4", action="store_true", help="the GIF only")
    _option(v, "--quiet", action="store_true", help="no progress bar")

    a = command("ablate", cmd_ablate, "the safety-shield ablation grid",
                "Every (fallback x filter x dropout x policy x seed) episode, in parallel: ablation.csv, "
                "ablation.json, ablation_<policy>.png in --out, a table and the thesis's claims. With --check "
                "the exit code is 1 when a claim fails (or none applies), for scripts.")
    _option(a, "--fallbacks", nargs="+", type=_fallback, default=default_grid()["fallback"],
            metavar="FALLBACK", help=f"fallbacks of the grid: {', '.join(FALLBACK_NAMES)} or timeouts in seconds")
    _option(a, "--filters", nargs="+", default=["none", "cbf"], choices=FILTER_NAMES, help="barrier filters")
    drop = a.add_mutually_exclusive_group()
    _option(drop, "--dropouts", nargs="+", default=None, choices=sorted(ALL_DROPOUTS), metavar="DROPOUT",
                      help=f"channel settings, of {', '.join(sorted(DROPOUTS))} (default: all six) and, "
                           f"with delay, {', '.join(sorted(DELAY_DROPOUTS))}")
    _option(drop, "--quick", action="store_true",
                      help="only the short and long outage dropouts (ge_loss0.3_burst1, ge_loss0.3_burst25)")
    _option(a, "--policies", nargs="+", default=list(POLICY_NAMES), choices=POLICY_NAMES,
                   help="policies (--model adds 'model')")
    _option(a, "--model", default=None, help="a trained SB3 model.zip or RLlib checkpoint to add as the "
                   "policy 'model' (default: none)")
    _option(a, "--seeds", type=_integer(1), default=5, help="seeds 0 .. SEEDS-1 per cell")
    _option(a, "--steps", type=_integer(1), default=150, help="host periods per episode (0.2 s each)")
    _option(a, "--scenario", default="corridor", choices=scenarios, help="the preset testbed")
    _option(a, "--n-robots", type=_integer(1), default=None,
                   help="team size (default: the scenario's)")
    _option(a, "--workers", type=_integer(1), default=None,
                   help="local worker processes (default: the number of cores)")
    _option(a, "--ray", nargs="?", const="auto", default=None, metavar="ADDRESS",
                   help="run the episodes as Ray tasks (needs the ray extra): auto, ray://host:port or local "
                        "(default: local processes; bare --ray means auto)")
    _option(a, "--out", default="out/ablation", help="directory for the CSV, JSON and plots")
    _option(a, "--no-plots", action="store_true", help="skip the PNG plots")
    _option(a, "--check", action="store_true", help="exit with 1 when a claim fails (or none applies)")
    _option(a, "--quiet", action="store_true", help="no progress bar")

    b = command("bench", cmd_bench, "safe-time scaling study (Figure 13 and up to N = 10,000)",
                "Median time of one safe-time call of the certified kernel (compiled and NumPy) and of the "
                "thesis's method, Figure 13's sweep and fixed density up to --max-n robots: a table, "
                "scaling.png and scaling.json in --out.")
    _option(b, "--out", default="out/bench", help="directory for scaling.png and scaling.json")
    _option(b, "--max-n", type=_integer(1), default=10_000, help="largest team timed")
    _option(b, "--quick", action="store_true", help="a test-sized run (its times mean little)")
    _option(b, "--quiet", action="store_true", help="no progress bar")

    t = command("train", cmd_train, "PPO with parameter sharing",
                "Train one PPO policy shared by every robot, with the shield (safe_time) or on the bare env: "
                "model.zip, config.json and logs/ in --out (RLlib: checkpoint/ and logs/).")
    _option(t, "--backend", choices=["vector", "supersuit", "rllib"], default="vector",
            help="Stable-Baselines3 on the vector env (fastest), on SuperSuit's concatenated envs, or RLlib")
    _option(t, "--timesteps", type=_integer(1), default=200_000, help="robot-steps of experience")
    _option(t, "--seed", type=_integer(0), default=0, help="seed of PPO and of the envs")
    _option(t, "--no-shield", action="store_true", help="train on the bare env (stop on loss)")
    _option(t, "--scenario", default="corridor", choices=scenarios, help="the preset testbed")
    _option(t, "--n-robots", type=_integer(1), default=4, help="team size")
    _option(t, "--n-envs", type=_integer(1), default=4, help="vector, supersuit: env copies (each with N robots)")
    _option(t, "--address", default=None,
                   help="rllib: a Ray cluster address, auto or ray://host:port (default: a local Ray)")
    _option(t, "--num-env-runners", type=_integer(0), default=1, help="rllib: env runner actors")
    _option(t, "--out", default="out/train", help="directory for the model and the logs")
    _option(t, "--quiet", action="store_true", help="no progress bar")

    e = command("evaluate", cmd_evaluate, "cross evaluation with / without the shield",
                "Every model with and without the shield on the same seeds: evaluation.csv and evaluation.json "
                "in --out (one record per model, mode and seed; 'model' is its label) and a summary table.")
    e.add_argument("models", nargs="+", metavar="MODEL",
                   help="model.zip files, directories train wrote, or RLlib checkpoints")
    _option(e, "--label", action="append", default=None, metavar="LABEL",
                   help="a label per model, in order, the option repeated once per model (default: the "
                        "file stems, or the folders where stems collide)")
    _option(e, "--seeds", type=_integer(1), default=5, help="seeds 0 .. SEEDS-1 per model and mode")
    _option(e, "--steps", type=_integer(1), default=300, help="host periods per episode (0.2 s each)")
    _option(e, "--scenario", default="corridor", choices=scenarios, help="the preset testbed")
    _option(e, "--n-robots", type=_integer(1), default=4, help="team size")
    _option(e, "--out", default="out/evaluate", help="directory for evaluation.csv and evaluation.json")
    _option(e, "--quiet", action="store_true", help="no progress bar")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("safetime: interrupted; earlier results are unchanged", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
