"""The plant's models and data on MuJoCo's C API, for a compiled loop that steps them itself.

A compiled loop that runs each simulation through a whole signal window before the next
(the order of MuJoCo's own ``rollout``: one model and one ``mjData`` stay in the cache)
calls ``mj_setState``, ``mj_step`` and ``mj_getState`` of ``libmujoco`` by address
(:mod:`ftc.sim.kernel`). :class:`NativePlants` makes the C structs it steps with public
API only: each scenario's compiled :class:`mujoco.MjModel` is written to a buffer by
``mujoco.mj_saveModel`` and read back by the C function ``mj_loadModelBuffer`` (the same
model, field for field: the plant steps bit for bit as ``mujoco.batch`` and ``rollout``
step it, ``tests/test_kernel.py``), with one ``mjData`` per scenario from
``mj_makeData``; :meth:`NativePlants.close` frees them (``mj_deleteData``,
``mj_deleteModel``).

A C ``mjData``'s warning counters are not part of its state vector: the loop tells a
MuJoCo warning by its effect on this plant (a reset sets the time to 0 before the step,
as :class:`ftc.model.plant.BatchPlant` sees on its rollout method; a bad control is one
beyond ``mujoco.mjMAXVAL``: :func:`ftc.sim.kernel._run`), and
:func:`ftc.model.plant.step_cause` replays that one step on a Python ``MjData`` for the
warning's text.
"""

from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from ftc.model.plant import CONTROL_SPEC, STATE_SPEC

#: The C functions the compiled loop calls, in the order of :attr:`NativePlants.fns`.
FUNCTIONS = ("mj_step", "mj_setState", "mj_getState")

_LIB: dict[str, Any] = {}


def library() -> Any:
    """``libmujoco`` of the installed ``mujoco`` package (ctypes), or None when it cannot be
    found or lacks a function this module needs (then the engine steps through
    ``mujoco.batch``)."""
    if "lib" not in _LIB:
        _LIB["lib"] = None
        found = sorted(Path(mujoco.__file__).parent.glob("libmujoco.so*"))
        try:
            lib = ctypes.CDLL(str(found[0])) if found else None
            if lib is not None:
                for name in (*FUNCTIONS, "mj_loadModelBuffer", "mj_makeData", "mj_deleteData",
                             "mj_deleteModel"):  # fmt: skip
                    getattr(lib, name)
                lib.mj_loadModelBuffer.restype = ctypes.c_void_p
                lib.mj_loadModelBuffer.argtypes = [ctypes.c_void_p, ctypes.c_int]
                lib.mj_makeData.restype = ctypes.c_void_p
                lib.mj_makeData.argtypes = [ctypes.c_void_p]
                lib.mj_deleteData.argtypes = [ctypes.c_void_p]
                lib.mj_deleteModel.argtypes = [ctypes.c_void_p]
                _LIB["lib"] = lib
        except (OSError, AttributeError):
            _LIB["lib"] = None
    return _LIB["lib"]


class NativePlants:
    """One C ``mjModel`` and ``mjData`` per scenario, made from the scenarios' models.

    Attributes
    ----------
    models
        The Python models they were made from (to replay a step for a warning's text).
    maddr, daddr
        (B,) int64, the structs' addresses.
    fns
        (3,) int64, the addresses of :data:`FUNCTIONS`.
    specs
        (2,) int64: the state spec of the rows' first five columns (time, qpos, qvel:
        ``STATE_SPEC``), and that of the whole row (with ctrl and qfrc_applied: in
        MuJoCo's order of state components the inputs follow qvel, and the components
        between and after them are empty for this plant; checked by size).
    timestep
        (B,) each model's time step.
    """

    def __init__(self, models: list[mujoco.MjModel]) -> None:
        lib = library()
        if lib is None:
            raise RuntimeError("libmujoco is not available")
        self._lib = lib
        self.models = list(models)
        self._maddr: list[int] = []
        self._daddr: list[int] = []
        try:
            for m in self.models:
                buf = np.zeros(mujoco.mj_sizeModel(m), dtype=np.uint8)
                mujoco.mj_saveModel(m, None, buf)
                mp = lib.mj_loadModelBuffer(buf.ctypes.data, buf.size)
                if not mp:
                    raise RuntimeError("mj_loadModelBuffer refused a model")
                self._maddr.append(mp)
                dp = lib.mj_makeData(mp)
                if not dp:
                    raise RuntimeError("mj_makeData failed")
                self._daddr.append(dp)
        except BaseException:
            self.close()
            raise
        self.maddr = np.array(self._maddr, dtype=np.int64)
        self.daddr = np.array(self._daddr, dtype=np.int64)
        self.fns = np.array([ctypes.cast(getattr(lib, f), ctypes.c_void_p).value
                             for f in FUNCTIONS], dtype=np.int64)  # fmt: skip
        self.specs = np.array([int(STATE_SPEC), int(STATE_SPEC | CONTROL_SPEC)], dtype=np.int64)
        for m in self.models:  # the rows' layout: time, qpos, qvel | ctrl, qfrc_applied
            sizes = (mujoco.mj_stateSize(m, STATE_SPEC),
                     mujoco.mj_stateSize(m, STATE_SPEC | CONTROL_SPEC))  # fmt: skip
            if sizes != (5, 8):
                self.close()
                raise RuntimeError(f"state sizes {sizes}, the rows need (5, 8)")
        self.timestep = np.array([m.opt.timestep for m in self.models], dtype=float)

    def close(self) -> None:
        """Free the C structs (idempotent)."""
        for dp in self._daddr:
            self._lib.mj_deleteData(dp)
        for mp in self._maddr:
            self._lib.mj_deleteModel(mp)
        self._daddr, self._maddr = [], []

    def __enter__(self) -> NativePlants:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def available() -> bool:
    """True when the C functions of this module can be called (see :func:`library`)."""
    return library() is not None
