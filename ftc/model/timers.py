"""MuJoCo's profiler timers, switched off while the engine steps.

MuJoCo times each stage of a step when its timer callback ``mjcb_time`` (a global of
``libmujoco``) is set, reading the clock twice per timed stage, and an RK4 step runs the forward
dynamics four times. The ``mujoco`` Python package sets
``mjcb_time`` to its own high-resolution clock when it is imported (``mujoco.get_mjcb_time``
still says None: that is the Python callback, which the C clock calls when set), so every
``mj_step``, ``mujoco.batch`` and ``rollout`` step of a Python process pays them: measured
here, a Python ``mj_step`` loop of the plant takes 10.9 us per step with the timers and
6.7 us without (``bench/bench_kernel.py``, ``docs/speed.md``).

Nothing in ftc reads ``mjData.timer``, so :func:`timers_off` clears ``mjcb_time`` while
the engine runs (:func:`ftc.sim.engine.run_batch`) and puts back what was there after.
The physics is the same bit for bit: the callback only feeds ``mjData.timer[i].duration``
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
#: How many :func:`timers_off` blocks are open, and the callback the first one cleared.
_STATE: dict[str, int | None] = {"depth": 0, "saved": None}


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
        if _STATE["depth"] == 0:
            _STATE["saved"] = cb.value
            cb.value = None
        _STATE["depth"] = int(_STATE["depth"] or 0) + 1
    try:
        yield
    finally:
        with _LOCK:
            _STATE["depth"] = int(_STATE["depth"] or 0) - 1
            if _STATE["depth"] == 0:
                cb.value = _STATE["saved"]
                _STATE["saved"] = None
