"""The ``safetime`` command and the examples, at small size, so that they cannot rot."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from safetime_env.ablation import FIGURE_LOSSES, METRICS
from safetime_env.figures import series
from safetime_env.render import PURPLE
from safetime_env.cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_module_entry_point_and_console_script():
    out = subprocess.run([sys.executable, "-m", "safetime_env", "--help"], capture_output=True, text=True, check=True)
    for command in ("demo", "ablate", "bench", "train", "evaluate"):
        assert command in out.stdout
    script = Path(sys.executable).with_name("safetime")
    assert script.exists(), "the console script 'safetime' is installed with the package"


def test_demo_writes_a_gif_with_the_overlays_and_a_summary(tmp_path, capsys):
    assert main(["demo", "--steps", "25", "--out", str(tmp_path), "--quiet", "--compare", "stop"]) == 0
    frames = iio.imread(tmp_path / "demo.gif", index=None)
    assert frames.ndim == 4 and frames.shape[0] >= 2 and frames.shape[-1] in (3, 4)
    # Robots are drawn green (linked), the waypoints purple (never a link-state colour).
    rgb = frames[..., :3].reshape(-1, 3).astype(int)
    assert np.any((rgb[:, 1] > 150) & (rgb[:, 0] < 100) & (rgb[:, 2] < 100))
    assert np.any(np.abs(rgb - PURPLE).max(axis=1) <= 8)
    text = capsys.readouterr().out
    assert "| safe_time |" in text and "| stop |" in text and "collisions_open_loop" in text
    assert (tmp_path / "demo_summary.md").read_text().count("\n") == 4


def test_ablate_writes_csv_json_and_plots_for_every_cell(tmp_path, capsys):
    argv = ["ablate", "--fallbacks", "stop", "safe_time", "--filters", "none", "--dropouts", "ge_loss0.3_burst10",
            "ge_loss0.1_burst10", "--policies", "patrol", "--seeds", "2", "--steps", "20", "--workers", "1",
            "--out", str(tmp_path), "--quiet"]
    assert main(argv) == 0
    with open(tmp_path / "ablation.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 * 2 * 2
    for r in rows:
        assert all(m in r for m in METRICS)
    data = json.loads((tmp_path / "ablation.json").read_text())
    assert len(data["records"]) == 8 and len(data["cells"]) == 4  # the table: the grid's cells only
    assert all(all(m in c for m in METRICS) for c in data["cells"])
    assert any(c["claim"].startswith("(3)") for c in data["claims"])
    # the figures' sweep: the 4 loss levels the grid lacks, for both fallbacks and seeds
    with open(tmp_path / "ablation_sweep.csv") as f:
        sweep = list(csv.DictReader(f))
    assert len(sweep) == len(data["sweep_records"]) == (len(FIGURE_LOSSES) - 2) * 2 * 2
    assert {r["dropout"] for r in sweep}.isdisjoint({r["dropout"] for r in rows})
    for key, s in series(data["records"] + data["sweep_records"], "patrol", "waypoints_per_robot_minute",
                         10.0).items():
        assert list(s["loss"]) == list(FIGURE_LOSSES) and (s["seeds"] == 2).all(), key
    assert (tmp_path / "ablation_patrol.png").stat().st_size > 10_000
    out = capsys.readouterr().out
    assert "holds" in out and "8 episodes (4 cells x 2 seeds) + 16 for the figures' loss sweep" in out

    # --no-plots: no sweep, no figure
    assert main(argv[:-3] + ["--out", str(tmp_path / "np"), "--quiet", "--no-plots"]) == 0
    assert not (tmp_path / "np" / "ablation_sweep.csv").exists()
    assert not (tmp_path / "np" / "ablation_patrol.png").exists()


def test_train_then_evaluate(tmp_path, capsys):
    assert main(["train", "--timesteps", "2048", "--n-envs", "2", "--out", str(tmp_path / "m"), "--quiet"]) == 0
    model = tmp_path / "m" / "model.zip"
    assert model.exists()
    assert main(["evaluate", str(model), "--seeds", "1", "--steps", "20", "--out", str(tmp_path / "e")]) == 0
    records = json.loads((tmp_path / "e" / "evaluation.json").read_text())
    assert {r["evaluated_with_shield"] for r in records} == {True, False}
    assert "waypoints_per_robot_minute" in capsys.readouterr().out


def test_bench_quick(tmp_path, capsys):
    assert main(["bench", "--quick", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "scaling.png").stat().st_size > 5_000
    assert json.loads((tmp_path / "scaling.json").read_text())


@pytest.mark.parametrize("script,argv", [
    ("quickstart.py", ["--steps", "20"]),
    ("ablation.py", ["--seeds", "1", "--steps", "20", "--workers", "1"]),
    ("reachable_sets.py", []),
])
def test_examples_run(script, argv, tmp_path):
    if script == "ablation.py":
        argv = argv + ["--out", str(tmp_path)]
    if script == "reachable_sets.py":
        argv = ["--out", str(tmp_path)]
    subprocess.run([sys.executable, str(ROOT / "examples" / script), *argv], check=True, cwd=tmp_path,
                   capture_output=True, timeout=300)
