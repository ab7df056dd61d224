"""Run metrics, accumulated online over a batch, and pass criteria.

Metric names (all over the evaluation window ``t >= window_start`` unless noted):

* ``track_rms.<y>`` / ``track_max.<y>``: RMS / max |y_r - y| per output (true, noise-free
  outputs C x against the reference model's C x_r);
* ``fault_est_rms``: RMS(f - fhat), f the effective additive fault u_act - u_f;
  ``fault_max``: max |f| over the whole run; ``fault_est_rms_rel`` = their ratio
  (NaN without a fault);
* ``state_est_rms.<x>``: RMS(x - xhat) per state;
* ``effort_rms`` / ``effort_max``: RMS / max |u_act| over the whole run;
  ``ftc_effort_rms``: RMS(u_f - u), the controller's correction;
* ``time_out_of_sector``: seconds with |theta_l| > pi/2 (the T-S model not exact);
* ``track_growth.<y>``: RMS tracking error over the last fifth of the window divided by
  that over the first fifth; ``track_growth_rate.<y>`` = ln(growth) / (time between the
  two fifths' centres) [1/s], an estimate of a slow unstable mode's rate (drift);
* ``diverged`` (0/1) and ``diverged_at`` [s] (NaN when the run completed);
* with the limit-aware law (:mod:`ftc.control.antiwindup`; 0 or NaN without it):
  ``saturated_time`` [s] with ``|u_f| > V`` (the command clipped),
  ``authority_exceeded_time`` [s] with ``|u - K_f fhat| > V`` (the input and the fault
  compensation need more than the limit) and ``authority_exceeded_at``, its first time
  (NaN: never), ``stuck_detected_at`` [s] and ``stuck_value`` [V] (NaN: no stuck actuator
  detected), ``stuck_detected`` (0/1); for every run ``command_max`` = max |u_f| (the
  law's output before any saturation) and ``fault_est_max`` = max |fhat| over the run,
  which stay bounded when nothing winds up. These are kept for a diverged run (up to
  its stop);
* the detection metrics of :mod:`ftc.sim.detection` (``detection.*``,
  ``sensor_fault.*``; NaN for a run without ``[detection]`` or a sensor fault).

The fault ``f`` is taken against the command sent, ``u_c`` (``= u_f`` in the paper's law).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ftc.sim.detection import DETECTION_METRICS
from ftc.sim.trajectory import STATE

#: Metrics measured per output channel ``<kind>.<state>`` (windowed tracking error).
PER_OUTPUT = ("track_rms", "track_max", "track_growth", "track_growth_rate")


def output_names(C: np.ndarray) -> list[str]:
    """The state each row of the output matrix ``C`` measures (its largest entry)."""
    return [STATE[int(np.argmax(row))] for row in C]


def metric_names(C: np.ndarray) -> tuple[str, ...]:
    """Every metric a run with output matrix ``C`` reports, in the order of
    :meth:`MetricAccumulator.results`."""
    per_output = [f"{kind}.{name}" for name in output_names(C) for kind in PER_OUTPUT]
    return (
        *per_output,
        "fault_est_rms",
        "fault_max",
        "fault_est_rms_rel",
        "fault_eq_est_rms",
        "fault_eq_max",
        "fault_eq_est_rms_rel",
        *(f"state_est_rms.{name}" for name in STATE),
        "effort_rms",
        "effort_max",
        "ftc_effort_rms",
        "time_out_of_sector",
        "diverged",
        "diverged_at",
        *LIMIT_METRICS,
        *DETECTION_METRICS,
    )


#: Metrics of the limit-aware law (see the module docstring).
LIMIT_METRICS = (
    "command_max",
    "fault_est_max",
    "saturated_time",
    "authority_exceeded_time",
    "authority_exceeded_at",
    "stuck_detected",
    "stuck_detected_at",
    "stuck_value",
)


class MetricAccumulator:
    """Online sums for the metrics of a batch of runs (a few array ops per step).

    Windowed errors are stacked as ``[y_r - y (m), f - fhat, x - xhat (n), f_eq - fhat]``
    and whole-run signals as ``[u_act, u_f - u, f, f_eq]``, so each step costs two squared
    sums and two running maxima.

    ``f = u_act - u_f`` is the injected actuator fault. ``f_eq`` is the *equivalent
    actuator-channel fault*: everything that makes the plant's input row differ from the
    design model driven by ``u_f``, expressed in volts at the input,
    ``f_eq = B_d^+ ((A_p - A_d) x + B_p u_act) - u_f`` (``A_p, B_p`` the T-S matrices of the
    plant's own parameters, ``A_d, B_d`` those of the design model, vertex 1; ``B^+`` the
    pseudo-inverse, which selects the omega_m row, where no membership enters). It is
    what an observer built on the design model can estimate as a fault: a Ktau error is
    indistinguishable from a loss of effectiveness. With the plant on the design model
    ``f_eq = f``. ``fault_map = (D, b)`` gives ``D = B_d^+ (A_p - A_d)`` (B, n) and
    ``b = B_d^+ B_p`` (B,); None means the plant is the design model. The part of the
    model error outside the input's range (the omega_l row: k/Jl, m g h/Jl) is not in
    ``f_eq``.
    """

    def __init__(
        self,
        B: int,
        C: np.ndarray,
        window_start: np.ndarray,
        dt: float,
        t_end: float | None = None,
        fault_map: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        self.C = C
        self.fault_map = fault_map
        self.names = output_names(C)
        self.ws = np.asarray(window_start, dtype=float)
        self.dt = dt
        m, n = C.shape
        self.m, self.n = m, n
        self.count = np.zeros(B)
        self.win_sq = np.zeros((B, m + 2 + n))
        self.win_max = np.zeros((B, m + 2 + n))
        self.run_sq = np.zeros((B, 4))
        self.run_max = np.zeros((B, 4))
        self.total = np.zeros(B)
        self.out_steps = np.zeros(B)
        # growth windows: the first and the last fifth of [window_start, t_end)
        span = ((self.ws + 1.0 if t_end is None else t_end) - self.ws) / 5.0
        end = self.ws + 5.0 * span
        self.first_end = self.ws + span
        self.last_start = end - span
        self.growth_span = end - span / 2 - (self.ws + span / 2)
        self.first_sq = np.zeros((B, m))
        self.last_sq = np.zeros((B, m))
        self.sat_time = np.zeros(B)
        self.exceed_time = np.zeros(B)
        self.exceed_at = np.full(B, np.nan)
        self.u_f_max = np.zeros(B)
        self.fhat_max = np.zeros(B)
        self.t_now = 0.0
        #: Set by the engine: the per-run detection metrics (:class:`ftc.sim.sensing.Sensing`
        #: ``results``); None: NaN for every run.
        self.detection: Callable[[int], dict[str, float] | None] | None = None
        #: Set by the engine: when a stuck actuator was detected, and its value (NaN: not).
        self.stuck_at = np.full(B, np.nan)
        self.stuck_value = np.full(B, np.nan)

    def add_limits(
        self,
        dt: float,
        alive: np.ndarray,
        exceeded: np.ndarray,
        saturated: np.ndarray,
        u_f: np.ndarray,
        fhat: np.ndarray,
    ) -> None:
        """Accumulate one step of the limit-aware law's flags (B,) bool and of the law's
        output ``u_f`` and fault estimate ``fhat`` (B, p), at the time of the last
        :meth:`add`."""
        live = alive.astype(float)
        np.maximum(self.u_f_max, live * np.abs(u_f), out=self.u_f_max)
        np.maximum(self.fhat_max, live * np.abs(fhat).max(axis=1), out=self.fhat_max)
        self.sat_time += dt * saturated
        self.exceed_time += dt * exceeded
        first = exceeded & np.isnan(self.exceed_at)
        self.exceed_at[first] = self.t_now

    def add(self, t, alive, x, xr, xhat, u, u_f, u_act, fhat, theta_l) -> None:
        """Accumulate one step (arrays with a leading batch axis)."""
        self.t_now = t
        live = alive.astype(float)
        win = live * (t >= self.ws)
        f = u_act - u_f
        if self.fault_map is None:
            f_eq = f
        else:
            D, b_u = self.fault_map
            f_eq = (D * x).sum(axis=1) + b_u * u_act - u_f
        e = np.concatenate(
            [
                (xr - x) @ self.C.T,
                (f - fhat[:, 0])[:, None],
                x - xhat,
                (f_eq - fhat[:, 0])[:, None],
            ],
            axis=1,
        )
        e *= win[:, None]
        self.count += win
        self.win_sq += e * e
        np.maximum(self.win_max, np.abs(e), out=self.win_max)
        r = np.stack([u_act, u_f - u, f, f_eq], axis=1) * live[:, None]
        self.total += live
        self.run_sq += r * r
        np.maximum(self.run_max, np.abs(r), out=self.run_max)
        self.out_steps += live * (np.abs(theta_l) > np.pi / 2)
        track_sq = e[:, : self.m] ** 2
        self.first_sq += (t < self.first_end)[:, None] * track_sq
        self.last_sq += (t >= self.last_start)[:, None] * track_sq

    def results(self, diverged_at: np.ndarray) -> list[dict[str, float]]:
        """Plain per-run metric dictionaries; NaN metrics for diverged runs."""
        m = self.m
        out = []
        for b in range(self.count.shape[0]):
            win_rms = np.sqrt(self.win_sq[b] / max(self.count[b], 1.0))
            run_rms = np.sqrt(self.run_sq[b] / max(self.total[b], 1.0))
            r: dict[str, float] = {}
            for j, name in enumerate(self.names):
                r[f"track_rms.{name}"] = float(win_rms[j])
                r[f"track_max.{name}"] = float(self.win_max[b, j])
                first, last = self.first_sq[b, j], self.last_sq[b, j]
                growth = math.sqrt(last / first) if first > 0 else math.nan
                r[f"track_growth.{name}"] = growth
                r[f"track_growth_rate.{name}"] = (
                    math.log(growth) / self.growth_span[b] if growth > 0 else math.nan
                )
            r["fault_est_rms"] = float(win_rms[m])
            r["fault_max"] = float(self.run_max[b, 2])
            r["fault_est_rms_rel"] = (
                r["fault_est_rms"] / r["fault_max"] if r["fault_max"] > 0 else math.nan
            )
            r["fault_eq_est_rms"] = float(win_rms[m + 1 + self.n])
            r["fault_eq_max"] = float(self.run_max[b, 3])
            r["fault_eq_est_rms_rel"] = (
                r["fault_eq_est_rms"] / r["fault_eq_max"] if r["fault_eq_max"] > 0 else math.nan
            )
            for j, name in enumerate(STATE):
                r[f"state_est_rms.{name}"] = float(win_rms[m + 1 + j])
            r["effort_rms"] = float(run_rms[0])
            r["effort_max"] = float(self.run_max[b, 0])
            r["ftc_effort_rms"] = float(run_rms[1])
            r["time_out_of_sector"] = float(self.out_steps[b] * self.dt)
            dead = not math.isnan(diverged_at[b])
            if dead:
                r = {k: math.nan for k in r}
            r["diverged"] = float(dead)
            r["diverged_at"] = float(diverged_at[b])
            r["command_max"] = float(self.u_f_max[b])
            r["fault_est_max"] = float(self.fhat_max[b])
            r["saturated_time"] = float(self.sat_time[b])
            r["authority_exceeded_time"] = float(self.exceed_time[b])
            r["authority_exceeded_at"] = float(self.exceed_at[b])
            r["stuck_detected"] = float(not math.isnan(self.stuck_at[b]))
            r["stuck_detected_at"] = float(self.stuck_at[b])
            r["stuck_value"] = float(self.stuck_value[b])
            found = self.detection(b) if self.detection is not None else None
            r.update(found if found is not None else dict.fromkeys(DETECTION_METRICS, math.nan))
            out.append(r)
        return out
