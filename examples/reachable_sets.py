"""Figures of the unicycle's reachable sets (thesis chapter 3) and of erratum E1.

Usage::

    python examples/reachable_sets.py [--out DIR] [--samples N] [--seed S] [--dpi D]

writes, into DIR (default ``out/figures``):

* ``figure9_reachable_sets.png``: the thesis's Figure 9, four panels t = 2, 5, 12, 25
  (normalized units) with the exact boundary of R(t) (Eq 10-12), conv(R(t)), K(t)
  (Proposition 1) and the corrected minimum-area ellipse of Theorem 1 (docs/errata.md E1), and
  the Jaccard distances of Eq 20 and Eq 39 in the titles.
* ``theorem1_erratum_small_t.png``: t = 0.5, 1.0, 1.5, random reachable positions
  (``reachability.sample_reachable``), Theorem 1's ellipse as printed and the corrected
  one; the sampled positions outside the printed ellipse are highlighted and counted in
  each title (none is outside the corrected one, whose count is shown too).

It prints, for each small t, the fraction of samples (the default mixture of
``sample_reachable``, half of it time-optimal families that lie on the boundary, and
generic random controls alone, ``families=False``) and the fraction of the area of R(t)
that lie outside the printed ellipse. ``main(argv)`` returns the written paths.

Version history: v0 (initial).
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from safetime_env import reachability as rs  # noqa: E402

FIG9_TIMES = (2.0, 5.0, 12.0, 25.0)
SMALL_TIMES = (0.5, 1.0, 1.5)


def _closed(poly: np.ndarray) -> np.ndarray:
    return np.vstack((poly, poly[:1]))


def _area_outside(t: float, n: int) -> float:
    """Fraction of the area of R(t) outside the printed ellipse (polygon clipping)."""
    region = rs.boundary(t, n)
    inside = rs.intersect_polygons(region, rs.ellipse_polygon(t, 4 * n, thesis=True))
    return 1.0 - rs.polygon_area(inside) / rs.polygon_area(region)


def figure9(out: Path, n: int, dpi: int) -> Path:
    fig, axes = plt.subplots(2, 2, figsize=(10, 11.5))
    for ax, t in zip(axes.ravel(), FIG9_TIMES):
        region = rs.boundary(t, n)
        hull = rs.convex_hull(t, n)
        kset = rs.k_set(t, n)
        ell = rs.ellipse_polygon(t, 4 * n)
        ax.fill(*region.T, color="0.85", zorder=1)
        ax.plot(*_closed(region).T, color="k", lw=1.4, label=r"$\mathcal{R}(t)$ (Eq 10-12)", zorder=4)
        ax.plot(*_closed(hull).T, color="tab:green", lw=1.6, ls="--", label=r"conv$(\mathcal{R}(t))$", zorder=3)
        ax.plot(*_closed(kset).T, color="tab:orange", lw=1.4, ls="-.", label=r"$\mathcal{K}(t)$ (Prop. 1)", zorder=3)
        ax.plot(*_closed(ell).T, color="tab:blue", lw=1.4, label=r"ellipse $\xi(\mathcal{K}(t))$ (Thm 1, corrected)",
                zorder=2)
        a, b = rs.ellipse_axes(t)
        ax.set_title(f"t = {t:g}:  $d_J$(conv R, K) = {float(rs.jaccard_conv_k(t)):.4f},  "
                     f"$d_J$(K, $\\xi$) = {float(rs.jaccard_k_ellipse(t)):.4f}", fontsize=9)
        lim = 1.08 * max(float(a), float(b))
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-1.45 * lim, lim)  # room for the legend below the sets
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        ax.set_xlabel("x (normalized, heading)")
        ax.set_ylabel("y (normalized)")
        ax.legend(loc="lower center", fontsize=7.5, framealpha=0.9)
    fig.suptitle("Reachable set, its hull, K(t) and the minimum-area ellipse (thesis Figure 9)")
    fig.tight_layout()
    path = out / "figure9_reachable_sets.png"
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def figure_small_t(out: Path, n: int, samples: int, rng: np.random.Generator,
                   dpi: int) -> tuple[Path, list[tuple[float, int, int, float, int, int]]]:
    fig, axes = plt.subplots(1, len(SMALL_TIMES), figsize=(5.2 * len(SMALL_TIMES), 5.4))
    stats = []
    for ax, t in zip(np.atleast_1d(axes), SMALL_TIMES):
        pts = rs.sample_reachable(rng, t, samples)
        out_printed = ~rs.in_reachable_set(pts, t, thesis=True)
        generic = rs.sample_reachable(rng, t, samples, families=False)
        out_generic = int(np.count_nonzero(~rs.in_reachable_set(generic, t, thesis=True)))
        out_corrected = ~rs.in_reachable_set(pts, t, inflate=1e-12 * t)  # rounding only
        area_frac = _area_outside(t, n)
        stats.append((t, int(out_printed.sum()), samples, area_frac, int(out_corrected.sum()), out_generic))
        region = rs.boundary(t, n)
        ax.fill(*region.T, color="0.9", zorder=0)
        ax.plot(*_closed(region).T, color="k", lw=1.0, label=r"$\mathcal{R}(t)$ boundary", zorder=3)
        ax.scatter(*pts[~out_printed].T, s=2, color="0.45", lw=0, label="sampled reachable", zorder=1)
        ax.scatter(*pts[out_printed].T, s=5, color="tab:red", lw=0,
                   label="outside printed Thm 1", zorder=5)
        ax.plot(*_closed(rs.ellipse_polygon(t, 4 * n, thesis=True)).T, color="tab:red", lw=1.6, ls="--",
                label=r"Thm 1 as printed ($B = 1/\alpha^2$)", zorder=4)
        ax.plot(*_closed(rs.ellipse_polygon(t, 4 * n)).T, color="tab:blue", lw=1.6,
                label=r"Thm 1 corrected ($B = 1/(2\alpha^2)$)", zorder=4)
        ang = np.linspace(0, 2 * np.pi, 400)
        ax.plot(t * np.cos(ang), t * np.sin(ang), color="tab:purple", lw=1.0, ls=":",
                label=r"disc $|p| \leq t$ (E5)", zorder=2)
        a, b = rs.ellipse_axes(t)
        ax.set_xlim(-1.08 * float(a), 1.08 * float(a))
        ax.set_ylim(-2.0 * float(b), 1.3 * float(b))  # room for the legend
        ax.grid(alpha=0.3)
        ax.set_xlabel("x (normalized, heading)")
        ax.set_ylabel("y (normalized; axes not to scale)")
        ax.set_title(f"t = {t:g}: {int(out_printed.sum())}/{samples} samples "
                     f"({100.0 * out_printed.mean():.1f}%) outside printed\n"
                     f"(generic controls alone: {100.0 * out_generic / samples:.1f}%), "
                     f"{int(out_corrected.sum())} outside corrected;\n"
                     f"{100.0 * area_frac:.1f}% of the area of R(t) outside printed", fontsize=9)
        ax.legend(loc="lower center", fontsize=7, ncol=2, framealpha=0.9)
    fig.suptitle("Theorem 1 erratum E1: the printed ellipse misses reachable positions")
    fig.tight_layout()
    path = out / "theorem1_erratum_small_t.png"
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path, stats


def main(argv: Sequence[str] | None = None) -> list[str]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default=os.path.join("out", "figures"), help="output directory")
    parser.add_argument("--samples", type=int, default=6000, help="sampled positions per small-t panel")
    parser.add_argument("--seed", type=int, default=0, help="seed of the sampler's Generator")
    parser.add_argument("--dpi", type=int, default=150)
    parser.add_argument("--resolution", type=int, default=300, help="points per boundary curve")
    args = parser.parse_args(argv)
    if args.samples < 1 or args.dpi < 10 or args.resolution < 3:
        parser.error("--samples >= 1, --dpi >= 10 and --resolution >= 3 are required")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    paths = [figure9(out, args.resolution, args.dpi)]
    path, stats = figure_small_t(out, args.resolution, args.samples, rng, args.dpi)
    paths.append(path)
    for t, k, n, area_frac, k_corr, k_gen in stats:
        print(f"t = {t:4.2f}: outside the printed ellipse: {k}/{n} = {k / n:.2%} of the samples "
              f"(generic controls alone: {k_gen / n:.2%}), {area_frac:.2%} of the area of R(t); "
              f"{k_corr} samples outside the corrected one")
    for p in paths:
        print(p)
    return [str(p) for p in paths]


if __name__ == "__main__":
    main(sys.argv[1:])
