"""Which implementation runs the compiled-or-NumPy kernels: the safe-time kernel and the
barrier filter's QP share one choice per process.

=======================  ======================================================================
name                     meaning
=======================  ======================================================================
``BACKENDS``             ``("numba", "numpy")``
``default_backend()``    ``"numba"`` if numba imports (the ``fast`` extra), else ``"numpy"``;
                         decided once per process; ``SAFETIME_BACKEND=numba|numpy`` overrides it
``compiled_kernel()``    the compiled safe-time kernel module (imports numba on first use);
                         ``ImportError`` without numba
=======================  ======================================================================

Version history: v0 (initial: from ``safetime``).
"""

from __future__ import annotations

import os
from types import ModuleType

__all__ = ["BACKENDS", "default_backend", "compiled_kernel"]

BACKENDS = ("numba", "numpy")

_KERNEL: ModuleType | None = None
_DEFAULT: str | None = None


def compiled_kernel() -> ModuleType:
    """The compiled safe-time kernel module (``_safetime_jit``); ImportError without numba."""
    global _KERNEL
    if _KERNEL is None:
        from . import _safetime_jit

        _KERNEL = _safetime_jit
    return _KERNEL


def default_backend() -> str:
    """``"numba"`` if numba imports (the ``fast`` extra), else ``"numpy"``; decided once per
    process. The environment variable ``SAFETIME_BACKEND`` (``numba`` or ``numpy``)
    overrides it; the barrier filter's QP follows the same choice."""
    global _DEFAULT
    if _DEFAULT is None:
        wanted = os.environ.get("SAFETIME_BACKEND", "").strip().lower()
        if wanted not in ("",) + BACKENDS:
            raise ValueError(f"SAFETIME_BACKEND must be one of {BACKENDS} or unset, got {wanted!r}")
        if wanted == "numpy":
            _DEFAULT = "numpy"
        else:
            try:
                compiled_kernel()
                _DEFAULT = "numba"
            except ImportError as err:
                if wanted == "numba":
                    raise ValueError(f"SAFETIME_BACKEND=numba but numba does not import ({err})") from None
                _DEFAULT = "numpy"
    return _DEFAULT
