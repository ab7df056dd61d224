"""Conditional fault triggers: their batched evaluation during a run.

A fault (``[[fault]]`` at the actuator or ``[[sensor_fault]]``) may carry

* ``when = "<condition>"``: the fault starts at the first step ``t_k`` (inside its window
  ``[start, end)``) at which the condition holds on the true plant state ``x(t_k)``;
* ``until = "<condition>"``: it ends at the first later step at which that holds;
* ``repeat = "once"`` (default) or ``"every"``: once, the fault acts in its first
  activation only; every, it re-arms after each end and starts again at the next step
  ``when`` holds. Without ``until`` a ``once`` fault stays on to the end of its window
  and an ``every`` fault is on exactly at the steps where ``when`` holds.

A ramp's ``t - start``, a sinusoid's phase and a stuck fault's value at onset are taken
from the activation instant (each activation restarts them).

The condition language and the parsing of these keys are :mod:`ftc.sim.condition`.
Conditions are evaluated for the whole batch at once (one evaluation
per distinct condition text per step, whatever the number of scenarios).
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np

from ftc.sim.actuator import ADDITIVE, ActuatorArrays, FaultSpec, fault_wave
from ftc.sim.condition import Condition, Trigger
from ftc.sim.trajectory import STATE


class TriggerBank:
    """The activation state of F triggered faults of a batch, advanced once per step.

    Parameters
    ----------
    rows
        (F,) the batch row of each fault.
    triggers
        (F,) their triggers.
    windows
        (F, 2) their windows ``[start, end)`` [s].
    """

    def __init__(self, rows: np.ndarray, triggers: list[Trigger], windows: np.ndarray) -> None:
        self.rows = np.asarray(rows, dtype=int)
        self.start, self.end = windows[:, 0], windows[:, 1]
        F = self.rows.shape[0]
        conds: dict[str, Condition] = {}
        for tr in triggers:
            for c in (tr.when, tr.until):
                if c is not None:
                    conds.setdefault(c.text, c)
        self.conds = list(conds.values())
        index = {c.text: i for i, c in enumerate(self.conds)}
        self.when = np.array([index[tr.when.text] for tr in triggers], dtype=int)
        self.until = np.array(
            [-1 if tr.until is None else index[tr.until.text] for tr in triggers], dtype=int
        )
        self.every = np.array([tr.repeat == "every" for tr in triggers], dtype=bool)
        self.active = np.zeros(F, dtype=bool)
        self.done = np.zeros(F, dtype=bool)
        self.t_on = np.full(F, np.nan)
        #: (F,) the first activation time of each fault (NaN: never started).
        self.first_on = np.full(F, np.nan)
        self.started = self.stopped = np.zeros(F, dtype=bool)

    def update(self, t: float, x: np.ndarray) -> np.ndarray:
        """Advance to step ``t`` on the true states ``x`` (B, 4); the (F,) active mask."""
        env = {"t": np.float64(t), **{s: x[:, i] for i, s in enumerate(STATE)}}
        held = np.stack([np.broadcast_to(c(env), x.shape[:1]) for c in self.conds])  # (C, B)
        when = held[self.when, self.rows]
        until = np.where(self.until >= 0, held[np.maximum(self.until, 0), self.rows], False)
        inside = (t >= self.start) & (t < self.end)
        level = self.every & (self.until < 0)  # on exactly while `when` holds
        stop = self.active & ((self.until >= 0) & until | level & ~when)
        self.done |= stop & ~self.every
        start = ~self.active & ~self.done & when
        was = self.active
        self.active = (self.active & ~stop | start) & inside
        #: (F,) the faults that started / ended at this step.
        self.started, self.stopped = self.active & ~was, was & ~self.active
        self.t_on = np.where(start & inside, t, self.t_on)
        self.first_on = np.where(np.isnan(self.first_on) & self.active, t, self.first_on)
        return self.active


class ActuatorTriggers:
    """The triggered actuator faults (``[[fault]]`` with ``when``) of a batch.

    Their effect is added to the precomputed actuator arrays of the current signal window
    in place, step by step (:meth:`apply`), combining with the untriggered faults as
    :func:`ftc.sim.actuator.fault_arrays` combines faults: losses multiply the gain,
    additive faults add, a stuck fault overrides.
    """

    def __init__(self, faults: list[list[FaultSpec]]) -> None:
        pairs = [(b, f) for b, fs in enumerate(faults) for f in fs if f.trigger is not None]
        self.rows = np.array([b for b, _ in pairs], dtype=int)
        self.specs = [f for _, f in pairs]
        windows = np.array([[f.start, f.end] for f in self.specs]).reshape(-1, 2)
        self.bank = TriggerBank(self.rows, [f.trigger for f in self.specs], windows)  # type: ignore[misc]
        self.groups = group_kinds(self.specs)

    def apply(self, act: ActuatorArrays, j: int, t: float, x: np.ndarray) -> np.ndarray:
        """Add the triggered faults active at ``t`` to column ``j`` of ``act``; the (F,)
        active mask."""
        on = self.bank.update(t, x)
        tau = t - self.bank.t_on
        for kind, idx, get in self.groups:
            live = idx[on[idx]]
            if live.size == 0:
                continue
            rows = self.rows[live]
            if kind in ADDITIVE:
                sub = live_get(get, on[idx])
                wave = np.broadcast_to(fault_wave(kind, sub, np.full(live.size, t), tau[live]),
                                       live.shape)  # fmt: skip
                np.add.at(act.add[:, j], rows, wave)
            elif kind == "loss":
                np.multiply.at(act.gain[:, j], rows, 1.0 - live_get(get, on[idx])("rho", 0.0))
            elif kind == "stuck":
                act.stuck[rows, j] = True
                act.stuck_value[rows, j] = live_get(get, on[idx])("value", np.nan)
        return on


Getter = Callable[[str, float], np.ndarray]


def group_kinds(specs: list) -> list[tuple[str, np.ndarray, Getter]]:
    """Faults grouped by kind: (kind, their indices (G,), ``get(key, default)`` giving
    a (G,) array of that value), so that each kind is evaluated once per step for all its
    faults (no loop over scenarios)."""
    out: list[tuple[str, np.ndarray, Getter]] = []
    for kind in dict.fromkeys(s.type for s in specs):
        idx = np.array([i for i, s in enumerate(specs) if s.type == kind], dtype=int)
        members = [specs[i] for i in idx]

        def get(key: str, default: float, members: list = members) -> np.ndarray:
            return np.array([float(m.values.get(key, default)) for m in members])

        out.append((kind, idx, functools.cache(get)))
    return out


def live_get(get: Getter, mask: np.ndarray) -> Getter:
    """``get`` restricted to the faults of ``mask``."""
    return lambda key, default: get(key, default)[mask]
