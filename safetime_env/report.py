"""How results read: Markdown tables, CSV rows, JSON values and fallback labels.

The one definition of each format that the commands, the benchmarks and the examples
print or write, so that every table of the package looks the same and every JSON file
converts the same values. Where a file goes and how it replaces an earlier one is
:mod:`safetime_env.outputs`; this module only says what is in it.

========================  ======================================================================
name                      what
========================  ======================================================================
``markdown_table``        ``(headers, rows)`` -> a GitHub Markdown table; cells are the
                          caller's strings (formatting numbers is the caller's business)
``write_csv``             rows (dicts with the same keys) -> a CSV file with a header
``json_default``          the ``default=`` of ``json.dump``: paths, NumPy scalars, and the
                          repr of anything else (e.g. a torch class in PPO's arguments)
``fallback_label``        a shield fallback as people read it: ``0.5`` -> ``"timeout 0.5 s"``
========================  ======================================================================

Version history: v0 (the package's table writers, JSON defaults and labels, merged).
"""

from __future__ import annotations

import csv
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["fallback_label", "json_default", "markdown_table", "write_csv"]


def markdown_table(headers: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    """``| a | b |``, ``|---|---|`` and one line per row (no trailing newline). An empty
    cell is ``| |``. Every row must have one cell per header (a ValueError otherwise)."""
    width = len(headers)

    def line(cells: Sequence[str]) -> str:
        return "|" + "|".join(f" {c} " if c else " " for c in cells) + "|"

    lines = [line(headers), "|" + "---|" * width]
    for k, row in enumerate(rows):
        if len(row) != width:
            raise ValueError(f"rows[{k}] has {len(row)} cells for {width} headers")
        lines.append(line(row))
    return "\n".join(lines)


def write_csv(rows: Sequence[Mapping[str, Any]], path: str | os.PathLike[str]) -> Path:
    """Write ``rows`` to ``path`` as CSV, the first row's keys as the header (in order)."""
    p = Path(path)
    with open(p, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return p


def json_default(obj: object) -> Any:
    """For ``json.dump(..., default=json_default)``: a path -> ``str``, a NumPy scalar ->
    the Python scalar; anything else -> its ``repr`` (e.g. a torch activation class in
    PPO's ``policy_kwargs``: a record of a run is written whole rather than lost over one
    value JSON cannot hold)."""
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if isinstance(obj, np.generic):
        return obj.item()
    return repr(obj)


def fallback_label(fallback: str | float) -> str:
    """A fallback as a reader wants it: a timeout (a number, or its text as in the
    ablation's records) -> ``"timeout 0.5 s"``; a name (``stop``, ``safe_time``) as it is."""
    if isinstance(fallback, str):
        try:
            seconds = float(fallback)
        except ValueError:
            return fallback
    else:
        seconds = float(fallback)
    return f"timeout {seconds:g} s"
