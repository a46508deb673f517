"""Progress bars for the long commands, with tqdm when it is installed.

tqdm comes with the ``train``, ``ray`` and ``render`` extras, not with the core package,
so without it :func:`progress_bar` returns a bar that does nothing (and says once on
stderr that progress is not shown), and the work runs the same.

Version history: v0 (initial).
"""

from __future__ import annotations

import sys
from typing import Any

__all__ = ["progress_bar"]

_warned = False


class _NoBar:
    """The part of tqdm's interface the package uses, doing nothing."""

    def update(self, n: int = 1) -> None:
        pass

    def set_postfix_str(self, s: str = "") -> None:
        pass

    def close(self) -> None:
        pass

    def __enter__(self) -> _NoBar:
        return self

    def __exit__(self, *exc) -> bool:
        return False


def progress_bar(total: int, desc: str, unit: str = "it", enabled: bool = True) -> Any:
    """A tqdm bar (on stderr) of ``total`` steps, or a silent one when ``enabled`` is false
    or tqdm is not installed. Use it as a context manager or ``close()`` it."""
    global _warned
    if not enabled:
        return _NoBar()
    try:
        from tqdm.auto import tqdm
    except ImportError:
        if not _warned:
            _warned = True
            print("(progress is not shown: pip install tqdm)", file=sys.stderr)
        return _NoBar()
    return tqdm(total=total, desc=desc, unit=unit)
