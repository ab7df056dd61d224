"""Column names of a run's trajectory table (one row per physics step).

A trajectory is plain data: ``dict[str, numpy.ndarray]``, every column of shape ``(T,)``
for one run, or ``(B, T)`` for a batch of runs. Row ``k`` holds the signals at
``t = k * dt``: the plant state measured at that instant, and the inputs applied over
``[t, t + dt)`` (so the last row's inputs are those of the final step). With a control
period (``[controller] period``) the controller's columns (references, estimates, ``u``,
``u_f``, ``u_c``, ``fhat``, ``xi``, memberships) hold their values of the last control
instant, and ``f`` is ``u_act`` minus the command the actuator received
(``docs/timing.md``).
"""

from __future__ import annotations

STATE = ("theta_m", "omega_m", "theta_l", "omega_l")

#: All columns, in table order, with their meaning.
COLUMNS: dict[str, str] = {
    "t": "time [s]",
    **{s: f"plant state {s} (MuJoCo) [rad, rad/s]" for s in STATE},
    **{f"ref_{s}": f"reference model (5) state {s}" for s in STATE},
    **{f"est_{s}": f"observer (7) estimate of {s}" for s in STATE},
    "u": "nominal input u(t) [V]",
    "u_f": "PID-FTTC law (8) output [V] (equals u when the controller is off)",
    "u_act": "actuator input the plant received [V] (after fault and saturation)",
    "f": "effective additive actuator fault u_act - u_c [V] (u_c = u_f without anti-windup)",
    "fhat": "observer fault estimate [V]",
    "d": "disturbance d(t) (held over its period)",
    "xi": "premise sin(theta_l)/theta_l from the measured link angle",
    "mu_1": "membership of vertex 1 (xi at its upper bound), clipped to [0, 1]",
    "mu_2": "membership of vertex 2",
    "in_sector": "1 when |theta_l| <= pi/2 (the T-S model is exact), else 0",
    "u_c": "command sent to the actuator [V]: sat_V(u_f) with anti-windup, else u_f",
}

#: The measured outputs (docs/sensing.md), after :data:`COLUMNS` in the engine's table;
#: kept in a run's trajectory only when they can differ from the true state (a sensor
#: fault or measurement noise: :func:`ftc.suite.batch.run_scenarios`).
MEASURED: dict[str, str] = {
    f"y_{s}": f"measurement of {s} the controller got (with its sensor faults and noise; "
    "NaN: a missing sample, or a state not measured)"
    for s in STATE
}
