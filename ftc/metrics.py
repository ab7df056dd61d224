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
* ``diverged`` (0/1) and ``diverged_at`` [s] (NaN when the run completed).
"""

from __future__ import annotations

import math

import numpy as np

from ftc.scenario import Criterion
from ftc.trajectory import STATE

OUTPUT_NAMES_FULL = STATE


class MetricAccumulator:
    """Online sums for the metrics of a batch of runs."""

    def __init__(self, B: int, C: np.ndarray, window_start: np.ndarray, dt: float) -> None:
        self.C = C
        self.names = [STATE[int(np.argmax(row))] for row in C]
        self.ws = np.asarray(window_start, dtype=float)
        self.dt = dt
        m, n = C.shape
        self.count = np.zeros(B)
        self.track_sq = np.zeros((B, m))
        self.track_max = np.zeros((B, m))
        self.fault_sq = np.zeros(B)
        self.fault_max = np.zeros(B)
        self.est_sq = np.zeros((B, n))
        self.effort_sq = np.zeros(B)
        self.effort_max = np.zeros(B)
        self.ftc_sq = np.zeros(B)
        self.total = np.zeros(B)
        self.out_time = np.zeros(B)

    def add(self, k, t, alive, x, xr, xhat, u, u_f, u_act, fhat, in_sector) -> None:
        """Accumulate one step (arrays with leading batch axis)."""
        live = alive.astype(float)
        win = live * (t >= self.ws)
        e = (xr - x) @ self.C.T
        f = u_act - u_f
        ef = f - fhat[:, 0]
        self.count += win
        self.track_sq += win[:, None] * e * e
        self.track_max = np.maximum(self.track_max, win[:, None] * np.abs(e))
        self.fault_sq += win * ef * ef
        self.fault_max = np.maximum(self.fault_max, live * np.abs(f))
        es = x - xhat
        self.est_sq += win[:, None] * es * es
        self.total += live
        self.effort_sq += live * u_act * u_act
        self.effort_max = np.maximum(self.effort_max, live * np.abs(u_act))
        dv = u_f - u
        self.ftc_sq += live * dv * dv
        self.out_time += live * (~in_sector) * self.dt

    def results(self, diverged_at: np.ndarray) -> list[dict[str, float]]:
        """Plain per-run metric dictionaries; NaN metrics for diverged runs."""
        out = []
        for b in range(self.count.shape[0]):
            c = max(self.count[b], 1.0)
            tot = max(self.total[b], 1.0)
            r: dict[str, float] = {}
            for j, name in enumerate(self.names):
                r[f"track_rms.{name}"] = math.sqrt(self.track_sq[b, j] / c)
                r[f"track_max.{name}"] = float(self.track_max[b, j])
            r["fault_est_rms"] = math.sqrt(self.fault_sq[b] / c)
            r["fault_max"] = float(self.fault_max[b])
            r["fault_est_rms_rel"] = (
                r["fault_est_rms"] / r["fault_max"] if r["fault_max"] > 0 else math.nan
            )
            for j, name in enumerate(STATE):
                r[f"state_est_rms.{name}"] = math.sqrt(self.est_sq[b, j] / c)
            r["effort_rms"] = math.sqrt(self.effort_sq[b] / tot)
            r["effort_max"] = float(self.effort_max[b])
            r["ftc_effort_rms"] = math.sqrt(self.ftc_sq[b] / tot)
            r["time_out_of_sector"] = float(self.out_time[b])
            dead = not math.isnan(diverged_at[b])
            if dead:
                r = {k: math.nan for k in r}
            r["diverged"] = float(dead)
            r["diverged_at"] = float(diverged_at[b])
            out.append(r)
        return out


def evaluate_criteria(
    criteria: tuple[Criterion, ...], metrics: dict[str, float], others: dict[str, dict]
) -> list[dict]:
    """Evaluate criteria against one run's metrics (``others``: name -> metrics of the
    other runs, for relative criteria). Returns plain dicts with threshold, value, verdict.

    A missing metric or reference run, or a NaN value, fails the criterion.
    """
    out = []
    for c in criteria:
        value = metrics.get(c.metric, math.nan)
        if c.relative_to is None:
            thr = c.threshold
            desc = f"{c.metric} {'<=' if c.op == 'max' else '>='} {thr:g}"
        else:
            ref = others.get(c.relative_to, {}).get(c.metric, math.nan)
            thr = c.factor * ref
            desc = (
                f"{c.metric} {'<=' if c.op == 'max' else '>='} {c.factor:g} x "
                f"{c.metric}[{c.relative_to}]"
            )
        ok = not (math.isnan(value) or math.isnan(thr)) and (
            value <= thr if c.op == "max" else value >= thr
        )
        out.append(
            {
                "metric": c.metric,
                "criterion": desc,
                "threshold": thr,
                "value": value,
                "passed": bool(ok),
                "note": c.note,
            }
        )
    return out
