"""The safe-time scaling study (thesis section 4.5.2, Figure 13, and up to N = 10,000).

Median wall time of one :func:`~safetime_env.safetime.safe_times` call of the certified
kernel and of the thesis's method (Def 17 as printed), their ratio, and how often the
thesis's safe time is later than the certified one ("unsafe"; with the robots' radius,
E1 + E2 + E3, and with radius 0, E1 + E2 only). ``safetime bench`` and
``benchmarks/bench_safetime.py`` print it.

======================  ===================================================================
scenes                  GRITSBot numbers of section 4.6: v_max 0.254 m/s, w_max 2 pi rad/s,
                        L = 2 s, radius 0.05 m; poses uniform in a square (no two robots in
                        contact), headings uniform, commands uniform in the limits
Figure 13 sweep         N = 1, 6, ..., 86 in a fixed box of side sqrt(86 / 2) = 6.56 m
fixed density           N = 100, 1,000, 10,000 at 2 robots/m^2 (side sqrt(N / 2))
======================  ===================================================================

Face layer. Imports :mod:`safetime_env.progress` and :mod:`safetime_env.report` of the face
(and the kernel, :mod:`safetime_env.safetime`); imported by the CLI and the benchmarks.

Version history: v0 (initial); v1: ``max_n`` (an integer >= 1) bounds every case, ``progress``.
"""

from __future__ import annotations

import functools
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from ._checks import as_int
from .progress import progress_bar
from .report import markdown_table
from .safetime import BACKENDS, default_backend, safe_times

__all__ = ["V_MAX", "W_MAX", "HORIZON", "RADIUS", "DENSITY", "random_scene", "run_case", "run_scaling",
           "format_scaling_table", "plot_scaling", "median_time"]

V_MAX = 0.254
W_MAX = 2.0 * np.pi
HORIZON = 2.0
RADIUS = 0.05
DENSITY = 2.0
FIG13_SIDE = float(np.sqrt(86 / DENSITY))
THESIS_MAX_N = 1000


def random_scene(rng: np.random.Generator, n: int, side: float,
                 radius: float = RADIUS) -> tuple[np.ndarray, np.ndarray]:
    """Poses uniform in ``[0, side]^2`` with no two centres closer than ``2 radius``
    (conflicting robots are redrawn), headings and commands uniform."""
    xy = rng.uniform(0.0, side, (n, 2))
    for _ in range(1000):
        if n < 2:
            break
        pairs = cKDTree(xy).query_pairs(2.0 * radius, output_type="ndarray")
        if pairs.size == 0:
            break
        redo = np.unique(pairs[:, 1])
        xy[redo] = rng.uniform(0.0, side, (redo.size, 2))
    poses = np.column_stack((xy, rng.uniform(-np.pi, np.pi, n)))
    commands = np.column_stack((rng.uniform(-V_MAX, V_MAX, n), rng.uniform(-W_MAX, W_MAX, n)))
    return poses, commands


def median_time(fn: Callable[[], object], reps: int) -> float:
    """Median wall time of ``reps`` calls of ``fn`` (s)."""
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def run_case(rng: np.random.Generator, n: int, side: float, scenes: int, reps: int,
             thesis: bool) -> dict[str, Any]:
    """Median times (s) of the certified kernel (each available backend) and of the thesis
    method, and the unsafe fractions, over ``scenes`` scenes."""
    kw: dict[str, Any] = dict(v_max=V_MAX, w_max=W_MAX, horizon=HORIZON)
    backends = [b for b in BACKENDS if b == "numpy" or default_backend() == b]
    t_cert: dict[str, list[float]] = {b: [] for b in backends}
    t_th: list[float] = []
    unsafe: list[float] = []
    unsafe0: list[float] = []
    for _ in range(scenes):
        poses, commands = random_scene(rng, n, side)
        cert = safe_times(poses, commands, radius=RADIUS, **kw)
        for b in backends:
            safe_times(poses, commands, radius=RADIUS, backend=b, **kw)  # warm (compiles once)
            t_cert[b].append(median_time(functools.partial(safe_times, poses, commands, radius=RADIUS, backend=b,
                                                          **kw), reps))
        if thesis:
            th = safe_times(poses, commands, radius=RADIUS, method="thesis", **kw)
            cert0 = safe_times(poses, commands, radius=0.0, **kw)
            t_th.append(median_time(functools.partial(safe_times, poses, commands, radius=RADIUS, method="thesis",
                                                     **kw), max(1, reps // 4)))
            unsafe.append(float(np.mean(th > cert + 1e-9)))
            unsafe0.append(float(np.mean(th > cert0 + 1e-9)))
    row: dict[str, Any] = {"n": n, "side": side, "backend": default_backend(),
           "cert": float(np.median(t_cert[default_backend()])),
           "cert_numpy": float(np.median(t_cert["numpy"]))}
    if thesis:
        row.update(thesis=float(np.median(t_th)), unsafe=float(np.mean(unsafe)), unsafe0=float(np.mean(unsafe0)))
    return row


def run_scaling(quick: bool = False, max_n: int = 10_000, seed: int = 0,
                progress: bool = False) -> list[dict[str, Any]]:
    """All cases of the study with at most ``max_n`` robots; ``quick`` is a test-sized run
    (its times mean little); ``progress``: a bar over the cases (tqdm)."""
    max_n = as_int("max_n", max_n, 1)
    seed = as_int("seed", seed, 0)
    rng = np.random.default_rng(seed)
    fig13: tuple[int, ...]
    dense: tuple[int, ...]
    if quick:
        fig13, dense, scenes, reps = (1, 6, 16), (100, 1000), 1, 3
    else:
        fig13, dense, scenes, reps = tuple(range(1, 87, 5)), (100, 1000, 10000), 3, 21
    cases = [(n, FIG13_SIDE, f"Fig13 box {FIG13_SIDE:.2f} m") for n in fig13 if n <= max_n]
    cases += [(n, float(np.sqrt(n / DENSITY)), f"{DENSITY:g}/m^2, {np.sqrt(n / DENSITY):.1f} m")
              for n in dense if n <= max_n]
    rows = []
    with progress_bar(len(cases), "scaling cases", "case", progress) as bar:
        for n, side, label in cases:
            row = run_case(rng, n, side, scenes, reps if n < 10000 else max(3, reps // 4), n <= THESIS_MAX_N)
            row["label"] = label
            rows.append(row)
            bar.update(1)
    return rows


def format_scaling_table(rows: list[dict[str, Any]]) -> str:
    """The study's Markdown table, the t(1000) / t(100) ratios and what "unsafe" means."""
    backend = rows[0]["backend"] if rows else "numpy"
    cells = []
    for r in rows:
        head = [str(r["n"]), r["label"], f"{r['cert'] * 1e3:.3f}", f"{r['cert_numpy'] * 1e3:.3f}"]
        if "thesis" in r:
            cells.append([*head, f"{r['thesis'] * 1e3:.2f}", f"{r['thesis'] / r['cert']:.1f}",
                          f"{r['thesis'] / r['cert_numpy']:.1f}", f"{r['unsafe']:.1%}", f"{r['unsafe0']:.1%}"])
        else:
            cells.append([*head, "skipped", "", "", "", ""])
    lines = [markdown_table(["N", "scene", f"certified ms ({backend})", "certified ms (NumPy)", "thesis ms",
                             "thesis / certified", "thesis / certified NumPy", "unsafe", "unsafe (r = 0)"], cells)]
    by_n = {r["n"]: r for r in rows if "Fig13" not in r["label"]}
    if 100 in by_n and 1000 in by_n:
        lines.append(f"\nt(1000) / t(100) = {by_n[1000]['cert'] / by_n[100]['cert']:.2f} ({backend}), "
                     f"{by_n[1000]['cert_numpy'] / by_n[100]['cert_numpy']:.2f} (NumPy); linear scaling: 10")
    lines.append("unsafe = fraction of robots whose thesis safe time is later than the certified one; "
                 "the thesis method is NumPy-vectorized (lock-step pairs, batched Armijo trials)")
    return "\n".join(lines)


def plot_scaling(rows: list[dict[str, Any]], path: str | os.PathLike[str]) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    fig13 = [r for r in rows if "Fig13" in r["label"]]
    for ax, subset, title in ((axes[0], fig13, "Figure 13 sweep (fixed box)"),
                              (axes[1], rows, "all cases (fixed density above N = 86)")):
        n = [r["n"] for r in subset]
        ax.plot(n, [r["cert"] * 1e3 for r in subset], "o-", label=f"certified kernel ({subset[0]['backend']})")
        if subset[0]["backend"] != "numpy":
            ax.plot(n, [r["cert_numpy"] * 1e3 for r in subset], "^-", label="certified kernel (NumPy)")
        th = [(r["n"], r["thesis"] * 1e3) for r in subset if "thesis" in r]
        if th:
            ax.plot(*zip(*th), "s--", label="thesis method (Def 17)")
        ax.set_xlabel("robots N")
        ax.set_ylabel("ms per call")
        ax.set_title(title)
        ax.grid(alpha=0.3)
        if subset is rows:
            ax.set_xscale("log")
            ax.set_yscale("log")
        ax.legend()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)
    return str(path)
