"""The ablation's grid: channel settings, tasks (one episode each) and how one task runs.

A task is one episode of one cell (fallback x filter x dropout x policy) and one seed,
self-contained and picklable, so that any executor runs it: in this process or local
processes (:func:`safetime_env.ablation.run_ablation`) or as Ray tasks
(:func:`safetime_env.distributed.ray_map`). What the grid's axes mean is in
:mod:`safetime_env.ablation`, which re-exports every name here.

Face layer. Imports :mod:`safetime_env.experiments` (episodes) of the face and is imported
by :mod:`~safetime_env.distributed`, :mod:`~safetime_env.figures` and
:mod:`~safetime_env.ablation`: the executors sit above the tasks, never below.

Version history: v0 (split from ``safetime_env.ablation``: the same tasks, the same records).
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

from ._checks import as_int, as_real
from .experiments import POLICIES, SHIELD_SETTINGS, Env, make_env, make_policy, run_episode

__all__ = ["DROPOUTS", "DELAY_DROPOUTS", "ALL_DROPOUTS", "delayed",
           "FIGURE_BURST", "FIGURE_LOSSES", "Dropout", "Task", "check_tasks", "default_grid",
           "figure_tasks", "ge_dropout", "make_tasks", "run_task"]


@dataclass(frozen=True)
class Dropout:
    """A named channel setting; ``loss`` and ``burst`` are its nominal mean loss rate and
    mean burst length in packets (for plots), ``spec`` goes to ``comms.make_channel``."""

    name: str
    spec: dict[str, Any]
    loss: float
    burst: float
    #: the delay bound the scenario gets (s, 0: no delay; E11)
    max_delay: float = 0.0


def ge_dropout(loss: float, burst: float) -> Dropout:
    """The Gilbert-Elliott setting of mean loss ``loss`` in bursts of ``burst`` packets,
    named ``ge_loss<loss>_burst<burst>``."""
    spec = {"kind": "gilbert_elliott", "mean_loss": loss, "mean_burst": burst}
    return Dropout(f"ge_loss{loss:g}_burst{burst:g}", spec, loss, burst)


#: The grid's channel settings by name (the module docstring of :mod:`safetime_env.ablation`).
DROPOUTS: dict[str, Dropout] = {d.name: d for d in (
    ge_dropout(0.1, 10.0), ge_dropout(0.3, 10.0), ge_dropout(0.5, 10.0), ge_dropout(0.3, 1.0),
    ge_dropout(0.3, 25.0),
    Dropout("host_outages", {"kind": "host_outages", "mean_gap": 12.0, "mean_duration": 3.0}, 0.2, 15.0),
)}


def delayed(base: Dropout, mean: float, jitter: float) -> Dropout:
    """``base`` with every packet that it does not lose delayed by ``mean`` +- ``jitter`` s
    (:class:`safetime_env.comms.Delay`), the scenario's ``max_delay`` their sum."""
    spec = {"kind": "compose", "models": [base.spec, {"kind": "delay", "mean": mean, "jitter": jitter}]}
    return Dropout(f"{base.name}_delay{mean + jitter:g}", spec, base.loss, base.burst, mean + jitter)


#: Dropout with delay (issue 14), selectable by name, not in the default grid: the grid's
#: 30 % settings with packets late by 0.08 +- 0.07 s (up to 0.15 s, packets of the 5 Hz
#: corridor overtake each other when one is late by more than 0.2 s plus the next's delay:
#: rarely; see tests/test_e2e_delay.py for jitter above the period)
DELAY_DROPOUTS: dict[str, Dropout] = {d.name: d for d in (
    delayed(DROPOUTS["ge_loss0.3_burst10"], 0.08, 0.07), delayed(DROPOUTS["ge_loss0.3_burst25"], 0.08, 0.07),
)}
#: Every dropout a task can name.
ALL_DROPOUTS: dict[str, Dropout] = {**DROPOUTS, **DELAY_DROPOUTS}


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
    env_options: dict[str, Any] = field(default_factory=dict)

    def make_env(self) -> Env:
        """This task's env (the caller closes it)."""
        kwargs = dict(self.env_options)
        if self.n_robots is not None:
            kwargs["n_robots"] = self.n_robots
        if self.dropout.max_delay > 0:
            kwargs["max_delay"] = self.dropout.max_delay
        return make_env(self.scenario, fallback=self.fallback, filter=self.filter, channel=self.dropout.spec,
                        max_cycles=self.max_cycles, **kwargs)


def default_grid() -> dict[str, list[Any]]:
    """Every axis's values in the full grid (the module docstring of :mod:`safetime_env.ablation`)."""
    return {
        "fallback": ["stop", "hold", 0.5, "thesis", "safe_time", "safe_time+plan", "safe_time+plan+sent"],
        "filter": [None, "cbf"],
        "dropout": list(DROPOUTS),
        "policy": ["patrol", "random"],
    }


def make_tasks(grid: Mapping[str, Sequence[Any]] | None = None, seeds: int | Iterable[int] = 5, *,
               scenario: str = "corridor", n_robots: int | None = None, max_cycles: int = 150,
               model_path: str | None = None) -> list[Task]:
    """The cartesian product of the grid's axes and the seeds (unknown axes are errors)."""
    grid = dict(default_grid() if grid is None else grid)
    known = {"fallback", "filter", "dropout", "policy"}
    unknown = set(grid) - known
    if unknown:
        raise ValueError(f"unknown grid axes {sorted(unknown)}; known: {sorted(known)}")
    full: dict[str, Sequence[Any]] = dict(default_grid())
    full.update(grid)
    dropouts: list[Dropout] = []
    for d in full["dropout"]:
        if isinstance(d, Dropout):
            dropouts.append(d)
        elif d in ALL_DROPOUTS:
            dropouts.append(ALL_DROPOUTS[d])
        else:
            raise ValueError(f"unknown dropout {d!r}; known: {sorted(ALL_DROPOUTS)}")
    policies = list(full["policy"])
    if model_path is not None and "model" not in policies:
        policies.append("model")
    for p in policies:
        if p not in (*POLICIES, "model"):
            raise ValueError(f"unknown policy {p!r}; known: {', '.join((*POLICIES, 'model'))}")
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


def _check_fallback(fb: object) -> None:
    if isinstance(fb, str):
        if fb not in SHIELD_SETTINGS:
            raise ValueError(f"unknown fallback {fb!r}; known: {', '.join(SHIELD_SETTINGS)} or a timeout in seconds")
    else:
        as_real("fallback timeout", fb, low=0.0)


def _seed_list(seeds: int | Iterable[int]) -> list[int]:
    if isinstance(seeds, (int, np.integer)) and not isinstance(seeds, bool):
        return list(range(as_int("seeds", seeds, 1)))
    try:
        # cast: a bool is no count, and iterating it raises the TypeError below
        out = [as_int("seeds", s, 0) for s in cast("Iterable[int]", seeds)]
    except TypeError:
        raise ValueError(f"seeds must be a count >= 1 or integers >= 0, got {seeds!r}") from None
    if len(set(out)) != len(out):
        raise ValueError(f"seeds must not repeat, got {out}")
    return out


def check_tasks(tasks: Sequence[Task]) -> None:
    """Build every distinct env and policy of ``tasks`` once (no episode): a bad setting is
    a ValueError here, naming it, before any episode runs (and not in a worker)."""
    if not tasks:
        raise ValueError("no tasks: the grid is empty")
    envs: set[tuple[Any, ...]] = set()
    policies: set[tuple[str, str | None]] = set()
    for t in tasks:
        key = (t.scenario, t.n_robots, t.max_cycles, str(t.fallback), t.filter,
               json.dumps(t.env_options, sort_keys=True, default=repr))
        if key not in envs:
            envs.add(key)
            t.make_env().close()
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
    def combo(t: Task) -> tuple[Any, ...]:
        return (str(t.fallback), t.filter, t.policy, t.seed, t.scenario, t.n_robots, t.max_cycles,
                t.model_path, tuple(sorted(t.env_options.items())))

    have = {(combo(t), t.dropout.name) for t in tasks}
    extra: list[Task] = []
    seen: set[tuple[Any, ...]] = set()
    for t in tasks:
        key = combo(t)
        if key in seen:
            continue
        seen.add(key)
        for loss in losses:
            d = ge_dropout(float(loss), float(burst))
            if (key, d.name) not in have:
                extra.append(Task(t.fallback, t.filter, d, t.policy, t.seed, scenario=t.scenario,
                                  n_robots=t.n_robots, max_cycles=t.max_cycles, model_path=t.model_path,
                                  env_options=dict(t.env_options)))
    return extra


def run_task(task: Task) -> dict[str, Any]:
    """Play one task's episode and return its flat record: the cell's settings, then
    every :class:`~safetime_env.experiments.EpisodeMetrics` field."""
    env = task.make_env()
    try:
        policy = make_policy(task.policy, seed=task.seed, model_path=task.model_path)
        metrics = run_episode(env, policy, seed=task.seed)
    finally:
        env.close()
    record: dict[str, Any] = {
        "fallback": str(task.fallback), "filter": task.filter or "none", "dropout": task.dropout.name,
        "nominal_loss": task.dropout.loss, "nominal_burst": task.dropout.burst, "policy": task.policy,
        "seed": task.seed, "scenario": task.scenario,
    }
    record.update(metrics.to_dict())
    return record
