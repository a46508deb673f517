"""safetime_env: a PettingZoo multi-robot testbed with stochastic communication dropout
and a certified safe-time shield (Mayya 2017, "Safe open-loop strategies for handling
intermittent communications in multi-robot systems", with the errata of DESIGN.md fixed).

Submodules are imported on demand; importing the package registers ``patrol_v0`` with
PettingZoo's registry (``pettingzoo.make("parallel", "safetime_env/patrol-v0")``)::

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
    "patrol_v0", "render", "wrappers", "agents", "host", "experiments", "ablation", "training",
    "scaling", "distributed", "cli", "outputs", "progress", "video", "figures",
}


def __getattr__(name: str):
    if name in _SUBMODULES:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | _SUBMODULES)


def _register() -> None:
    """Register with PettingZoo's registry (pettingzoo >= 1.27) without importing the env."""
    try:
        import pettingzoo
    except ImportError:  # pragma: no cover - pettingzoo is a core dependency
        return
    register = getattr(pettingzoo, "register", None)
    if register is None:  # older PettingZoo has no registry
        return
    registry = getattr(pettingzoo, "parallel_registry", {})
    if "safetime_env/patrol-v0" not in registry:
        register("parallel", "safetime_env/patrol-v0", entry_point="safetime_env.patrol_v0:parallel_env")
        register("aec", "safetime_env/patrol-v0", entry_point="safetime_env.patrol_v0:env")


_register()
