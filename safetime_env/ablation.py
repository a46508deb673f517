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
``fallback``        ``stop``, ``hold``, ``0.5`` (fixed timeout, s), ``thesis``, ``safe_time``,
                    ``safe_time+plan`` (packets carry the route ahead, L = 4 s:
                    :data:`safetime_env.experiments.PLAN_HORIZON`), ``safe_time+plan+sent``
                    (the same, certified against what the host sent, L = 8 s:
                    :data:`safetime_env.experiments.SENT_HORIZON`)
``filter``          ``none``, ``cbf``
``dropout``         Gilbert-Elliott mean loss 0.1 / 0.3 / 0.5 at bursts of 10 packets;
                    bursts of 1 (short: 0.2 s) and 25 packets (long: 5 s) at 30 % loss;
                    host-wide outages (every robot at once); by name only (not in the
                    default grid), the 30 % settings with delay:
                    ``ge_loss0.3_burst10_delay0.15``, ``ge_loss0.3_burst25_delay0.15``
                    (:data:`DELAY_DROPOUTS`, issue 14)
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

Face layer: the tasks and how one runs are :mod:`safetime_env.grid` (every name of it is
re-exported here); this module runs them (here, in local processes, or on Ray through
:mod:`safetime_env.distributed`), summarizes them and writes the outputs (the figures:
:mod:`safetime_env.figures`). It imports those modules; none of them imports it.

Version history: v0 (initial); v1: :func:`check_tasks` before any episode, outputs staged
(:mod:`safetime_env.outputs`), the hazard claims counted over every policy; the figures'
sweep (:func:`figure_tasks`, :mod:`safetime_env.figures`); v2: the grid and the tasks in
:mod:`safetime_env.grid` (the same names here), ``task_to_dict`` and ``Task.cell`` (unused)
removed.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any, cast

import numpy as np

from . import figures
from ._checks import as_int
from .distributed import ray_map
from .experiments import PLAN_FALLBACK, SENT_FALLBACK
from .grid import (
    ALL_DROPOUTS,
    DELAY_DROPOUTS,
    DROPOUTS,
    FIGURE_BURST,
    FIGURE_LOSSES,
    Dropout,
    Task,
    check_tasks,
    default_grid,
    figure_tasks,
    make_tasks,
    run_task,
)
from .outputs import StagedFiles
from .progress import progress_bar
from .report import json_default, markdown_table, write_csv

__all__ = [
    "Dropout", "Task", "DROPOUTS", "DELAY_DROPOUTS", "ALL_DROPOUTS",
    "default_grid", "make_tasks", "check_tasks", "run_task", "run_ablation",
    "summarize", "check_claims", "write_outputs", "format_table", "METRICS", "FIGURE_LOSSES", "FIGURE_BURST",
    "figure_tasks", "SENT_TARGETS",
]

#: The per-cell metrics of :func:`summarize` (the counts of :data:`COUNTS` summed, the rest averaged).
METRICS = (
    "collisions", "wall_collisions", "collisions_open_loop", "waypoints_per_robot_minute",
    "stops_per_robot_minute", "moving_outage_fraction", "open_loop_fraction", "mean_safe_time",
    "shield_limited", "filter_interventions", "filter_failures", "loss_rate", "mean_reward",
)
#: The metrics that count events: summed over a cell's seeds.
COUNTS = ("collisions", "wall_collisions", "collisions_open_loop", "filter_failures")

Record = dict[str, Any]


def _local_map(tasks: Sequence[Task], workers: int, progress: bool) -> list[Record]:
    bar = progress_bar(len(tasks), "ablation episodes", "ep", progress)
    results: list[Record | None] = [None] * len(tasks)
    try:
        if workers <= 1:
            for k, t in enumerate(tasks):
                results[k] = run_task(t)
                bar.update(1)
        else:
            # spawn: no inherited threads or RNG state; every task is self-contained.
            with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
                futures = {pool.submit(run_task, t): k for k, t in enumerate(tasks)}
                for fut in as_completed(futures):
                    results[futures[fut]] = fut.result()
                    bar.update(1)
    finally:
        bar.close()
    return cast("list[Record]", results)


def run_ablation(tasks: Sequence[Task], *, workers: int | None = None, progress: bool = True,
                 ray_address: str | None = None, mapper: Callable[[Sequence[Task]], Iterable[Record]] | None = None,
                 check: bool = True) -> list[Record]:
    """Run every task; records come back in task order whatever the executor.

    ``ray_address`` (``"auto"``, ``"ray://..."`` or ``"local"``) runs the tasks as Ray tasks
    (needs the ``ray`` extra); otherwise local processes (``workers`` defaults to the cores).
    ``mapper``: any other executor, ``tasks -> records`` in task order. The tasks are
    checked first (:func:`check_tasks`; ``check=False`` skips it, for callers that just did).
    """
    if workers is not None:
        workers = as_int("workers", workers, 1)
    if check:
        check_tasks(tasks)
    if mapper is not None:
        return list(mapper(tasks))
    if ray_address is not None:
        return ray_map(tasks, address=ray_address, progress=progress)
    workers = (os.cpu_count() or 1) if workers is None else workers
    return _local_map(tasks, workers, progress)


def _mean(values: Iterable[Any]) -> float:
    vals = [v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return float(np.mean(vals)) if vals else float("nan")


def summarize(records: Sequence[Record]) -> list[Record]:
    """Per cell: the seeds' count, the sums of the collision counts and the means of the rest."""
    cells: dict[tuple[str, str, str, str], list[Record]] = {}
    for r in records:
        cells.setdefault((r["fallback"], r["filter"], r["dropout"], r["policy"]), []).append(r)
    rows = []
    for (fb, flt, drop, pol), rs in cells.items():
        row: Record = {"fallback": fb, "filter": flt, "dropout": drop, "policy": pol, "seeds": len(rs),
               "nominal_loss": rs[0]["nominal_loss"], "nominal_burst": rs[0]["nominal_burst"]}
        for m in METRICS:
            vals = [r[m] for r in rs]
            row[m] = int(sum(vals)) if m in COUNTS else _mean(vals)
        rows.append(row)
    return rows


def _find(rows: Sequence[Record], **where: Any) -> Record | None:
    out = [r for r in rows if all(str(r[k]) == str(v) for k, v in where.items())]
    return out[0] if out else None


def check_claims(rows: Sequence[Record]) -> list[Record]:
    """The thesis's claims (section 5.3) on the patrol cells, plus the hazards of the naive
    fallbacks: ``{"claim", "holds", "detail"}`` each."""
    claims: list[Record] = []

    def add(name: str, ok: bool, detail: str) -> None:
        claims.append({"claim": name, "holds": bool(ok), "detail": detail})

    for flt in ("none", "cbf"):
        long_st = _find(rows, fallback="safe_time", filter=flt, dropout="ge_loss0.3_burst25", policy="patrol")
        long_sp = _find(rows, fallback="stop", filter=flt, dropout="ge_loss0.3_burst25", policy="patrol")
        if long_st and long_sp:
            add(f"(1) long outages: safe_time keeps the patrol moving (filter={flt})",
                long_st["waypoints_per_robot_minute"] > long_sp["waypoints_per_robot_minute"],
                f"waypoints/robot-min {long_st['waypoints_per_robot_minute']:.2f} "
                f"vs stop {long_sp['waypoints_per_robot_minute']:.2f}")
        short_st = _find(rows, fallback="safe_time", filter=flt, dropout="ge_loss0.3_burst1", policy="patrol")
        short_sp = _find(rows, fallback="stop", filter=flt, dropout="ge_loss0.3_burst1", policy="patrol")
        if short_st and short_sp:
            add(f"(2) short outages: no stop-and-go (filter={flt})",
                short_st["stops_per_robot_minute"] < short_sp["stops_per_robot_minute"],
                f"stops/robot-min {short_st['stops_per_robot_minute']:.2f} "
                f"vs stop {short_sp['stops_per_robot_minute']:.2f}")
        long_pl = _find(rows, fallback=PLAN_FALLBACK, filter=flt, dropout="ge_loss0.3_burst25", policy="patrol")
        if long_pl and long_st:
            add(f"(4) long outages: plans keep the patrol moving longer than single commands (filter={flt})",
                long_pl["moving_outage_fraction"] > long_st["moving_outage_fraction"]
                and long_pl["waypoints_per_robot_minute"] >= long_st["waypoints_per_robot_minute"],
                f"outage time moving {long_pl['moving_outage_fraction']:.0%} "
                f"vs {long_st['moving_outage_fraction']:.0%}, "
                f"waypoints/robot-min {long_pl['waypoints_per_robot_minute']:.2f} "
                f"vs {long_st['waypoints_per_robot_minute']:.2f}")
        _add_sent_claims(rows, flt, add)
    for fallback in ("safe_time", PLAN_FALLBACK):
        safe = [r for r in rows if r["fallback"] == fallback and (r["policy"] == "patrol" or r["filter"] == "cbf")]
        if safe:
            total = sum(r["collisions"] + r["wall_collisions"] for r in safe)
            add(f"(3) no collisions with {fallback} (patrol, or any policy with the cbf filter)", total == 0,
                f"{total} contacts in {sum(r['seeds'] for r in safe)} episodes")
        if any(r["fallback"] == fallback for r in rows):
            open_loop = sum(r["collisions_open_loop"] for r in rows if r["fallback"] == fallback)
            add(f"Theorem 3: no contact while a robot runs open-loop under {fallback}", open_loop == 0,
                f"{open_loop} open-loop contacts")
    sent = [r for r in rows if r["fallback"] == SENT_FALLBACK]
    if sent:
        total = sum(r["collisions"] + r["wall_collisions"] for r in sent)
        add(f"(6) no collisions with {SENT_FALLBACK}, whatever the policy, filter or not", total == 0,
            f"{total} contacts in {sum(r['seeds'] for r in sent)} episodes "
            f"({sum(r['seeds'] for r in sent if r['policy'] != 'patrol' and r['filter'] == 'none')} "
            "of them a random policy without a filter)")
    # The hazards are claims that something happens somewhere in the grid: every policy's
    # cells are evidence (the random policy's open-loop contacts as much as the patrol's).
    for fallback, claim in (("hold", "hazard: hold (no timeout) collides open-loop"),
                            ("thesis", "the printed thesis method collides open-loop somewhere in the grid")):
        cells = [r for r in rows if r["fallback"] == fallback]
        if cells:
            by_policy: dict[str, int] = {}
            for r in cells:
                by_policy[r["policy"]] = by_policy.get(r["policy"], 0) + r["collisions_open_loop"]
            total = sum(by_policy.values())
            add(claim, total > 0, f"{total} open-loop contacts ("
                + ", ".join(f"{p} {c}" for p, c in sorted(by_policy.items())) + ")")
    return claims


#: Issue 15's targets for plans (``safe_time+plan+sent`` in the ablation's corridor).
SENT_TARGETS = {"long_waypoints": 15.5, "long_moving": 0.45, "heavy_gain": 1.15}


def _add_sent_claims(rows: Sequence[Record], flt: str, add: Callable[[str, bool, str], None]) -> None:
    """Claim (5): issue 15's targets for ``safe_time+plan+sent`` against ``safe_time`` (the
    patrol; filter ``flt``): long outages at least :data:`SENT_TARGETS` waypoints/robot-min
    and share of outage time moving, heavy loss that gain in waypoints, short outages no
    fewer waypoints."""
    def cell(fallback: str, dropout: str) -> Record | None:
        return _find(rows, fallback=fallback, filter=flt, dropout=dropout, policy="patrol")

    long_se, long_st = cell(SENT_FALLBACK, "ge_loss0.3_burst25"), cell("safe_time", "ge_loss0.3_burst25")
    heavy_se, heavy_st = cell(SENT_FALLBACK, "ge_loss0.5_burst10"), cell("safe_time", "ge_loss0.5_burst10")
    short_se, short_st = cell(SENT_FALLBACK, "ge_loss0.3_burst1"), cell("safe_time", "ge_loss0.3_burst1")
    if not (long_se and long_st and heavy_se and heavy_st and short_se and short_st):
        return
    wpm = "waypoints_per_robot_minute"
    gain = heavy_se[wpm] / max(heavy_st[wpm], 1e-12)
    add(f"(5) plans certified against what was sent meet issue 15's targets (filter={flt})",
        long_se[wpm] >= SENT_TARGETS["long_waypoints"]
        and long_se["moving_outage_fraction"] >= SENT_TARGETS["long_moving"]
        and gain >= SENT_TARGETS["heavy_gain"] and short_se[wpm] >= short_st[wpm],
        f"long outages {long_se[wpm]:.2f} waypoints/robot-min (target {SENT_TARGETS['long_waypoints']:g}), "
        f"{long_se['moving_outage_fraction']:.0%} of outage time moving (target {SENT_TARGETS['long_moving']:.0%}); "
        f"heavy loss {gain:.2f}x safe_time (target {SENT_TARGETS['heavy_gain']:g}x); "
        f"short outages {short_se[wpm]:.2f} vs {short_st[wpm]:.2f}")


def write_outputs(records: Sequence[Record], out_dir: str | os.PathLike[str], plots: bool = True,
                  sweep_records: Sequence[Record] = ()) -> dict[str, Path]:
    """``ablation.csv`` (one row per episode of the grid), ``ablation.json`` (records,
    per-cell summary, claims; ``sweep_records`` too), ``ablation_sweep.csv`` (the sweep's
    episodes) and, with ``plots``, the figures of :mod:`safetime_env.figures` from the
    grid's and the sweep's episodes together. Staged: every file is written whole before
    any earlier one is replaced."""
    if not records:
        raise ValueError("records is empty: nothing to write")
    rows = summarize(records)
    claims = check_claims(rows)
    data: dict[str, list[Record]] = {"records": list(records), "cells": rows, "claims": claims}
    if sweep_records:
        data["sweep_records"] = list(sweep_records)
    with StagedFiles(out_dir) as files:
        names = {"csv": "ablation.csv", "json": "ablation.json"}
        write_csv(records, files.path(names["csv"]))
        if sweep_records:
            names["sweep_csv"] = "ablation_sweep.csv"
            write_csv(sweep_records, files.path(names["sweep_csv"]))
        with open(files.path(names["json"]), "w") as f:
            json.dump(data, f, indent=1, default=json_default)
        if plots:
            everything = list(records) + list(sweep_records)
            for policy in sorted({r["policy"] for r in everything}):
                fig = figures.ablation_figure(everything, policy)
                if fig is not None:
                    names[f"plot_{policy}"] = f"ablation_{policy}.png"
                    fig.savefig(files.path(names[f"plot_{policy}"]), dpi=110, format="png")
    return {key: files.directory / name for key, name in names.items()}


def format_table(rows: Sequence[Record], metrics: Sequence[str] = (
        "collisions", "wall_collisions", "collisions_open_loop", "waypoints_per_robot_minute",
        "stops_per_robot_minute", "moving_outage_fraction", "mean_safe_time")) -> str:
    """A Markdown table of the per-cell summary, sorted by policy, dropout, filter, fallback."""
    head = ["fallback", "filter", "dropout", "policy", "seeds", *metrics]
    ordered = sorted(rows, key=lambda r: (r["policy"], r["dropout"], r["filter"], r["fallback"]))
    return markdown_table(head, [[f"{r[h]:.2f}" if isinstance(r[h], float) else str(r[h]) for h in head]
                                 for r in ordered])
