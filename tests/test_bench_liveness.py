"""Smoke test of benchmarks/bench_liveness.py: its main runs end to end in quick mode and
fills every table. It asserts the shape of the results, never a speed or a rate (those
belong to the benchmark's own runs)."""

from __future__ import annotations

import math

from scripts import script


def test_quick_main_fills_every_table(capsys):
    with script("benchmarks/bench_liveness.py") as bench:
        out = bench.main(["--quick"])
    printed = capsys.readouterr().out
    assert len(out["patrol"]) == 6 and {r["patrol"] for r in out["patrol"]} == set(bench.CONTROLLERS)
    assert all(r["contacts"] == 0 and r["waypoints"] >= 0 for r in out["patrol"])
    assert len(out["composition"]) == 2 and all(math.isfinite(r["mean safe time"]) for r in out["composition"])
    assert [r["implementation"] for r in out["filter"]] == ["compiled (numba)", "NumPy"]
    assert all(r["ms"] > 0 for r in out["filter"])
    assert "keeping the filter's set would cut the mean safe time by" in printed
