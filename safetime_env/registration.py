"""``pettingzoo.make("parallel", "safetime_env/patrol-v0")`` after ``import safetime_env``,
without importing PettingZoo (or gymnasium) with the package: the kernels and the
mathematics import neither, and ``import safetime_env.safetime`` stays light.

If PettingZoo is already imported, :func:`register` runs at once; otherwise a one-shot
import hook runs it right after PettingZoo's own module has executed (the first time
anything imports it). Older PettingZoo without a registry is left alone.

Version history: v0 (initial: out of the package ``__init__``).
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import sys
from importlib.machinery import ModuleSpec
from types import ModuleType

__all__ = ["ENV_ID", "register", "register_when_imported"]

ENV_ID = "safetime_env/patrol-v0"


def register() -> None:
    """Register the env with PettingZoo's registry (pettingzoo >= 1.27); idempotent."""
    pettingzoo = sys.modules.get("pettingzoo")
    add = getattr(pettingzoo, "register", None)
    if add is None:  # older PettingZoo has no registry
        return
    if ENV_ID not in getattr(pettingzoo, "parallel_registry", {}):
        add("parallel", ENV_ID, entry_point="safetime_env.patrol_v0:parallel_env")
        add("aec", ENV_ID, entry_point="safetime_env.patrol_v0:env")


class _RegisteringLoader(importlib.abc.Loader):
    """PettingZoo's own loader, then :func:`register`."""

    def __init__(self, loader: importlib.abc.Loader):
        self._loader = loader

    def create_module(self, spec: ModuleSpec) -> ModuleType | None:
        return self._loader.create_module(spec)

    def exec_module(self, module: ModuleType) -> None:
        self._loader.exec_module(module)
        register()


class _AfterImport(importlib.abc.MetaPathFinder):
    """Finds ``pettingzoo`` with the other finders once, and wraps its loader."""

    def find_spec(self, name: str, path: object = None, target: ModuleType | None = None) -> ModuleSpec | None:
        if name != "pettingzoo":
            return None
        sys.meta_path.remove(self)  # one shot; the real spec comes from the other finders
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.loader is not None:
            spec.loader = _RegisteringLoader(spec.loader)
        return spec


def register_when_imported() -> None:
    """:func:`register` now if PettingZoo is imported, else as soon as it is."""
    if "pettingzoo" in sys.modules:
        register()
    elif not any(isinstance(f, _AfterImport) for f in sys.meta_path):
        sys.meta_path.insert(0, _AfterImport())
