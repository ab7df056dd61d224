"""Compiled kernels: plain Python functions compiled by numba on first use, cached on disk.

A hot loop that cannot be written over a batch axis in numpy (a recursion in time, such as
the shadow simulation of :mod:`ftc.sim.mismatch`) is written as a plain function of floats
and numpy arrays and wrapped with :func:`kernel`. Nothing is compiled, and numba is not
even imported, until the first call: commands that never call a kernel start as fast as
without numba. The first call imports numba and compiles the function for the argument
types (``numba.njit``, no ``fastmath``: IEEE arithmetic in the order written, so a kernel
gives the bits of the same expressions evaluated on Python floats; ``nogil``: threads may
run kernels in parallel).

Cache. The machine code is cached on disk (``cache=True``) and reused by later processes
while the source file is unchanged. Where:

* ``NUMBA_CACHE_DIR`` when it is set (numba's own setting, honoured as it is);
* otherwise ``$XDG_CACHE_HOME/ftc/numba`` (``~/.cache/ftc/numba`` without
  ``XDG_CACHE_HOME``): :func:`default_cache_dir`, exported as ``NUMBA_CACHE_DIR`` just
  before numba is imported, so an installed wheel never writes into ``site-packages``
  (which may be read-only). When numba was already imported by other code, its setting
  stands;
* when that directory cannot be created or written, numba's own fallbacks: the
  ``__pycache__`` next to the module, then its per-user directory;
* when none is writable the kernel is compiled without a cache (every process pays the
  compile time, nothing fails): :attr:`Kernel.cached` is then False.

The cost is measured in ``bench/bench_mismatch.py`` and recorded in ``docs/speed.md``.
"""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, Generic, ParamSpec, TypeVar

P = ParamSpec("P")
R = TypeVar("R")

#: The environment variable numba reads its cache directory from.
CACHE_ENV = "NUMBA_CACHE_DIR"


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/ftc/numba``, or ``~/.cache/ftc/numba`` (the per-user cache)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "ftc" / "numba"


def import_numba() -> Any:
    """numba, imported with ``NUMBA_CACHE_DIR`` defaulting to :func:`default_cache_dir`."""
    if "numba" not in sys.modules:
        os.environ.setdefault(CACHE_ENV, str(default_cache_dir()))
    import numba

    return numba


class Kernel(Generic[P, R]):
    """A function compiled by ``numba.njit`` on its first call (see the module docstring).

    Attributes
    ----------
    py_func
        The plain Python function (runs uncompiled, e.g. in a debugger).
    inline
        True for a helper of another kernel: numba inlines it into its callers at
        compile time (``inline="always"``), which also lets it drop the reference counts
        of the arrays passed to it (a call of a compiled function with array arguments
        costs two atomic updates per array otherwise: measured 0.5 us per scenario-step
        of the engine's kernel, ``docs/speed.md``).
    cached
        None before the first call; then True when the compiled code is cached on disk,
        False when no cache directory was writable.
    """

    def __init__(self, py_func: Callable[P, R], inline: bool = False) -> None:
        self.py_func = py_func
        self.inline = inline
        self.cached: bool | None = None
        self._dispatcher: Callable[P, R] | None = None
        functools.update_wrapper(self, py_func)

    def dispatcher(self) -> Any:
        """numba's dispatcher of the function (imports numba on the first call)."""
        if self._dispatcher is None:
            numba = import_numba()
            opts: dict[str, Any] = {"nogil": True}
            if self.inline:
                opts["inline"] = "always"
            try:
                self._dispatcher = numba.njit(cache=True, **opts)(self.py_func)
                self.cached = True
            except RuntimeError:  # "cannot cache function ...: no locator available"
                self._dispatcher = numba.njit(**opts)(self.py_func)
                self.cached = False
        return self._dispatcher

    def __call__(self, *args: P.args, **kwargs: P.kwargs) -> R:
        out: R = self.dispatcher()(*args, **kwargs)
        return out


def kernel(py_func: Callable[P, R]) -> Kernel[P, R]:
    """Decorator: compile ``py_func`` with numba on its first call, cached on disk."""
    return Kernel(py_func)
