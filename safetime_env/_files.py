"""Output files that are replaced only once their new content is complete.

A figure, GIF or table that a reader cites must never be left half-written (or
truncated to nothing) by a run that fails midway: :func:`replacing` hands out a
temporary path in the same directory (same file system, so :func:`os.replace` is an
atomic rename) and moves it over the target only when the block finished without an
exception; otherwise the temporary file is removed and the old target is untouched.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

__all__ = ["replacing"]


@contextlib.contextmanager
def replacing(path: str | os.PathLike) -> Iterator[Path]:
    """``with replacing("out/a.gif") as tmp: write(tmp)``: write to ``tmp`` (same
    directory and suffix as ``path``, so writers that pick a format from the suffix still
    do), then ``os.replace(tmp, path)``. Creates the parent directory."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.stem}.", suffix=target.suffix)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        # mkstemp makes the file private (0600); give it the mode a plain open() would
        # (the old file's, else 0666 minus the umask).
        os.chmod(tmp, target.stat().st_mode & 0o777 if target.exists() else 0o666 & ~_umask())
        os.replace(tmp, target)
    finally:
        if tmp.exists():
            tmp.unlink()


def _umask() -> int:
    mask = os.umask(0o022)  # the only way to read it is to set it: put it straight back
    os.umask(mask)
    return mask
