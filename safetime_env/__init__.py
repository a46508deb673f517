"""safetime_env: a PettingZoo multi-robot testbed with stochastic communication dropout
and a certified safe-time shield (Mayya 2017, "Safe open-loop strategies for handling
intermittent communications in multi-robot systems", with its errata fixed: docs/errata.md).

Submodules are imported on demand, so ``import safetime_env.safetime`` (the kernel)
imports neither PettingZoo nor gymnasium; importing the package registers ``patrol_v0``
with PettingZoo's registry (``pettingzoo.make("parallel", "safetime_env/patrol-v0")``)
as soon as PettingZoo is imported (:mod:`safetime_env.registration`)::

    from safetime_env import patrol_v0
    from safetime_env.safetime import safe_times
    from safetime_env.wrappers import SafeTimeShield
    from safetime_env.agents import PatrolController
"""

from __future__ import annotations

import importlib
from types import ModuleType

__version__ = "0.1.0"

_SUBMODULES = {
    "unicycle", "reachability", "safetime", "comms", "firmware", "world", "scenarios",
    "patrol_v0", "render", "wrappers", "agents", "host", "experiments", "ablation", "training",
    "scaling", "distributed", "cli", "outputs", "progress", "video", "figures", "backend", "neighbours",
    "sensing", "metrics", "batch_world", "registration",
}


def __getattr__(name: str) -> ModuleType:
    if name in _SUBMODULES:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | _SUBMODULES)


from .registration import register_when_imported  # noqa: E402 (after the lazy submodules)

register_when_imported()
