"""Actuator faults: what the motor receives given what the controller commands.

Every fault component acts on ``[start, end)`` and is one of

* ``paper``: the additive fault of section 4.2,
  ``f = 1e-2 (-0.05 t + 1.5)`` on [10, 20] s and ``1e-2 (2 + sin(0.1 t))`` on [30, 45] s,
  times ``scale`` (default 1; not in the paper: to drive the actuator into its limit);
* ``step`` / ``bias``: additive constant ``value`` [V];
* ``ramp``: additive ``offset + slope (t - start)``;
* ``sinusoid``: additive ``offset + amplitude sin(frequency (t - start) + phase)``;
* ``loss``: loss of effectiveness, applied = (1 - rho) * commanded;
* ``stuck``: applied = ``value`` (or, without ``value``, the command at onset).

The actuator model is affine in the command, ``u_act = gain(t) u_f + add(t)``, except for
stuck windows, and is evaluated for a whole batch of scenarios from precomputed arrays.
A voltage limit (saturation), when set, clips ``u_act`` last. The command the faults act on
is the controller's ``u_c`` (``= u_f`` in the paper's law; ``sat_V(u_f)`` with the
limit-aware law of :mod:`ftc.control.antiwindup`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from ftc.sim.condition import Trigger

ADDITIVE = ("paper", "step", "bias", "ramp", "sinusoid")
#: The paper fault's own windows [s] (section 4.2), closed: ``paper_fault`` is 0 outside.
PAPER_WINDOWS = ((10.0, 20.0), (30.0, 45.0))
KINDS = (*ADDITIVE, "loss", "stuck")

#: Keys each kind accepts (besides type, start, end).
KIND_KEYS: dict[str, tuple[str, ...]] = {
    "paper": ("scale",),
    "step": ("value",),
    "bias": ("value",),
    "ramp": ("slope", "offset"),
    "sinusoid": ("amplitude", "frequency", "phase", "offset"),
    "loss": ("rho",),
    "stuck": ("value",),
}


@dataclass(frozen=True)
class FaultSpec:
    """One fault component; ``end = inf`` means until the end of the run."""

    type: str
    start: float = 0.0
    end: float = float("inf")
    values: dict[str, float] = field(default_factory=dict)
    #: A condition starting / ending the fault during the run (:mod:`ftc.sim.trigger`);
    #: None: the fault acts on its window ``[start, end)``.
    trigger: Trigger | None = None

    def get(self, key: str, default: float = 0.0) -> float:
        return float(self.values.get(key, default))

    @property
    def window(self) -> tuple[float, float]:
        """Active window; the paper fault's own windows are [10, 20] and [30, 45] s."""
        if self.type == "paper":
            return (max(self.start, 10.0), min(self.end, 45.0))
        return (self.start, self.end)

    @property
    def windows(self) -> tuple[tuple[float, float], ...]:
        """Every window in which the fault acts: for the paper fault its own windows
        [10, 20] and [30, 45] s within ``[start, end)`` (the fault is off between them)."""
        if self.type != "paper":
            return ((self.start, self.end),)
        cut = ((max(self.start, a), min(self.end, b)) for a, b in PAPER_WINDOWS)
        return tuple((a, b) for a, b in cut if a < b)


def paper_fault(t: np.ndarray) -> np.ndarray:
    """The additive actuator fault f(t) of section 4.2 [V]."""
    t = np.asarray(t, dtype=float)
    f = np.zeros_like(t)
    w1 = (t >= 10.0) & (t <= 20.0)
    w2 = (t >= 30.0) & (t <= 45.0)
    f[w1] = 1e-2 * (-0.05 * t[w1] + 1.5)
    f[w2] = 1e-2 * (2.0 + np.sin(0.1 * t[w2]))
    return f


@dataclass
class ActuatorArrays:
    """Precomputed actuator model over a run, each (B, T): ``u_act = gain u_f + add``.

    ``stuck`` marks stuck samples and ``stuck_value`` their value (NaN: hold the command
    at onset, resolved by the engine).
    """

    gain: np.ndarray
    add: np.ndarray
    stuck: np.ndarray
    stuck_value: np.ndarray
    limit: np.ndarray  # (B,), inf when unsaturated

    def apply(self, k: int, u_f: np.ndarray, held: np.ndarray) -> np.ndarray:
        """Actuator input at step ``k`` for commands ``u_f`` (B,); ``held`` is the stuck value."""
        u = self.gain[:, k] * u_f + self.add[:, k]
        s = self.stuck[:, k]
        if s.any():
            u = np.where(s, held, u)
        return np.clip(u, -self.limit, self.limit)


def fault_wave(
    kind: str, get: Callable[[str, float], Any], t: np.ndarray, tau: np.ndarray
) -> Any:
    """The additive value of a fault of kind ``kind`` (one of :data:`ADDITIVE`) at times
    ``t``, ``tau = t - onset``; ``get(key, default)`` gives its values (floats, or arrays
    for a group of faults of that kind evaluated together)."""
    if kind == "paper":
        return get("scale", 1.0) * paper_fault(t)
    if kind in ("step", "bias"):
        return get("value", 0.0)
    if kind == "ramp":
        return get("offset", 0.0) + get("slope", 0.0) * tau
    if kind == "sinusoid":
        return get("offset", 0.0) + get("amplitude", 0.0) * np.sin(
            get("frequency", 1.0) * tau + get("phase", 0.0)
        )
    raise ValueError(f"{kind!r} is not an additive fault")


def fault_arrays(
    faults: list[list[FaultSpec]], t: np.ndarray, limits: np.ndarray
) -> ActuatorArrays:
    """Evaluate every scenario's fault list on the time grid ``t`` (T,)."""
    B, T = len(faults), t.shape[0]
    gain = np.ones((B, T))
    add = np.zeros((B, T))
    stuck = np.zeros((B, T), dtype=bool)
    stuck_value = np.full((B, T), np.nan)
    for b, specs in enumerate(faults):
        for spec in specs:
            if spec.trigger is not None:  # evaluated during the run (ftc.sim.trigger)
                continue
            on = (t >= spec.start) & (t < spec.end)
            tau = t - spec.start
            if spec.type in ADDITIVE:
                add[b] += np.where(on, fault_wave(spec.type, spec.get, t, tau), 0.0)
            elif spec.type == "loss":
                gain[b] *= np.where(on, 1.0 - spec.get("rho"), 1.0)
            elif spec.type == "stuck":
                stuck[b] |= on
                stuck_value[b, on] = spec.values.get("value", np.nan)
    return ActuatorArrays(gain, add, stuck, stuck_value, np.asarray(limits, dtype=float))
