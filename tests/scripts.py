"""The repository's scripts (``benchmarks/``, ``examples/``) loaded as modules, for their
smoke tests: one loader, so every test imports a script the same way."""

from __future__ import annotations

import contextlib
import importlib.util
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]


@contextlib.contextmanager
def script(relative: str) -> Iterator[ModuleType]:
    """``with script("benchmarks/bench_env.py") as bench: bench.main([...])``. The module is
    in ``sys.modules`` while the block runs (dataclasses look their module up there)."""
    path = ROOT / relative
    spec = importlib.util.spec_from_file_location(path.stem, path)
    assert spec is not None and spec.loader is not None, path
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    try:
        spec.loader.exec_module(module)
        yield module
    finally:
        sys.modules.pop(spec.name, None)
