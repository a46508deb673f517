"""The ``safetime`` command and the examples, at small size, so that they cannot rot."""

from __future__ import annotations

import csv
import json
import re
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from safetime_env.ablation import FIGURE_LOSSES, METRICS
from safetime_env.cli import main, model_labels
from safetime_env.evaluation import read_records
from safetime_env.figures import series
from safetime_env.render import PURPLE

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


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """The directory `safetime train` wrote (model.zip, config.json, logs/)."""
    out = tmp_path_factory.mktemp("train") / "m"
    assert main(["train", "--timesteps", "2048", "--n-envs", "2", "--out", str(out), "--quiet"]) == 0
    return out


def test_train_then_evaluate(trained, tmp_path, capsys):
    model = trained / "model.zip"
    assert model.exists() and (trained / "config.json").exists() and (trained / "logs" / "progress.csv").exists()
    assert not [p for p in trained.iterdir() if p.name.startswith(".")], "no temporary left behind"
    assert main(["evaluate", str(model), "--seeds", "1", "--steps", "20", "--out", str(tmp_path / "e"),
                 "--quiet"]) == 0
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


# ---------------------------------------------------------------- nothing is lost (issue 11)
def _copy_model(trained: Path, folder: Path) -> Path:
    folder.mkdir(parents=True)
    shutil.copy(trained / "model.zip", folder / "model.zip")
    shutil.copy(trained / "config.json", folder / "config.json")
    return folder / "model.zip"


def test_evaluate_two_model_zips_from_different_folders_keeps_both(trained, tmp_path, capsys):
    a = _copy_model(trained, tmp_path / "out" / "ppo_shield")
    b = _copy_model(trained, tmp_path / "out" / "ppo_bare")
    assert main(["evaluate", str(a), str(b), "--seeds", "2", "--steps", "10", "--out", str(tmp_path / "e"),
                 "--quiet"]) == 0
    for name in ("evaluation.json", "evaluation.csv"):
        records = read_records(tmp_path / "e" / name)
        assert len(records) == 2 * 2 * 2  # models x (with, without shield) x seeds
        assert Counter(r["model"] for r in records) == {"ppo_shield": 4, "ppo_bare": 4}
        assert all(r["trained_with_shield"] is True for r in records)  # from each config.json
    out = capsys.readouterr().out
    assert "| ppo_shield |" in out and "| ppo_bare |" in out


def test_evaluate_with_labels(trained, tmp_path):
    a = _copy_model(trained, tmp_path / "x" / "run")
    b = _copy_model(trained, tmp_path / "y" / "run")
    assert main(["evaluate", str(a), str(b), "--label", "first", "--label", "second", "--seeds", "1",
                 "--steps", "5", "--out", str(tmp_path / "e"), "--quiet"]) == 0
    records = read_records(tmp_path / "e" / "evaluation.json")
    assert {r["model"] for r in records} == {"first", "second"}


def test_model_labels_are_unique_and_path_derived(tmp_path):
    for folder in ("out/ppo_shield", "out/ppo_bare", "a/x", "b/x", "c"):
        (tmp_path / folder).mkdir(parents=True)
        (tmp_path / folder / "model.zip").write_bytes(b"")
    (tmp_path / "c" / "other.zip").write_bytes(b"")
    p = lambda rel: str(tmp_path / rel)  # noqa: E731
    assert model_labels([p("out/ppo_shield/model.zip"), p("out/ppo_bare/model.zip")]) == ["ppo_shield", "ppo_bare"]
    assert model_labels([p("c/model.zip"), p("c/other.zip")]) == ["model", "other"]
    assert model_labels([p("a/x/model.zip"), p("b/x/model.zip"), p("c/model.zip")]) == ["a/x", "b/x", "c"]
    with pytest.raises(ValueError, match="more than once"):
        model_labels([p("c/model.zip"), p("c/../c/model.zip")])


def _snapshot(directory: Path) -> dict[str, tuple[bytes, int]]:
    return {str(f.relative_to(directory)): (f.read_bytes(), f.stat().st_mtime_ns)
            for f in sorted(directory.rglob("*")) if f.is_file()}


@pytest.fixture
def earlier(tmp_path) -> Path:
    """An output directory holding an earlier run's files."""
    res = tmp_path / "res"
    res.mkdir()
    for name in ("ablation.csv", "ablation.json", "evaluation.csv", "evaluation.json", "scaling.json", "demo.gif"):
        (res / name).write_text(f"earlier {name}\n")
    return res


@pytest.mark.parametrize("argv,named", [
    (["ablate", "--seeds", "-1"], "--seeds"),
    (["ablate", "--seeds", "0"], "--seeds"),
    (["ablate", "--steps", "0"], "--steps"),
    (["ablate", "--n-robots", "0"], "--n-robots"),
    (["ablate", "--n-robots", "500"], "--n-robots"),
    (["ablate", "--workers", "0"], "--workers"),
    (["ablate", "--fallbacks", "stop", "sometimes"], "--fallbacks"),
    (["ablate", "--fallbacks", "-0.5"], "--fallbacks"),
    (["ablate", "--dropouts", "ge_loss0.9_burst1"], "--dropouts"),
    (["ablate", "--model", "no/such/model.zip"], "--model"),
    (["ablate", "--ray", "--workers", "2"], "--workers"),
    (["ablate", "--quick", "--dropouts", "host_outages"], "--dropouts"),
    (["bench", "--max-n", "0"], "--max-n"),
    (["demo", "--fallback", "nope"], "--fallback"),
    (["demo", "--steps", "0"], "--steps"),
    (["demo", "--compare", "stop", "later"], "--compare"),
    (["evaluate", "no/such/model.zip", "--seeds", "1"], "models"),
    (["evaluate", "{model}", "--seeds", "0"], "--seeds"),
    (["evaluate", "{model}", "{model}"], "models"),
    (["evaluate", "{model}", "--label", "a", "--label", "b"], "--label"),
    (["evaluate", "{model}", "--n-robots", "0"], "--n-robots"),
    (["train", "--timesteps", "0"], "--timesteps"),
    (["train", "--n-robots", "0"], "--n-robots"),
    (["train", "--address", "auto"], "--address"),
])
def test_usage_errors_exit_2_naming_the_option_and_change_nothing(argv, named, earlier, trained, capsys):
    argv = [str(trained / "model.zip") if a == "{model}" else a for a in argv]
    before = _snapshot(earlier)
    with pytest.raises(SystemExit) as exit_:
        main([*argv, "--out", str(earlier)])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert f"safetime {argv[0]}: error:" in err and named in err.split("error:", 1)[1], err
    assert "Traceback" not in err
    assert _snapshot(earlier) == before


@pytest.mark.parametrize("command", [["ablate", "--quiet"], ["evaluate", "{model}", "--quiet"], ["bench", "--quick"],
                                     ["demo", "--quiet"], ["train", "--quiet"]])
def test_out_naming_an_existing_file_is_refused_before_any_work(command, earlier, trained, capsys):
    command = [str(trained / "model.zip") if a == "{model}" else a for a in command]
    target = earlier / "ablation.csv"
    before = target.read_bytes()
    with pytest.raises(SystemExit) as exit_:
        main([*command, "--out", str(target)])
    assert exit_.value.code == 2
    assert "--out" in capsys.readouterr().err
    assert target.read_bytes() == before


def test_demo_refused_creates_no_output_directory(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["demo", "--fallback", "nope", "--out", str(tmp_path / "X")])
    assert not (tmp_path / "X").exists()


def test_a_failing_run_leaves_the_earlier_results(earlier, monkeypatch):
    from safetime_env import ablation

    before = _snapshot(earlier)

    def broken(task):
        raise RuntimeError("episode failed")

    monkeypatch.setattr(ablation, "run_task", broken)
    with pytest.raises(RuntimeError, match="episode failed"):
        main(["ablate", "--fallbacks", "stop", "--filters", "none", "--dropouts", "host_outages", "--policies",
              "patrol", "--seeds", "1", "--steps", "5", "--workers", "1", "--quiet", "--out", str(earlier)])
    assert _snapshot(earlier) == before


def test_writing_that_fails_midway_replaces_nothing(earlier, monkeypatch):
    from safetime_env import ablation

    records = [ablation.run_task(t) for t in ablation.make_tasks(
        {"fallback": ["stop"], "filter": [None], "dropout": ["host_outages"], "policy": ["patrol"]}, seeds=1,
        max_cycles=5)]
    before = _snapshot(earlier)

    def broken_figure(records, policy):
        raise OSError("disk full")

    from safetime_env import figures

    monkeypatch.setattr(figures, "ablation_figure", broken_figure)
    with pytest.raises(OSError, match="disk full"):
        ablation.write_outputs(records, earlier)
    assert _snapshot(earlier) == before  # the CSV and JSON were staged, never moved in
    monkeypatch.undo()
    paths = ablation.write_outputs(records, earlier, plots=False)
    assert sorted(p.name for p in earlier.iterdir()) == sorted(before)  # no temporary left
    assert paths["csv"].read_text().startswith("fallback,")


# ---------------------------------------------------------------- ablate --check
def _ablate(tmp_path, *extra):
    return main(["ablate", "--filters", "none", "--dropouts", "ge_loss0.1_burst10", "--seeds", "1", "--steps", "5",
                 "--workers", "1", "--no-plots", "--quiet", "--out", str(tmp_path), *extra])


def test_ablate_check_exits_1_when_a_claim_fails(tmp_path, capsys):
    # 5 steps at 10 % loss: hold never collides, so "hold collides open-loop" fails
    assert _ablate(tmp_path, "--fallbacks", "hold", "--policies", "patrol") == 0  # without --check: a report
    assert "[FAILS] hazard: hold" in capsys.readouterr().out
    assert _ablate(tmp_path, "--fallbacks", "hold", "--policies", "patrol", "--check") == 1
    captured = capsys.readouterr()
    assert "[FAILS]" in captured.out and "1 of 1 claims fail" in captured.err
    assert json.loads((tmp_path / "ablation.json").read_text())["claims"][0]["holds"] is False  # still written


def test_ablate_check_exits_0_when_every_claim_holds_and_1_when_none_applies(tmp_path, capsys):
    assert _ablate(tmp_path, "--fallbacks", "safe_time", "--policies", "patrol", "--check") == 0
    assert "FAILS" not in capsys.readouterr().out
    assert _ablate(tmp_path, "--fallbacks", "stop", "--policies", "patrol", "--check") == 1
    assert "no claim applies" in capsys.readouterr().err


def test_thesis_and_hold_hazards_count_every_policy():
    from safetime_env.ablation import check_claims

    def row(fallback, policy, open_loop):
        return {"fallback": fallback, "filter": "none", "dropout": "ge_loss0.3_burst10", "policy": policy,
                "seeds": 1, "collisions": open_loop, "wall_collisions": 0, "collisions_open_loop": open_loop}

    rows = [row("thesis", "patrol", 0), row("thesis", "random", 3), row("hold", "patrol", 0), row("hold", "random", 0)]
    claims = {c["claim"]: c for c in check_claims(rows)}
    thesis = claims["the printed thesis method collides open-loop somewhere in the grid"]
    assert thesis["holds"] and thesis["detail"] == "3 open-loop contacts (patrol 0, random 3)"
    assert not claims["hazard: hold (no timeout) collides open-loop"]["holds"]


# ---------------------------------------------------------------- help and progress
@pytest.mark.parametrize("command", ["demo", "ablate", "bench", "train", "evaluate"])
def test_help_describes_every_option_with_its_default(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([command, "--help"])
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    head, options = text.split("\noptions:\n")
    assert len(head.split("\n\n")) >= 2, "a description follows the usage"
    entries = re.split(r"\n(?=  -)", options.strip("\n"))
    assert len(entries) >= 4
    for entry in entries:
        if entry.lstrip().startswith("-h, --help"):
            continue
        flat = " ".join(entry.split())
        assert "(default:" in flat, f"{command}: no default in {flat!r}"
        assert len(flat.split(")")[0]) > 20, f"{command}: no description in {flat!r}"
    if command in ("demo", "ablate", "train", "evaluate"):
        assert "{corridor,testbed,arena}" in text  # choices are shown


def test_evaluate_and_bench_show_progress(trained, tmp_path, capsys):
    assert main(["evaluate", str(trained / "model.zip"), "--seeds", "1", "--steps", "5", "--out",
                 str(tmp_path / "e")]) == 0
    assert "evaluation episodes" in capsys.readouterr().err
    assert main(["bench", "--quick", "--max-n", "6", "--out", str(tmp_path / "b")]) == 0
    assert "scaling cases" in capsys.readouterr().err
    assert [r["n"] for r in json.loads((tmp_path / "b" / "scaling.json").read_text())] == [1, 6]


def test_progress_degrades_without_tqdm(monkeypatch, capsys):
    from safetime_env import progress

    monkeypatch.setitem(sys.modules, "tqdm.auto", None)  # import tqdm.auto -> ImportError
    monkeypatch.setattr(progress, "_warned", False)
    with progress.progress_bar(3, "work") as bar:
        bar.update(1)
        bar.set_postfix_str("x")
    assert "progress is not shown" in capsys.readouterr().err


def test_a_missing_extra_is_a_usage_error_naming_it(monkeypatch, tmp_path, capsys):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "matplotlib" else real(name, *a))
    with pytest.raises(SystemExit) as exit_:
        main(["bench", "--quick", "--out", str(tmp_path / "b")])
    assert exit_.value.code == 2 and "safetime_env[render]" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()
