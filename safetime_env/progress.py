"""Progress bars for the long commands, with tqdm when it is installed.

tqdm comes with the ``train``, ``ray`` and ``render`` extras, not with the core package,
so without it :func:`progress_bar` returns a bar that does nothing (and says once on
stderr that progress is not shown), and the work runs the same.

The package's one progress bar: the ablation, the evaluation, RLlib training, the video,
the scaling study and the CLI's demo all use :func:`progress_bar` (SB3's own bar is SB3's).

Face layer: a leaf (imports nothing of the package).

Version history: v0 (initial); v1: :class:`ProgressBar`, the type of what it returns.
"""

from __future__ import annotations

import sys
from typing import Protocol, cast

__all__ = ["ProgressBar", "progress_bar"]

_warned = False


class ProgressBar(Protocol):
    """The part of tqdm's interface the package uses."""

    def update(self, n: int = 1) -> object: ...

    def set_postfix_str(self, s: str = "") -> object: ...

    def close(self) -> object: ...

    def __enter__(self) -> ProgressBar: ...

    def __exit__(self, *exc: object) -> object: ...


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

    def __exit__(self, *exc: object) -> None:
        return None


def progress_bar(total: int, desc: str, unit: str = "it", enabled: bool = True) -> ProgressBar:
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
    return cast(ProgressBar, tqdm(total=total, desc=desc, unit=unit))
