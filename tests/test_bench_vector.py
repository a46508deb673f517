"""Smoke test of benchmarks/bench_vector.py: its main runs end to end in quick mode (VMAS,
the peer, included: the bench extra installs it), so the benchmark cannot rot. It asserts
the shape of the results, never a speed (speeds belong to the benchmark's own ratios)."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_vector", ROOT / "benchmarks" / "bench_vector.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    yield module
    sys.modules.pop(spec.name, None)


def test_quick_main_measures_every_case_and_the_peer(bench, tmp_path, capsys):
    out = tmp_path / "bench_vector.json"
    result = bench.main(["--quick", "--json", str(out)])
    assert [r["backend"] for r in result["ppo"]] == ["supersuit", "vector", "vector"]
    rows = result["rows"]
    assert [r["case"] for r in rows] == [c.label for c in bench.cases(quick=True)]
    for r in rows:
        assert r["env_steps_per_s"] > 0 and len(r["block_rates"]) == 1
        if r["case"].startswith("corridor"):
            assert r["peer"].startswith("VMAS navigation N=4") and r["ratio"] > 0
    assert sum(r["target"] is not None for r in rows) == 1
    assert result["memory"]["env_steps"] > 0
    assert json.loads(out.read_text())["rows"][0]["case"] == rows[0]["case"]
    table = capsys.readouterr().out
    assert "| VMAS navigation N=4 | 4 |" in table and "memory:" in table


def test_bad_arguments_are_usage_errors(bench):
    for argv in (["--repeats", "0"], ["--scale", "0"], ["--memory-steps", "0"]):
        with pytest.raises(SystemExit) as err:
            bench.main(argv)
        assert err.value.code == 2
