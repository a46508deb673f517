"""Cross evaluation of trained policies, with and without the shield, and its records.

Every model (a ``model.zip`` path, the directory :func:`safetime_env.training.train` wrote,
an SB3 model, or any :class:`~safetime_env.agents.Policy`, e.g. an RLlib checkpoint loaded
with :func:`safetime_env.agents.load_policy`) plays the same seeds in every mode; the
channel's draws depend on the seed only, so every model and mode sees the same losses.

===========================================  =================================================
function                                     what
===========================================  =================================================
``evaluate(model, *, seeds, shield...)``     one episode per seed, flat records
``cross_evaluate(models, seeds, ...)``       every model with and without the shield
``summarize(records, by=...)``               mean and std of every metric per group
``write_records`` / ``read_records``         CSV or JSON (by suffix), round trip
===========================================  =================================================

Records: one flat dict per (model, evaluated_with_shield, seed) with :data:`RECORD_KEYS`
then every field of :class:`~safetime_env.experiments.EpisodeMetrics`. "With shield" is
``make_env(fallback="safe_time", filter=filter)``; "without" is the bare env,
``make_env(fallback=None)`` (stop on loss). ``trained_with_shield`` comes from the
``config.json`` beside a model path (:func:`safetime_env.agents.loading.trained_with_shield`).

Stable-Baselines3 and torch are imported only to load a model from a path and to set torch's
threads, so evaluating given policies needs neither.

Face layer. Imports :mod:`safetime_env.experiments`, :mod:`safetime_env.outputs`,
:mod:`safetime_env.progress` and the agents; imported by :mod:`safetime_env.training` (which
re-exports every name here) and the CLI.

Version history: v0 (split from ``safetime_env.training`` v1: the same functions and records).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any, cast

import numpy as np

from ._checks import as_int
from .agents import Policy, SB3Policy
from .agents.base import ActionPredictor
from .agents.loading import load_sb3_model, trained_with_shield
from .experiments import ChannelSpec, EpisodeMetrics, channel_model, make_env, patrol_env, run_episode
from .experiments import torch_threads as torch_threads_  # the functions have an argument torch_threads
from .outputs import StagedFiles, write_text
from .progress import progress_bar

__all__ = ["METRIC_KEYS", "RECORD_KEYS", "cross_evaluate", "evaluate", "read_records", "summarize",
           "write_records"]

#: Identifying keys of a record, before the metric fields.
RECORD_KEYS = ("model", "trained_with_shield", "evaluated_with_shield", "fallback", "filter", "seed",
               "scenario", "n_robots", "max_cycles", "channel")
#: The metric fields of a record (those of :class:`EpisodeMetrics`).
METRIC_KEYS = tuple(f.name for f in dataclasses.fields(EpisodeMetrics))

Record = dict[str, Any]
#: What a model may be: a path, an SB3 model (``predict``) or a Policy.
Model = str | os.PathLike[str] | ActionPredictor | Policy


def _as_policy(name: str, model: object, deterministic: bool = True) -> tuple[Policy, bool | None]:
    """A path, an SB3 model (``predict``) or a :class:`~safetime_env.agents.Policy` -> (policy, trained_with_shield)."""
    if isinstance(model, (str, os.PathLike)):
        return SB3Policy(load_sb3_model(model), deterministic=deterministic), trained_with_shield(model)
    if callable(getattr(model, "act", None)) and callable(getattr(model, "reset", None)):
        return model, None  # type: ignore[return-value]  # duck-typed: act and reset are what a Policy has
    if callable(getattr(model, "predict", None)):
        return SB3Policy(model, deterministic=deterministic), None  # type: ignore[arg-type]  # duck-typed
    raise ValueError(f"model {name!r} must be a model path, an SB3 model or a Policy, got {type(model).__name__}")


def _as_seeds(seeds: int | Iterable[int]) -> list[int]:
    if isinstance(seeds, (int, np.integer)) and not isinstance(seeds, bool):
        seeds = range(as_int("seeds", seeds, 1))
    try:
        # cast: a bool is no count, and iterating it raises the TypeError below
        out = [as_int("seeds", s, 0) for s in cast("Iterable[int]", seeds)]
    except TypeError:
        raise ValueError(f"seeds must be a count or an iterable of integers >= 0, got {seeds!r}") from None
    if not out:
        raise ValueError("seeds must not be empty")
    return out


def _evaluate_policy(name: str, policy: Policy, trained: bool | None, seeds: Iterable[int], shield: bool,
                     scenario: str, n_robots: int | None, channel: ChannelSpec, max_cycles: int | None,
                     filter: str | None, env_kwargs: Mapping[str, Any],
                     on_episode: Callable[[], object] | None = None) -> list[Record]:
    env = make_env(scenario, fallback="safe_time" if shield else None, filter=filter if shield else None,
                   n_robots=n_robots, channel=channel, max_cycles=max_cycles, **env_kwargs)
    base = patrol_env(env)
    channel_json = json.dumps(channel_model(channel).to_dict(), sort_keys=True)
    records: list[Record] = []
    try:
        for seed in seeds:
            metrics = run_episode(env, policy, seed)
            records.append({
                "model": name, "trained_with_shield": trained, "evaluated_with_shield": bool(shield),
                "fallback": "safe_time" if shield else "none", "filter": (filter if shield else None) or "none",
                "seed": seed, "scenario": base.scenario.name, "n_robots": base.scenario.n_robots,
                "max_cycles": base.max_cycles, "channel": channel_json, **metrics.to_dict(),
            })
            if on_episode is not None:
                on_episode()
    finally:
        env.close()
    return records


def evaluate(model: Model, *, seeds: int | Iterable[int], shield: bool = True, name: str | None = None,
             scenario: str = "corridor", n_robots: int | None = 4, channel: ChannelSpec = "default",
             max_cycles: int | None = None, filter: str | None = None, deterministic: bool = True,
             torch_threads: int | None = 1, **env_kwargs: Any) -> list[Record]:
    """One episode per seed of ``model`` (a path, an SB3 model or a Policy), with or without the shield.

    ``seeds``: an iterable of integers, or a count n for seeds ``0 .. n-1``. Returns one
    record per seed (module docstring). ``deterministic`` picks the mean action of a model.
    """
    if not isinstance(shield, (bool, np.bool_)):
        raise ValueError(f"shield must be True or False, got {shield!r}")
    seed_list = _as_seeds(seeds)
    if name is None:
        name = "model"
        if isinstance(model, (str, os.PathLike)):  # the directory train() wrote
            name = Path(model).name if Path(model).is_dir() else Path(model).parent.name
    policy, trained = _as_policy(name, model, deterministic)
    with torch_threads_(torch_threads):
        return _evaluate_policy(name, policy, trained, seed_list, bool(shield), scenario, n_robots, channel,
                                max_cycles, filter, env_kwargs)


def cross_evaluate(models: Mapping[str, Model], seeds: int | Iterable[int], *, modes: Iterable[bool] = (True, False),
                   scenario: str = "corridor", n_robots: int | None = 4, channel: ChannelSpec = "default",
                   max_cycles: int | None = None, filter: str | None = None, deterministic: bool = True,
                   torch_threads: int | None = 1, progress: bool = False,
                   trained: Mapping[str, bool | None] | None = None, **env_kwargs: Any) -> list[Record]:
    """Every model of ``{name: path | SB3 model | Policy}`` evaluated in every mode on the same seeds.

    ``modes``: ``True`` = with the shield (``safe_time``, plus ``filter``), ``False`` = the
    bare env (stop on loss). Records are ordered model, mode, seed. ``trained_with_shield``
    comes from a path's ``config.json`` or, for models given as objects, from
    ``trained[name]`` (``None`` if unknown). ``progress``: a bar over the episodes (tqdm).
    """
    if not isinstance(models, Mapping) or not models:
        raise ValueError("models must be a non-empty dict {name: model path | SB3 model | Policy}")
    mode_list = list(modes)
    if not mode_list or any(not isinstance(m, (bool, np.bool_)) for m in mode_list):
        raise ValueError(f"modes must be a non-empty list of True (shield) / False (bare env), got {mode_list!r}")
    seed_list = _as_seeds(seeds)
    known = dict(trained or {})
    unknown = sorted(set(known) - set(models))
    if unknown:
        raise ValueError(f"trained names models that are not evaluated: {unknown}")
    policies: dict[str, tuple[Policy, bool | None]] = {}
    for name, model in models.items():  # every model loads before the first episode
        policy, from_config = _as_policy(name, model, deterministic)
        policies[name] = (policy, from_config if from_config is not None else known.get(name))
    records: list[Record] = []
    with progress_bar(len(models) * len(mode_list) * len(seed_list), "evaluation episodes", "ep", progress) as bar:
        for name, (policy, trained_flag) in policies.items():
            for shield in mode_list:
                with torch_threads_(torch_threads):
                    records += _evaluate_policy(str(name), policy, trained_flag, seed_list, bool(shield), scenario,
                                                n_robots, channel, max_cycles, filter, env_kwargs, bar.update)
    return records


def summarize(records: Iterable[Mapping[str, Any]], by: Iterable[str] = ("model", "evaluated_with_shield"),
              ) -> list[Record]:
    """Per group of ``by`` keys (first-seen order): ``episodes``, then for every metric its
    mean (``metric``) and sample std (``metric_std``), NaNs ignored (NaN if all are NaN)."""
    keys = tuple(by)
    groups: dict[tuple[Any, ...], list[Mapping[str, Any]]] = {}
    for r in records:
        missing = [k for k in keys if k not in r]
        if missing:
            raise ValueError(f"record has no keys {missing} (by={keys})")
        groups.setdefault(tuple(r[k] for k in keys), []).append(r)
    out: list[Record] = []
    for key, rows in groups.items():
        row: Record = dict(zip(keys, key))
        row["episodes"] = len(rows)
        for m in METRIC_KEYS:
            x = np.array([float(r[m]) for r in rows], dtype=float)
            finite = x[~np.isnan(x)]
            row[m] = float(np.mean(finite)) if finite.size else float("nan")
            row[f"{m}_std"] = float(np.std(finite, ddof=1)) if finite.size > 1 else float("nan")
        out.append(row)
    return out


def _encode(value: object) -> object:
    # Strict JSON: NaN -> null, +-inf -> "inf" / "-inf" (read_records restores them).
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if math.isnan(v):
            return None
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return v
    if isinstance(value, np.generic):
        return value.item()
    return value


def write_records(records: Iterable[Mapping[str, Any]], path: str | os.PathLike[str]) -> Path:
    """Write records as CSV (``.csv``) or JSON (``.json``, a list of objects), atomically (an
    earlier file is replaced only by a complete new one); returns the path."""
    p = Path(path)
    rows = [dict(r) for r in records]
    if p.suffix not in (".csv", ".json"):
        raise ValueError(f"path must end in .csv or .json, got {str(path)!r}")
    if p.suffix == ".json":
        return write_text(p, json.dumps([{k: _encode(v) for k, v in r.items()} for r in rows], indent=1,
                                        allow_nan=False) + "\n")
    # CSV: the union of the keys (a record may lack some); None is an empty cell
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with StagedFiles(p.parent) as files, files.path(p.name).open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=keys)
        writer.writeheader()
        for r in rows:
            writer.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in keys})
    return p


def _decode_csv(text: str) -> object:
    if text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def read_records(path: str | os.PathLike[str]) -> list[Record]:
    """Read what :func:`write_records` wrote (numbers, booleans, NaN and inf restored)."""
    p = Path(path)
    if p.suffix == ".json":
        rows = json.loads(p.read_text())
        out: list[Record] = []
        for r in rows:
            row: Record = {}
            for k, v in r.items():
                if v is None and k in METRIC_KEYS:
                    v = float("nan")
                elif v in ("inf", "-inf") and k in METRIC_KEYS:
                    v = float(v)
                row[k] = v
            out.append(row)
        return out
    if p.suffix == ".csv":
        with p.open(newline="") as fh:
            return [{k: _decode_csv(v) for k, v in r.items()} for r in csv.DictReader(fh)]
    raise ValueError(f"path must end in .csv or .json, got {str(path)!r}")
