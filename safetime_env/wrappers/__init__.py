"""Host-side wrappers: ``safetime_env.wrappers`` (the repository's top-level ``wrappers/``
folder is a link to this package, for browsing; import it by its full name).

``SafeTimeShield`` plays the host's safety layer around any policy; ``cbf`` holds the
barrier-certificate filter that lets a policy meet Definition 15.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if __name__ != "safetime_env.wrappers":  # e.g. ``import wrappers`` from the repository's root
    raise ImportError(
        "the top-level folder wrappers/ is a link to safetime_env/wrappers, the package's own "
        "subpackage: import safetime_env.wrappers (e.g. from safetime_env.wrappers import SafeTimeShield)")

__all__ = ["SafeTimeShield"]

if TYPE_CHECKING:  # what the lazy attribute below is, for type checkers and editors
    from .safety import SafeTimeShield


def __getattr__(name: str) -> Any:
    # Lazy, so that importing the barrier filter alone does not import the environment.
    if name == "SafeTimeShield":
        from .safety import SafeTimeShield

        return SafeTimeShield
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
