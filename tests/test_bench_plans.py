"""Smoke test of benchmarks/bench_plans.py: its main runs end to end in quick mode and fills
every row, and its moving bound is the closed form of geometric bursts. It asserts shapes
and the bound's arithmetic, never a rate (those belong to the benchmark's own runs)."""

from __future__ import annotations

import math

import numpy as np

from scripts import script


def test_moving_bound_is_the_mean_of_min_L_and_the_burst():
    with script("benchmarks/bench_plans.py") as bench:
        rng = np.random.default_rng(0)
        bursts = rng.geometric(1.0 / 25.0, 400_000) * 0.2  # periods of 0.2 s, mean 25
        empirical = np.minimum(4.0, bursts).mean() / bursts.mean()
        assert abs(bench.moving_bound(4.0, 25.0, 0.2) - empirical) < 3e-3
        assert math.isclose(bench.moving_bound(4.0, 25.0, 0.2), 0.558, abs_tol=1e-3)
        assert math.isclose(bench.moving_bound(1e9, 10.0, 0.2), 1.0)


def test_quick_main_fills_every_row(capsys):
    with script("benchmarks/bench_plans.py") as bench:
        rows = bench.main(["--quick", "--workers", "1"])
    printed = capsys.readouterr().out
    grid, limits, arena, costs = rows[:-15], rows[-15:-12], rows[-12:-6], rows[-6:]
    assert len(grid) == 2 * (1 + 2 * len(bench.HORIZONS) + len(bench.SENT_HORIZONS)) + 1
    assert {r["fallback"] for r in grid} == {"stop", "safe_time", "safe_time+plan", "safe_time+plan+sent"}
    assert all(r["contacts"] == 0 for r in grid)
    for r in limits:
        assert math.isclose(r["limited by L"] + r["by a wall"] + r["by a robot"], 1.0, abs_tol=2e-3)
    assert "bound on moving" in printed
    assert all(r["contacts"] == 0 for r in arena) and len({r["fallback"] for r in arena}) == 2
    assert all(r["shield ms / step"] > 0 for r in costs) and costs[0]["vs safe_time+plan"] == "1.00x"
