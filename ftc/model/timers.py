"""MuJoCo's profiler timers, switched off while the engine steps.

MuJoCo times each stage of a step when its timer callback ``mjcb_time`` (a global of
``libmujoco``) is set, reading the clock twice per timed stage; an RK4 step runs the
forward dynamics four times. The ``mujoco`` Python package sets ``mjcb_time`` to its own
high-resolution clock when it is imported (``mujoco.get_mjcb_time`` still says None:
that is the Python callback, which the C clock calls when set), so every ``mj_step``,
``mujoco.batch`` and ``rollout`` step of a Python process pays them: measured here, a
Python ``mj_step`` loop of the plant takes 10.9 us per step with the timers and 6.7 us
without (``bench/bench_kernel.py``, ``docs/speed.md``).

Nothing in ftc reads ``mjData.timer``, so :func:`timers_off` clears ``mjcb_time`` while
the engine runs (it decorates :func:`ftc.sim.kernel.run_kernel` and
:func:`ftc.sim.engine.run_numpy`) and puts back what was there after. The physics is the
same bit for bit: the callback only feeds ``mjData.timer[i].duration``
(``tests/test_timers.py``). ``mjcb_time`` is one per process: other threads stepping
MuJoCo meanwhile (a Dask worker's other tasks) are not timed either.
"""

from __future__ import annotations

import ctypes
import threading
from collections.abc import Iterator
from contextlib import contextmanager

from ftc.model.native import library

_LOCK = threading.Lock()


class _Open:
    """How many :func:`timers_off` blocks are open, and the callback the first one cleared."""

    depth = 0
    saved: int | None = None


def _callback() -> ctypes.c_void_p | None:
    """``libmujoco``'s ``mjcb_time`` (ctypes, read and written in place), or None where
    the library cannot be loaded."""
    lib = library()
    if lib is None:
        return None
    try:
        return ctypes.c_void_p.in_dll(lib, "mjcb_time")
    except ValueError:  # not exported by this build
        return None


@contextmanager
def timers_off() -> Iterator[None]:
    """Clear MuJoCo's timer callback ``mjcb_time`` for the block (see the module
    docstring); the outermost of nested or concurrent blocks restores it. A no-op where
    ``libmujoco`` cannot be reached through ctypes."""
    cb = _callback()
    if cb is None:
        yield
        return
    with _LOCK:
        if _Open.depth == 0:
            _Open.saved = cb.value
            cb.value = None
        _Open.depth += 1
    try:
        yield
    finally:
        with _LOCK:
            _Open.depth -= 1
            if _Open.depth == 0:
                cb.value, _Open.saved = _Open.saved, None
