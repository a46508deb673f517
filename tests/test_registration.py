"""Importing the kernel stays light (no PettingZoo, no gymnasium), and the env is in
PettingZoo's registry after ``import safetime_env`` whichever of the two is imported first."""

from __future__ import annotations

import subprocess
import sys

import pytest


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-X", "importtime", "-c", code], capture_output=True, text=True, check=True)


@pytest.mark.parametrize("module", ["safetime_env.safetime", "safetime_env.reachability", "safetime_env.unicycle",
                                    "safetime_env.wrappers.cbf"])
def test_the_mathematics_imports_neither_pettingzoo_nor_gymnasium(module):
    out = _run(f"import {module}")
    imported = [line.rsplit("|", 1)[-1].strip() for line in out.stderr.splitlines() if "|" in line]
    assert module in imported
    assert not [m for m in imported if m.split(".")[0] in ("pettingzoo", "gymnasium")]


@pytest.mark.parametrize("order", ["import safetime_env, pettingzoo", "import pettingzoo, safetime_env"])
def test_registered_whichever_comes_first(order):
    out = _run(f"{order}; e = pettingzoo.make('parallel', 'safetime_env/patrol-v0'); "
               "a = pettingzoo.make('aec', 'safetime_env/patrol-v0'); print(type(e).__name__)")
    assert out.stdout.strip() == "PatrolEnv"
