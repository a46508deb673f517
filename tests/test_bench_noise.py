"""Smoke test of benchmarks/bench_noise.py: its main runs end to end in quick mode and
fills its table. It asserts the shape of the results, never a rate (those belong to the
benchmark's own runs), and that nothing touched."""

from __future__ import annotations

from scripts import script


def test_quick_main_fills_the_table(capsys):
    with script("benchmarks/bench_noise.py") as bench:
        out = bench.main(["--quick"])
    printed = capsys.readouterr().out
    assert [r["margin"] for r in out["rows"]] == list(bench.MARGINS) * 2
    assert all(r["contacts"] == 0 and r["waypoints"] >= 0 for r in out["rows"])
    assert "| testbed (4) | 0.02 |" in printed
