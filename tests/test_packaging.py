"""The package installs as its users asked: the top-level wrappers/ and agents/ folders are
safetime_env.wrappers and safetime_env.agents (links to them), never top-level packages; and
static tools see the same layout (mypy resolves the subpackages)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import mypy.api
import pytest

ROOT = Path(__file__).resolve().parents[1]
PROBE = (
    "import importlib.util, json, safetime_env, safetime_env.wrappers, safetime_env.agents, "
    "safetime_env.safetime, safetime_env.patrol_v0;"
    "print(json.dumps({'pkg': safetime_env.__file__, 'wrappers': importlib.util.find_spec('wrappers') is not None,"
    " 'agents': importlib.util.find_spec('agents') is not None,"
    " 'shield': safetime_env.wrappers.SafeTimeShield.__module__}))"
)


def _probe(env=None, cwd=None):
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, env=env, cwd=cwd, check=True)
    import json

    return json.loads(out.stdout.strip().splitlines()[-1])


def test_installed_package_maps_wrappers_and_agents(tmp_path):
    # Run outside the repository so that the working directory cannot supply the modules.
    info = _probe(cwd=tmp_path)
    assert info["shield"] == "safetime_env.wrappers.safety"
    assert not info["wrappers"], "a top-level 'wrappers' package must not be installed"
    assert not info["agents"], "a top-level 'agents' package must not be installed"


@pytest.mark.slow
def test_regular_wheel_install_imports(tmp_path):
    """Build a wheel and import it from a plain directory (a regular, non-editable install)."""
    dist = tmp_path / "dist"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(dist), str(ROOT)],
        check=True, capture_output=True,
    )
    wheel = next(dist.glob("safetime_env-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    assert "safetime_env/wrappers/safety.py" in names and "safetime_env/agents/patrol.py" in names
    assert "safetime_env/_safetime_jit.py" in names and "safetime_env/wrappers/_cbf_jit.py" in names
    assert "safetime_env/py.typed" in names  # PEP 561: type checkers read the installed package
    assert not any(n.startswith(("wrappers/", "agents/")) for n in names), names
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
                   check=True, capture_output=True)
    env = dict(os.environ, PYTHONPATH=str(target), PYTHONNOUSERSITE="1")
    # -I would drop PYTHONPATH; instead make sure the editable finder cannot win by
    # checking where the package was imported from.
    info = _probe(env=env, cwd=tmp_path)
    assert Path(info["pkg"]).resolve().is_relative_to(target.resolve()), info
    assert not info["wrappers"] and not info["agents"]
    # the compiled kernel works from a regular install (and caches next to it)
    code = ("import numpy as np; from safetime_env.safetime import safe_times;"
            "t = safe_times(np.array([[0., 0, 0], [0.5, 0, np.pi]]), np.array([[0.2, 0], [0.2, 0]]),"
            " v_max=0.254, w_max=6.28, radius=0.05, horizon=2.0, backend='numba'); print(t[0])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path,
                         check=True)
    assert 0.0 < float(out.stdout.strip()) < 2.0
    assert any((target / "safetime_env" / "__pycache__").glob("_safetime_jit.*.nbi"))


@pytest.mark.parametrize("name,example", [("wrappers", "SafeTimeShield"), ("agents", "PatrolController")])
def test_top_level_folder_is_not_a_second_copy(name, example):
    """From the repository's root ``import wrappers`` would load a second copy of the same
    files (two BarrierParams classes that refuse each other): it fails, saying what to
    import instead."""
    out = subprocess.run([sys.executable, "-c", f"import {name}"], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode != 0 and "ImportError" in out.stderr
    assert f"import safetime_env.{name}" in out.stderr and example in out.stderr
    assert (ROOT / name).is_symlink() and (ROOT / name).resolve() == ROOT / "safetime_env" / name


SNIPPET = """\
from safetime_env.agents import PatrolController
from safetime_env.wrappers.cbf import barrier_filter

reveal_type(barrier_filter)
reveal_type(PatrolController)
"""


def _mypy_on_snippet(root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    """mypy's report on :data:`SNIPPET` with ``root`` (a source tree) on its path and nowhere
    else: run from ``tmp_path``, without this process's ``sys.path`` entries in the
    repository (mypy run in-process searches ``sys.path``, which pytest gives the repository's
    root). The package's own modules are analysed, third-party ones skipped (seconds, not
    the minute of a full run)."""
    config = tmp_path / "mypy.ini"
    config.write_text(f"[mypy]\nmypy_path = {root}\nfollow_imports = skip\n"
                      "[mypy-safetime_env.*]\nfollow_imports = silent\n")
    snippet = tmp_path / "snippet.py"
    snippet.write_text(SNIPPET)
    monkeypatch.chdir(tmp_path)
    source_dirs = {ROOT, ROOT / "tests"}  # (not the venv's site-packages, which may lie in ROOT)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if Path(p or ".").resolve() not in source_dirs])
    stdout, stderr, _ = mypy.api.run(["--config-file", str(config), "--cache-dir", str(tmp_path / "cache"),
                                      str(snippet)])
    return stdout + stderr


def test_mypy_resolves_the_subpackages(tmp_path, monkeypatch):
    """mypy (and so editors' go-to-definition) finds ``barrier_filter`` and
    ``PatrolController`` by their full names, with their signatures, not ``Any``."""
    out = _mypy_on_snippet(ROOT, tmp_path, monkeypatch)
    assert "import-not-found" not in out and "error" not in out, out
    assert "-> tuple[numpy.ndarray[" in out and "safetime_env.wrappers.cbf.FilterReport]" in out, out
    assert "-> safetime_env.agents.patrol.PatrolController" in out, out


def test_the_mypy_check_fails_for_a_package_dir_layout(tmp_path, monkeypatch):
    """The check above can fail: with wrappers/ and agents/ at the top and mapped into the
    package by ``package-dir`` (the layout before issue 13), mypy cannot find them."""
    tree = tmp_path / "tree"
    (tree / "safetime_env").mkdir(parents=True)
    for module in (ROOT / "safetime_env").glob("*.py"):  # copies: mypy resolves links to the real tree
        shutil.copy(module, tree / "safetime_env")
    for name in ("wrappers", "agents"):
        shutil.copytree(ROOT / "safetime_env" / name, tree / name, ignore=shutil.ignore_patterns("__pycache__"))
    work = tmp_path / "work"
    work.mkdir()
    out = _mypy_on_snippet(tree, work, monkeypatch)
    assert 'module named "safetime_env.agents"  [import-not-found]' in out, out
    assert 'module named "safetime_env.wrappers.cbf"  [import-not-found]' in out, out
