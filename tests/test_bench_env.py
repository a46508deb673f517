"""Smoke test of benchmarks/bench_env.py: its main runs end to end in quick mode, so the
benchmark cannot rot. It asserts the shape of the results and of the table, never a speed
(the machine is shared; speeds belong to the benchmark's own ratios)."""

from __future__ import annotations

import json
import math

import pytest

from scripts import script


@pytest.fixture(scope="module")
def bench():
    with script("benchmarks/bench_env.py") as module:
        yield module


@pytest.fixture(scope="module")
def quick_run(bench, tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "bench_env.json"
    result = bench.main(["--quick", "--json", str(out)])
    return result, out


def test_quick_main_measures_every_scenario_and_its_peer(bench, quick_run):
    result, _ = quick_run
    rows = result["rows"]
    assert [(r["scenario"], r["n"]) for r in rows] == [(c.label, c.n) for c in bench.CASES]
    assert [(r["scenario"], r["n"]) for r in rows] == [
        ("patrol corridor", 4), ("patrol arena", 20), ("patrol arena", 100),
        ("patrol arena", 1000), ("simple_spread", 3), ("simple_spread", 20)]
    for row in rows:
        assert row["steps_per_block"] == 3  # --quick
        assert len(row["block_rates"]) == 1  # one block in --quick
        assert math.isfinite(row["steps_per_s"]) and row["steps_per_s"] > 0
    targets = {(r["scenario"], r["n"]): (r["peer"], r["target"]) for r in rows if r["peer"]}
    assert targets == {("patrol corridor", 4): ("simple_spread N=3", 1.0),
                       ("patrol arena", 20): ("simple_spread N=20", 10.0)}
    by_name = {f"{r['scenario']} N={r['n']}": r for r in rows}
    for row in rows:
        if row["peer"] is None:
            assert row["ratio"] is None and row["passed"] is None
        else:
            # The ratio is the paired ratio of the blocks (one block here).
            peer = by_name[row["peer"]]
            assert row["ratio"] == pytest.approx(row["block_rates"][0] / peer["block_rates"][0])
            assert row["passed"] == (row["ratio"] >= row["target"])
    assert result["config"]["quick"] is True and result["config"]["repeats"] == 1


def test_quick_main_prints_the_table_and_writes_json(bench, quick_run):
    result, path = quick_run
    assert json.loads(path.read_text()) == json.loads(json.dumps(result))
    table = bench.format_table(result["rows"])
    lines = table.splitlines()
    assert lines[0].split() == ["scenario", "N", "steps/s", "ratio", "vs", "peer", "target", "result"]
    assert len(lines) == 2 + len(result["rows"])
    corridor = next(ln for ln in lines if ln.startswith("patrol corridor"))
    assert "(ss N=3)" in corridor and ">= 1" in corridor and corridor.split()[-1] in ("PASS", "FAIL")
    assert lines[-1].split()[-3:] == ["-", "-", "-"]  # simple_spread N=20 has no peer


def test_bad_arguments_are_value_errors(bench):
    with pytest.raises(ValueError, match="kind"):
        bench.Case("x", "gym", "corridor", 4, 10)
    with pytest.raises(ValueError, match="steps"):
        bench.Case("x", "patrol", "corridor", 4, 0)
    with pytest.raises(ValueError, match="repeats"):
        bench.run(repeats=0)
    lonely = (bench.Case("patrol corridor", "patrol", "corridor", 4, 2, peer="simple_spread N=3",
                         target=1.0),)
    with pytest.raises(ValueError, match="peer"):
        bench.run(cases=lonely, quick=True)
