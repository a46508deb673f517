"""The ablation's figures: key metrics against the mean packet loss, one figure per policy.

Written by ``safetime ablate`` (through :func:`safetime_env.ablation.write_outputs`) as
``ablation_<policy>.png``, from the per-episode records of the grid and of its loss
sweep (:func:`safetime_env.ablation.figure_tasks`): the Gilbert-Elliott episodes at bursts
of :data:`~safetime_env.ablation.FIGURE_BURST` packets, one point per mean loss rate.

=================  ==========================================================================
encoding           meaning
=================  ==========================================================================
colour + marker    the fallback (the same in every figure: :data:`FALLBACK_STYLE`)
line style         the filter: solid ``none``, dashed ``cbf`` (barrier certificates)
point, bar         mean over the seeds, bar = +-1 standard deviation over the seeds; the
                   series are drawn side by side (a small x offset each) so that equal
                   values do not hide each other
legend             outside the axes, right; the caption under the panels names the seeds,
                   the channel and the fallbacks whose two filters gave identical numbers
=================  ==========================================================================

Matplotlib's object API (:class:`matplotlib.figure.Figure`), so no pyplot state and no
backend choice is imposed on the caller; matplotlib is imported when a figure is drawn.

Face layer. Imports :mod:`safetime_env.grid` (the sweep's burst), :mod:`safetime_env.outputs`
and :mod:`safetime_env.report`; imported by :mod:`safetime_env.ablation`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .grid import FIGURE_BURST
from .outputs import replacing
from .report import fallback_label

if TYPE_CHECKING:
    from matplotlib.figure import Figure
    from matplotlib.typing import LineStyleType

__all__ = ["FALLBACK_STYLE", "FILTER_STYLE", "POLICY_METRICS", "ablation_figure", "plot_ablation", "series"]

#: colour (Okabe-Ito, readable by colour-blind readers) and marker of each fallback
FALLBACK_STYLE = {
    "stop": ("#0072B2", "s"),
    "0.5": ("#E69F00", "^"),
    "hold": ("#D55E00", "v"),
    "thesis": ("#CC79A7", "D"),
    "safe_time": ("#009E73", "o"),
    "safe_time+plan": ("#000000", "*"),
    "safe_time+plan+sent": ("#56B4E9", "P"),
}
_EXTRA_STYLES = [("#F0E442", "X"), ("#999999", "h"), ("#882255", "d")]
FILTER_STYLE: dict[str, LineStyleType] = {"none": "-", "cbf": "--"}
_OTHER_FILTER: LineStyleType = ":"

_COUNTS = ("collisions", "wall_collisions", "collisions_open_loop")

#: per policy: (metric, axis label); "contacts" = robot-robot + robot-wall per episode
POLICY_METRICS = {
    "patrol": [("waypoints_per_robot_minute", "patrol progress\n(waypoints / robot-minute)"),
               ("stops_per_robot_minute", "stop-and-go events / robot-minute"),
               ("collisions_open_loop", "contacts while open-loop / episode"),
               ("moving_outage_fraction", "fraction of outage time moving")],
    "random": [("contacts", "contacts (robot + wall) / episode"),
               ("collisions_open_loop", "contacts while open-loop / episode"),
               ("stops_per_robot_minute", "stop-and-go events / robot-minute"),
               ("moving_outage_fraction", "fraction of outage time moving")],
}
_POLICY_TITLE = {"patrol": "patrol controller", "random": "random policy (smoothed)", "model": "trained model"}


def _style(fallback: str, k: int) -> tuple[str, str]:
    return FALLBACK_STYLE.get(fallback, _EXTRA_STYLES[k % len(_EXTRA_STYLES)])


def _value(record: Mapping[str, Any], metric: str) -> float:
    if metric == "contacts":
        return float(record["collisions"] + record["wall_collisions"])
    v = record[metric]
    return float("nan") if v is None else float(v)


def series(records: Sequence[Mapping[str, Any]], policy: str, metric: str,
           burst: float) -> dict[tuple[str, str], dict[str, np.ndarray]]:
    """``{(fallback, filter): {"loss": (L,), "mean": (L,), "std": (L,), "seeds": (L,)}}``
    over the Gilbert-Elliott records of ``policy`` at ``burst``; NaN values (a metric
    undefined in an episode, e.g. no outage) are left out of that point's statistics."""
    groups: dict[tuple[str, str], dict[float, list[float]]] = {}
    for r in records:
        if r["policy"] != policy or not str(r["dropout"]).startswith("ge_") or r["nominal_burst"] != burst:
            continue
        groups.setdefault((r["fallback"], r["filter"]), {}).setdefault(float(r["nominal_loss"]), []).append(
            _value(r, metric))
    out: dict[tuple[str, str], dict[str, np.ndarray]] = {}
    for key, by_loss in groups.items():
        losses = sorted(by_loss)
        vals = [np.asarray([v for v in by_loss[x] if not math.isnan(v)]) for x in losses]
        out[key] = {
            "loss": np.asarray(losses),
            "mean": np.asarray([v.mean() if v.size else np.nan for v in vals]),
            "std": np.asarray([v.std() if v.size else np.nan for v in vals]),
            "seeds": np.asarray([len(by_loss[x]) for x in losses]),
        }
    return out


def _order(keys: Iterable[tuple[str, str]]) -> tuple[list[str], list[str]]:
    known = list(FALLBACK_STYLE)
    fallbacks = sorted({k[0] for k in keys}, key=lambda f: (known.index(f) if f in known else len(known), f))
    filters = sorted({k[1] for k in keys}, key=lambda f: (list(FILTER_STYLE).index(f) if f in FILTER_STYLE else 9, f))
    return fallbacks, filters


def plot_ablation(records: Sequence[Mapping[str, Any]], out_dir: str | os.PathLike[str], *,
                  burst: float | None = None, dpi: int = 110) -> dict[str, Path]:
    """Write ``ablation_<policy>.png`` (:func:`ablation_figure`) for every policy in
    ``records`` that has a figure; returns ``{"plot_<policy>": path}``. An existing file
    is replaced only once the new one is written."""
    out = Path(out_dir)
    paths: dict[str, Path] = {}
    for policy in sorted({r["policy"] for r in records}):
        fig = ablation_figure(records, policy, burst=burst)
        if fig is None:
            continue
        path = out / f"ablation_{policy}.png"
        with replacing(path) as tmp:
            fig.savefig(tmp, dpi=dpi, format="png")
        paths[f"plot_{policy}"] = path
    return paths


def ablation_figure(records: Sequence[Mapping[str, Any]], policy: str, *,
                    burst: float | None = None) -> Figure | None:
    """The :class:`matplotlib.figure.Figure` of ``policy``: the metrics of
    :data:`POLICY_METRICS` against the mean loss, over the Gilbert-Elliott records at
    ``burst`` packets (default :data:`~safetime_env.ablation.FIGURE_BURST`); None when
    fewer than two loss levels are there (a line needs two points)."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    burst = FIGURE_BURST if burst is None else float(burst)
    metrics = POLICY_METRICS.get(policy, POLICY_METRICS["random"])
    data = {m: series(records, policy, m, burst) for m, _ in metrics}
    keys = sorted({k for d in data.values() for k in d})
    losses = sorted({x for d in data.values() for s in d.values() for x in s["loss"]})
    if len(losses) < 2:
        return None
    fallbacks, filters = _order(keys)
    step = min(np.diff(losses))
    width = 0.5 * step  # the side-by-side spread of the series at one loss level
    order = [(fb, flt) for fb in fallbacks for flt in filters]
    offsets = {key: (k - (len(order) - 1) / 2) * width / len(order) for k, key in enumerate(order)}

    fig = Figure(figsize=(13.0, 7.6), layout="constrained")
    axes = fig.subplots(2, 2).ravel()
    for ax, (metric, label) in zip(axes, metrics):
        for k, fb in enumerate(fallbacks):
            colour, marker = _style(fb, k)
            for flt in filters:
                s = data[metric].get((fb, flt))
                if s is None:
                    continue
                style = FILTER_STYLE.get(flt, _OTHER_FILTER)
                ax.errorbar(s["loss"] + offsets[(fb, flt)], s["mean"], yerr=s["std"], color=colour,
                            marker=marker, markersize=5, linestyle=style, linewidth=1.4, capsize=2,
                            elinewidth=0.8, markerfacecolor="white" if style != "-" else colour,
                            label=f"{fallback_label(fb)}, filter {flt}")
        ax.set_title(label, fontsize=10)
        ax.set_xticks(losses)
        ax.set_xticklabels([f"{x:.0%}" for x in losses])
        ax.set_xlabel(f"mean packet loss (Gilbert-Elliott, bursts of {burst:g} packets)", fontsize=9)
        ax.grid(alpha=0.3)
        if metric.endswith("fraction"):
            ax.set_ylim(-0.05, 1.05)
        else:
            ax.set_ylim(bottom=min(0.0, ax.get_ylim()[0]))

    # One legend, outside the axes: the fallbacks (colour, marker), then the filters
    # (line style; hollow markers for cbf).
    handles = [Line2D([], [], color=_style(fb, k)[0], marker=_style(fb, k)[1], linestyle="-",
                      label=fallback_label(fb)) for k, fb in enumerate(fallbacks)]
    handles += [Line2D([], [], color="0.3", linestyle=FILTER_STYLE.get(flt, _OTHER_FILTER), marker="o",
                       markerfacecolor="white" if FILTER_STYLE.get(flt, _OTHER_FILTER) != "-" else "0.3",
                       label=f"filter {flt}") for flt in filters]
    fig.legend(handles=handles, title="fallback, filter", loc="outside right upper", fontsize=9)

    seeds = sorted({int(n) for d in data.values() for s in d.values() for n in s["seeds"]})
    same = [fb for fb in fallbacks if len(filters) > 1 and all(
        _identical([data[m].get((fb, flt)) for flt in filters]) for m, _ in metrics)]
    caption = (f"mean over {'/'.join(map(str, seeds))} seeds per point, bars: +-1 standard deviation over "
               f"the seeds; series side by side at each loss level")
    if same:
        caption += (f"\nno difference between the filters for: {', '.join(map(fallback_label, same))} (identical "
                    f"numbers in every panel)")
    fig.suptitle(f"safety-shield ablation, {_POLICY_TITLE.get(policy, policy)}", fontsize=12)
    fig.supxlabel(caption, fontsize=9)
    return fig


def _identical(group: Sequence[Mapping[str, np.ndarray] | None]) -> bool:
    """The series in ``group`` (dicts of :func:`series`, or None) all exist and agree."""
    present = [s for s in group if s is not None]
    if len(present) < len(group):
        return False
    first = present[0]
    return all(np.array_equal(s["loss"], first["loss"]) and np.allclose(s["mean"], first["mean"], equal_nan=True)
               and np.allclose(s["std"], first["std"], equal_nan=True) for s in present[1:])
