"""Host-side wrappers, installed as ``safetime_env.wrappers``.

``SafeTimeShield`` plays the host's safety layer around any policy; ``cbf`` holds the
barrier-certificate filter that lets a policy meet Definition 15.
"""

from __future__ import annotations

__all__ = ["SafeTimeShield"]


def __getattr__(name: str):
    # Lazy, so that importing the barrier filter alone does not import the environment.
    if name == "SafeTimeShield":
        from .safety import SafeTimeShield

        return SafeTimeShield
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
