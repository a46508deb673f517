"""Smoke test of benchmarks/bench_shield.py: its main runs end to end in quick mode and
measures every case and the peer. It asserts the shape of the results, never a speed
(speeds belong to the benchmark's own ratios, measured on one machine in one run)."""

from __future__ import annotations

import math

from scripts import script


def test_quick_main_measures_every_case_and_the_peer(capsys):
    with script("benchmarks/bench_shield.py") as bench:
        rows = bench.main(["--quick"])
    out = capsys.readouterr().out
    cases = [r["case"] for r in rows]
    assert cases == ["corridor N=4", "arena N=20", "arena N=100", "patrol N=20"]
    for r in rows[:3]:
        for key in ("bare", "shield", "shield+cbf"):
            assert math.isfinite(r[key]) and r[key] > 0
        # the wrapper's own time is measured (outside the inner step) and is positive (no bound:
        # a speed, which belongs to the benchmark; a loaded machine took it past 100 %)
        assert 0 < r["shield own"] and 0 < r["shield+cbf own"]
    assert rows[3]["steps_per_s"] > 0 and rows[3]["robotarium"] > 0  # the peer is installed (bench extra)
    assert set(rows[3]["solvers"]) == {"compiled (numba), active set", "NumPy, active set", "NumPy, OSQP"}
    assert "safe-time kernel backend: numba" in out
    assert "target: shield adds <= 30 % at N = 4" in out and "Robotarium" in out
