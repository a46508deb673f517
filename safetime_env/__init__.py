"""safetime_env: a PettingZoo multi-robot testbed with stochastic communication dropout
and a certified safe-time shield (Mayya 2017, "Safe open-loop strategies for handling
intermittent communications in multi-robot systems", with the errata of DESIGN.md fixed).

Submodules are imported on demand, so that ``import safetime_env.safetime`` stays as
light as NumPy and SciPy::

    from safetime_env import patrol_v0
    from safetime_env.safetime import safe_times
    from safetime_env.wrappers import SafeTimeShield
    from safetime_env.agents import PatrolController
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_SUBMODULES = {
    "unicycle", "reachability", "safetime", "comms", "firmware", "world", "scenarios",
    "patrol_v0", "render", "wrappers", "agents",
}


def __getattr__(name: str):
    if name in _SUBMODULES:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | _SUBMODULES)
