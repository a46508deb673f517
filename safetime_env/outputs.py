"""Output files that never lose an earlier result: written whole, then moved into place.

Every result file of the package (``safetime`` commands, :func:`~safetime_env.ablation.
write_outputs`, :func:`~safetime_env.evaluation.write_records`, :func:`~safetime_env.
training.train`) is first written to a temporary file in its final directory, then renamed
over the old one with ``os.replace`` (atomic on POSIX and Windows within one directory). A
reader sees the old file or the new one, never a truncated mix; a run that fails leaves
the old files as they were and no temporary behind.

=========================  ===============================================================
name                       what
=========================  ===============================================================
``StagedFiles(dir)``       context manager: ``path(name)`` gives a temporary path for the
                           final ``dir / name`` (same suffix, so writers that pick the
                           format by extension work); on a clean exit every file is moved
                           into place, on an exception every temporary is removed
``replacing(path)``         context manager: a temporary path for one file, moved over
                           ``path`` when the block ends cleanly (removed otherwise)
``write_text(path, s)``    one text file, atomically
``replace_directory``      move a finished directory over an old one, the old one kept
                           until the new one is in place
``check_output_dir(d)``    ValueError unless ``d`` is (or can be created as) a writable
                           directory: for argument checks before any work
=========================  ===============================================================

What goes into the files (tables, CSV rows, JSON values) is :mod:`safetime_env.report`.
Face layer: a leaf (imports nothing of the package).

Version history: v0 (initial).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from types import TracebackType

__all__ = ["StagedFiles", "replacing", "write_text", "replace_directory", "check_output_dir"]


class StagedFiles:
    """Files of one result, staged in their directory and moved into place together.

    ``directory`` is created on entering (not before: a run refused by its checks creates
    nothing). Names are plain file names inside ``directory``; asking twice for the same
    name is an error (two writers would overwrite each other).
    """

    def __init__(self, directory: str | os.PathLike[str]) -> None:
        self.directory = Path(directory)
        self._staged: dict[str, Path] = {}
        self.committed: dict[str, Path] = {}

    def __enter__(self) -> StagedFiles:
        self.directory.mkdir(parents=True, exist_ok=True)
        return self

    def path(self, name: str) -> Path:
        """A fresh temporary path for the final file ``directory / name``."""
        if Path(name).name != name:
            raise ValueError(f"name must be a plain file name, got {name!r}")
        if name in self._staged:
            raise ValueError(f"{name!r} is already staged")
        fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=f".tmp{Path(name).suffix}", dir=self.directory)
        os.close(fd)
        self._staged[name] = Path(tmp)
        return Path(tmp)

    def commit(self) -> dict[str, Path]:
        """Move every staged file into place; returns ``{name: final path}``."""
        for name, tmp in self._staged.items():
            final = self.directory / name
            os.replace(tmp, final)
            self.committed[name] = final
        self._staged.clear()
        return dict(self.committed)

    def discard(self) -> None:
        for tmp in self._staged.values():
            tmp.unlink(missing_ok=True)
        self._staged.clear()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.discard()


def write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` to ``path`` atomically (temporary file, then ``os.replace``)."""
    p = Path(path)
    with StagedFiles(p.parent) as files:
        files.path(p.name).write_text(text)
    return p


def replace_directory(new: str | os.PathLike[str], final: str | os.PathLike[str]) -> Path:
    """Move the finished directory ``new`` to ``final``. An old ``final`` is renamed aside
    first and deleted only once ``new`` is in place (a directory cannot be replaced in one
    atomic step, but no moment holds neither)."""
    new, final = Path(new), Path(final)
    old = None
    if final.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{final.name}.old.", dir=final.parent))
        os.replace(final, old / final.name)
    os.replace(new, final)
    if old is not None:
        shutil.rmtree(old)
    return final


def check_output_dir(directory: str | os.PathLike[str], name: str = "out") -> Path:
    """``directory`` as a Path if it is a writable directory or can be created as one (its
    nearest existing ancestor is a writable directory); else a ValueError naming ``name``.
    Creates nothing."""
    d = Path(directory)
    if d.exists() and not d.is_dir():
        raise ValueError(f"{name} {str(d)!r} is an existing file, not a directory")
    probe = d
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise ValueError(f"{name} {str(d)!r} cannot be created: {str(probe)!r} is a file")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise ValueError(f"{name} {str(d)!r} is not writable ({str(probe)!r})")
    return d


@contextlib.contextmanager
def replacing(path: str | os.PathLike[str]) -> Iterator[Path]:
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
