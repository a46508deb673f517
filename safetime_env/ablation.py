"""The safety-shield ablation: a grid of (fallback x filter x dropout x policy x seed) episodes.

``safetime ablate`` and ``examples/ablation.py`` call :func:`run_ablation`. Every task is
one episode (one cell and one seed); tasks run in parallel over local processes (or, with
the ``ray`` extra, as Ray tasks) and stream back into one list of records, one per task,
holding the cell's settings and every :class:`~safetime_env.experiments.EpisodeMetrics`
field. :func:`summarize` averages them per cell; :func:`check_claims` tests the thesis's
three claims (section 5.3) on the summary.

==================  ================================================================
grid axis           values (defaults of :func:`default_grid`)
==================  ================================================================
``fallback``        ``stop``, ``hold``, ``0.5`` (fixed timeout, s), ``thesis``, ``safe_time``
``filter``          ``none``, ``cbf``
``dropout``         Gilbert-Elliott mean loss 0.1 / 0.3 / 0.5 at bursts of 10 packets;
                    bursts of 1 (short: 0.2 s) and 25 packets (long: 5 s) at 30 % loss;
                    host-wide outages (every robot at once)
``policy``          ``patrol`` (:class:`PatrolController`), ``random``, a trained ``model``
``seed``            ``0 .. seeds-1``; the channel's draws depend on the seed only, so
                    every fallback of a cell sees the same loss pattern
==================  ================================================================

The figures (:mod:`safetime_env.figures`) plot each metric against the mean loss, which
three levels cannot show: :func:`figure_tasks` adds, for the same fallbacks, filters,
policies and seeds, the Gilbert-Elliott settings of :data:`FIGURE_LOSSES` at bursts of
:data:`FIGURE_BURST` packets that the grid lacks. Those episodes go to the figures
(and ``ablation_sweep.csv``) only; the table, the per-cell summary and the claims are
the grid's alone, so adding the figures changes none of their cells.

Version history: v0 (initial); v1: :func:`check_tasks` before any episode, outputs staged
(:mod:`safetime_env.outputs`), the hazard claims counted over every policy; the figures'
sweep (:func:`figure_tasks`, :mod:`safetime_env.figures`).
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._checks import as_int, as_real
from .outputs import StagedFiles
from .progress import progress_bar

__all__ = [
    "Dropout", "Task", "DROPOUTS", "default_grid", "make_tasks", "check_tasks", "run_task", "run_ablation",
    "summarize", "check_claims", "write_outputs", "METRICS", "FIGURE_LOSSES", "FIGURE_BURST",
    "figure_tasks",
]

METRICS = (
    "collisions", "wall_collisions", "collisions_open_loop", "waypoints_per_robot_minute",
    "stops_per_robot_minute", "moving_outage_fraction", "open_loop_fraction", "mean_safe_time",
    "shield_limited", "filter_interventions", "filter_failures", "loss_rate", "mean_reward",
)


@dataclass(frozen=True)
class Dropout:
    """A named channel setting; ``loss`` and ``burst`` are its nominal mean loss rate and
    mean burst length in packets (for plots), ``spec`` goes to ``comms.make_channel``."""

    name: str
    spec: dict
    loss: float
    burst: float


def _ge(loss: float, burst: float) -> Dropout:
    spec = {"kind": "gilbert_elliott", "mean_loss": loss, "mean_burst": burst}
    return Dropout(f"ge_loss{loss:g}_burst{burst:g}", spec, loss, burst)


DROPOUTS = {d.name: d for d in (
    _ge(0.1, 10.0), _ge(0.3, 10.0), _ge(0.5, 10.0), _ge(0.3, 1.0), _ge(0.3, 25.0),
    Dropout("host_outages", {"kind": "host_outages", "mean_gap": 12.0, "mean_duration": 3.0}, 0.2, 15.0),
)}


#: The figures' x axis: mean loss rates (Gilbert-Elliott) at bursts of FIGURE_BURST packets.
FIGURE_LOSSES = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
FIGURE_BURST = 10.0


@dataclass(frozen=True)
class Task:
    """One episode of the grid."""

    fallback: str | float
    filter: str | None
    dropout: Dropout
    policy: str
    seed: int
    scenario: str = "corridor"
    n_robots: int | None = None
    max_cycles: int = 150
    model_path: str | None = None
    env_options: dict = field(default_factory=dict)

    @property
    def cell(self) -> tuple:
        return (str(self.fallback), self.filter or "none", self.dropout.name, self.policy)


def default_grid() -> dict[str, list]:
    return {
        "fallback": ["stop", "hold", 0.5, "thesis", "safe_time"],
        "filter": [None, "cbf"],
        "dropout": list(DROPOUTS),
        "policy": ["patrol", "random"],
    }


def make_tasks(grid: dict[str, Sequence] | None = None, seeds: int | Iterable[int] = 5, *, scenario: str = "corridor",
               n_robots: int | None = None, max_cycles: int = 150, model_path: str | None = None) -> list[Task]:
    """The cartesian product of the grid's axes and the seeds (unknown axes are errors)."""
    grid = dict(default_grid() if grid is None else grid)
    known = {"fallback", "filter", "dropout", "policy"}
    unknown = set(grid) - known
    if unknown:
        raise ValueError(f"unknown grid axes {sorted(unknown)}; known: {sorted(known)}")
    full = default_grid()
    full.update(grid)
    dropouts = []
    for d in full["dropout"]:
        if isinstance(d, Dropout):
            dropouts.append(d)
        elif d in DROPOUTS:
            dropouts.append(DROPOUTS[d])
        else:
            raise ValueError(f"unknown dropout {d!r}; known: {sorted(DROPOUTS)}")
    policies = list(full["policy"])
    if model_path is not None and "model" not in policies:
        policies.append("model")
    for p in policies:
        if p not in ("patrol", "random", "model"):
            raise ValueError(f"unknown policy {p!r}; known: patrol, random, model")
    if "model" in policies and model_path is None:
        raise ValueError("policy 'model' needs model_path")
    for fb in full["fallback"]:
        _check_fallback(fb)
    for flt in full["filter"]:
        if flt not in (None, "cbf"):
            raise ValueError(f"unknown filter {flt!r}; known: None (or 'none'), 'cbf'")
    seed_list = _seed_list(seeds)
    max_cycles = as_int("max_cycles", max_cycles, 1)
    if n_robots is not None:
        n_robots = as_int("n_robots", n_robots, 1)
    if not seed_list or not full["fallback"] or not full["filter"] or not dropouts or not policies:
        raise ValueError("the grid is empty: every axis and the seeds need at least one value")
    return [
        Task(fb, flt, d, p, s, scenario=scenario, n_robots=n_robots, max_cycles=max_cycles, model_path=model_path)
        for fb, flt, d, p, s in itertools.product(full["fallback"], full["filter"], dropouts, policies, seed_list)
    ]


def _check_fallback(fb) -> None:
    from .wrappers.safety import FALLBACKS

    if isinstance(fb, str):
        if fb not in FALLBACKS:
            raise ValueError(f"unknown fallback {fb!r}; known: {', '.join(FALLBACKS)} or a timeout in seconds")
    else:
        as_real("fallback timeout", fb, low=0.0)


def _seed_list(seeds) -> list[int]:
    if isinstance(seeds, (int, np.integer)) and not isinstance(seeds, bool):
        return list(range(as_int("seeds", seeds, 1)))
    try:
        out = [as_int("seeds", s, 0) for s in seeds]
    except TypeError:
        raise ValueError(f"seeds must be a count >= 1 or integers >= 0, got {seeds!r}") from None
    if len(set(out)) != len(out):
        raise ValueError(f"seeds must not repeat, got {out}")
    return out


def check_tasks(tasks: Sequence[Task]) -> None:
    """Build every distinct env and policy of ``tasks`` once (no episode): a bad setting is
    a ValueError here, naming it, before any episode runs (and not in a worker)."""
    from .experiments import make_env, make_policy

    if not tasks:
        raise ValueError("no tasks: the grid is empty")
    envs, policies = set(), set()
    for t in tasks:
        key = (t.scenario, t.n_robots, t.max_cycles, str(t.fallback), t.filter,
               json.dumps(t.env_options, sort_keys=True, default=repr))
        if key not in envs:
            envs.add(key)
            kwargs = dict(t.env_options)
            if t.n_robots is not None:
                kwargs["n_robots"] = t.n_robots
            make_env(t.scenario, fallback=t.fallback, filter=t.filter, channel=t.dropout.spec,
                     max_cycles=t.max_cycles, **kwargs).close()
        if (t.policy, t.model_path) not in policies:
            policies.add((t.policy, t.model_path))
            try:
                make_policy(t.policy, seed=0, model_path=t.model_path)
            except (OSError, ValueError, KeyError, RuntimeError) as err:
                raise ValueError(f"policy {t.policy!r} (model_path {t.model_path!r}) cannot be loaded: {err}") from None


def figure_tasks(tasks: Sequence[Task], losses: Sequence[float] = FIGURE_LOSSES,
                 burst: float = FIGURE_BURST) -> list[Task]:
    """The episodes the figures need beyond ``tasks``: every combination of fallback,
    filter, policy, seed (and scenario, team size, length, model) that ``tasks`` hold, at
    each Gilbert-Elliott setting ``(loss, burst)`` that ``tasks`` do not already run."""
    def combo(t: Task) -> tuple:
        return (str(t.fallback), t.filter, t.policy, t.seed, t.scenario, t.n_robots, t.max_cycles,
                t.model_path, tuple(sorted(t.env_options.items())))

    have = {(combo(t), t.dropout.name) for t in tasks}
    extra, seen = [], set()
    for t in tasks:
        key = combo(t)
        if key in seen:
            continue
        seen.add(key)
        for loss in losses:
            d = _ge(float(loss), float(burst))
            if (key, d.name) not in have:
                extra.append(Task(t.fallback, t.filter, d, t.policy, t.seed, scenario=t.scenario,
                                  n_robots=t.n_robots, max_cycles=t.max_cycles, model_path=t.model_path,
                                  env_options=dict(t.env_options)))
    return extra


def run_task(task: Task) -> dict[str, Any]:
    """Play one task's episode and return its flat record."""
    from .experiments import make_env, make_policy, run_episode

    kwargs = dict(task.env_options)
    if task.n_robots is not None:
        kwargs["n_robots"] = task.n_robots
    env = make_env(task.scenario, fallback=task.fallback, filter=task.filter, channel=task.dropout.spec,
                   max_cycles=task.max_cycles, **kwargs)
    try:
        policy = make_policy(task.policy, seed=task.seed, model_path=task.model_path)
        metrics = run_episode(env, policy, seed=task.seed)
    finally:
        env.close()
    record = {
        "fallback": str(task.fallback), "filter": task.filter or "none", "dropout": task.dropout.name,
        "nominal_loss": task.dropout.loss, "nominal_burst": task.dropout.burst, "policy": task.policy,
        "seed": task.seed, "scenario": task.scenario,
    }
    record.update(metrics.to_dict())
    return record


def _local_map(tasks: Sequence[Task], workers: int, progress: bool) -> list[dict]:
    from concurrent.futures import ProcessPoolExecutor
    import multiprocessing as mp

    bar = progress_bar(len(tasks), "ablation episodes", "ep", progress)
    results: list[dict | None] = [None] * len(tasks)
    try:
        if workers <= 1:
            for k, t in enumerate(tasks):
                results[k] = run_task(t)
                bar.update(1)
        else:
            # spawn: no inherited threads or RNG state; every task is self-contained.
            with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
                futures = {pool.submit(run_task, t): k for k, t in enumerate(tasks)}
                from concurrent.futures import as_completed

                for fut in as_completed(futures):
                    results[futures[fut]] = fut.result()
                    bar.update(1)
    finally:
        bar.close()
    return results  # type: ignore[return-value]


def run_ablation(tasks: Sequence[Task], *, workers: int | None = None, progress: bool = True,
                 ray_address: str | None = None, mapper: Callable | None = None, check: bool = True) -> list[dict]:
    """Run every task; records come back in task order whatever the executor.

    ``ray_address`` (``"auto"``, ``"ray://..."`` or ``"local"``) runs the tasks as Ray tasks
    (needs the ``ray`` extra); otherwise local processes (``workers`` defaults to the cores).
    The tasks are checked first (:func:`check_tasks`; ``check=False`` skips it, for callers
    that just did).
    """
    if workers is not None:
        workers = as_int("workers", workers, 1)
    if check:
        check_tasks(tasks)
    if mapper is not None:
        return list(mapper(tasks))
    if ray_address is not None:
        from .distributed import ray_map

        return ray_map(tasks, address=ray_address, progress=progress)
    workers = (os.cpu_count() or 1) if workers is None else workers
    return _local_map(tasks, workers, progress)


def _mean(values):
    vals = [v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return float(np.mean(vals)) if vals else float("nan")


def summarize(records: Sequence[dict]) -> list[dict]:
    """Per cell: the seeds' count, the sums of the collision counts and the means of the rest."""
    cells: dict[tuple, list[dict]] = {}
    for r in records:
        cells.setdefault((r["fallback"], r["filter"], r["dropout"], r["policy"]), []).append(r)
    rows = []
    for (fb, flt, drop, pol), rs in cells.items():
        row = {"fallback": fb, "filter": flt, "dropout": drop, "policy": pol, "seeds": len(rs),
               "nominal_loss": rs[0]["nominal_loss"], "nominal_burst": rs[0]["nominal_burst"]}
        for m in METRICS:
            vals = [r[m] for r in rs]
            row[m] = int(sum(vals)) if m in ("collisions", "wall_collisions", "collisions_open_loop", "filter_failures") else _mean(vals)
        rows.append(row)
    return rows


def _find(rows, **where):
    out = [r for r in rows if all(str(r[k]) == str(v) for k, v in where.items())]
    return out[0] if out else None


def check_claims(rows: Sequence[dict]) -> list[dict]:
    """The thesis's claims (section 5.3) on the patrol cells, plus the hazards of the naive fallbacks."""
    claims = []

    def add(name, ok, detail):
        claims.append({"claim": name, "holds": bool(ok), "detail": detail})

    for flt in ("none", "cbf"):
        long_st = _find(rows, fallback="safe_time", filter=flt, dropout="ge_loss0.3_burst25", policy="patrol")
        long_sp = _find(rows, fallback="stop", filter=flt, dropout="ge_loss0.3_burst25", policy="patrol")
        if long_st and long_sp:
            add(f"(1) long outages: safe_time keeps the patrol moving (filter={flt})",
                long_st["waypoints_per_robot_minute"] > long_sp["waypoints_per_robot_minute"],
                f"waypoints/robot-min {long_st['waypoints_per_robot_minute']:.2f} vs stop {long_sp['waypoints_per_robot_minute']:.2f}")
        short_st = _find(rows, fallback="safe_time", filter=flt, dropout="ge_loss0.3_burst1", policy="patrol")
        short_sp = _find(rows, fallback="stop", filter=flt, dropout="ge_loss0.3_burst1", policy="patrol")
        if short_st and short_sp:
            add(f"(2) short outages: no stop-and-go (filter={flt})",
                short_st["stops_per_robot_minute"] < short_sp["stops_per_robot_minute"],
                f"stops/robot-min {short_st['stops_per_robot_minute']:.2f} vs stop {short_sp['stops_per_robot_minute']:.2f}")
    safe = [r for r in rows if r["fallback"] == "safe_time" and (r["policy"] == "patrol" or r["filter"] == "cbf")]
    if safe:
        total = sum(r["collisions"] + r["wall_collisions"] for r in safe)
        add("(3) no collisions with safe_time (patrol, or any policy with the cbf filter)", total == 0,
            f"{total} contacts in {sum(r['seeds'] for r in safe)} episodes")
    open_loop = sum(r["collisions_open_loop"] for r in rows if r["fallback"] == "safe_time")
    if any(r["fallback"] == "safe_time" for r in rows):
        add("Theorem 3: no contact while a robot runs open-loop under safe_time", open_loop == 0,
            f"{open_loop} open-loop contacts")
    # The hazards are claims that something happens somewhere in the grid: every policy's
    # cells are evidence (the random policy's open-loop contacts as much as the patrol's).
    for fallback, claim in (("hold", "hazard: hold (no timeout) collides open-loop"),
                            ("thesis", "the printed thesis method collides open-loop somewhere in the grid")):
        cells = [r for r in rows if r["fallback"] == fallback]
        if cells:
            by_policy = {}
            for r in cells:
                by_policy[r["policy"]] = by_policy.get(r["policy"], 0) + r["collisions_open_loop"]
            total = sum(by_policy.values())
            add(claim, total > 0, f"{total} open-loop contacts ("
                + ", ".join(f"{p} {c}" for p, c in sorted(by_policy.items())) + ")")
    return claims


def write_outputs(records: Sequence[dict], out_dir: str | os.PathLike, plots: bool = True,
                  sweep_records: Sequence[dict] = ()) -> dict[str, Path]:
    """``ablation.csv`` (one row per episode of the grid), ``ablation.json`` (records,
    per-cell summary, claims; ``sweep_records`` too), ``ablation_sweep.csv`` (the sweep's
    episodes) and, with ``plots``, the figures of :mod:`safetime_env.figures` from the
    grid's and the sweep's episodes together. Staged: every file is written whole before
    any earlier one is replaced."""
    if not records:
        raise ValueError("records is empty: nothing to write")
    rows = summarize(records)
    claims = check_claims(rows)
    data = {"records": list(records), "cells": rows, "claims": claims}
    if sweep_records:
        data["sweep_records"] = list(sweep_records)
    with StagedFiles(out_dir) as files:
        names = {"csv": "ablation.csv", "json": "ablation.json"}
        _write_csv(records, files.path(names["csv"]))
        if sweep_records:
            names["sweep_csv"] = "ablation_sweep.csv"
            _write_csv(sweep_records, files.path(names["sweep_csv"]))
        with open(files.path(names["json"]), "w") as f:
            json.dump(data, f, indent=1, default=_json_default)
        if plots:
            from .figures import ablation_figure

            everything = list(records) + list(sweep_records)
            for policy in sorted({r["policy"] for r in everything}):
                fig = ablation_figure(everything, policy)
                if fig is not None:
                    names[f"plot_{policy}"] = f"ablation_{policy}.png"
                    fig.savefig(files.path(names[f"plot_{policy}"]), dpi=110, format="png")
    return {key: files.directory / name for key, name in names.items()}


def _write_csv(records: Sequence[dict], path: Path) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(records[0]))
        writer.writeheader()
        writer.writerows(records)


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


def format_table(rows: Sequence[dict], metrics: Sequence[str] = (
        "collisions", "wall_collisions", "collisions_open_loop", "waypoints_per_robot_minute",
        "stops_per_robot_minute", "moving_outage_fraction", "mean_safe_time")) -> str:
    """A plain-text (Markdown) table of the per-cell summary."""
    head = ["fallback", "filter", "dropout", "policy", "seeds", *metrics]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in sorted(rows, key=lambda r: (r["policy"], r["dropout"], r["filter"], r["fallback"])):
        cells = []
        for h in head:
            v = r[h]
            cells.append(f"{v:.2f}" if isinstance(v, float) else str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def task_to_dict(task: Task) -> dict:
    d = asdict(task)
    d["dropout"] = asdict(task.dropout)
    return d
