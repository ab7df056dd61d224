"""When a run is stopped and marked diverged, and why, in words (both engine loops).

The bounds on the plant state and on the command, and the cause texts of a stop: a MuJoCo
warning, a non-finite value, a state or the command beyond its bound.
"""

from __future__ import annotations

import numpy as np

from ftc.model.plant import X_FROM_FULLPHYSICS, BatchPlant
from ftc.sim.trajectory import STATE

#: A run is stopped and marked diverged when a state leaves these bounds (or is NaN), and
#: also on any non-finite value or MuJoCo warning (see :func:`divergence_cause`).
ANGLE_BOUND = 100.0  # rad
RATE_BOUND = 1.0e3  # rad/s
COMMAND_BOUND = 1.0e4  # V, on u_f: catches controller wind-up behind a saturated actuator


#: The cause of a run stopped on a non-finite input or software state.
NONFINITE_CAUSE = "a non-finite actuator input or controller / observer state"


def divergence_cause(
    b: int, plant: BatchPlant, state: np.ndarray, u_f: np.ndarray, finite: np.ndarray
) -> str:
    """Why run ``b`` of a batch was stopped, in words, from its step's checks.

    In order: a MuJoCo warning (an unstable simulation that MuJoCo reset), a non-finite
    actuator input or software state, a non-finite plant state, a state beyond its bound,
    the command ``u_f`` beyond :data:`COMMAND_BOUND` (:func:`bound_cause`).
    """
    if plant.unstable is not None and plant.unstable[b]:
        return plant.causes.get(b, "MuJoCo reset the simulation")
    if not finite[b]:
        return NONFINITE_CAUSE
    return bound_cause(state[b, X_FROM_FULLPHYSICS], float(u_f[b]))


def bound_cause(x: np.ndarray, u_f: float) -> str:
    """The text of a stop on the bounds: the first plant state of ``x`` (n,) non-finite or
    beyond its bound, else the command ``u_f`` beyond :data:`COMMAND_BOUND`."""
    bounds = (ANGLE_BOUND, RATE_BOUND, ANGLE_BOUND, RATE_BOUND)
    for name, v, lim in zip(STATE, x, bounds, strict=True):
        if not np.isfinite(v):
            return f"non-finite plant state {name}"
        if abs(v) > lim:
            return f"plant state {name} = {v:.4g} beyond +-{lim:g}"
    return f"command u_f = {u_f:.4g} V beyond +-{COMMAND_BOUND:g} V"
