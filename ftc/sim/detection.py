"""Fault detection and isolation metrics, accumulated online over a batch.

The benchmarks of fault diagnosis (DAMADICS, NASA ADAPT) score a diagnoser by a residual,
a threshold and what the alarms do around the fault's onset. Here (docs/sensing.md):

* residuals, normalised per channel: ``r_0 = |fhat| / s_f`` (the observer's actuator
  fault estimate, (7)) and ``r_i = |e_y,i| / s_i`` for every output ``i`` (the observer's
  output error ``e_y = y_meas - C xhat``); a missing sample (NaN) gives ``r_i = inf``;
* the scales ``s_f, s_i``: fixed (the paper's loop, :data:`EY_RMS`, :data:`FHAT_RMS`,
  or ``[detection] scale``) or calibrated: the residual's RMS over a fault-free window
  ``calibrate = [t0, t1)`` of the run (by default at a control period or with a delay),
  nothing scored before ``t1``;
* an alarm on channel ``i`` when ``r_i > threshold`` for ``persist`` seconds in a row
  (the run of crossings that persists; it starts at the first crossing of that run);
* ``detection.onset``: the first step any fault acts (actuator or sensor, triggered or
  not); the run counters restart there, so an alarm counted as a detection starts at or
  after the onset;
* ``detection.delay`` = start of the first alarm after the onset - onset [s],
  ``detection.alarm_at`` = when that alarm is raised (its start + persist);
  ``detection.detected`` 0/1;
* ``detection.false_alarms``: alarms (episodes of any channel in alarm) starting on the
  fault-free stretch ``[start, onset)`` (the whole run without a fault) and
  ``detection.false_alarm_rate``: the fraction of that stretch in alarm (DAMADICS' false
  detection rate);
* isolation, ``isolate_after`` seconds after the detection (or at the last step): the
  output channel in alarm with the largest residual (a sensor fault), else the fault
  estimate's (an actuator fault); ``detection.isolation`` = 0 for the actuator, ``i``
  (1-based row of ``C``) for sensor ``i``, NaN when nothing is detected or no channel is
  in alarm then (a missing sample at the detection isolates its sensor at once);
  ``detection.isolated`` = 1 when that names the faulty location of the onset,
  ``detection.isolated_kind`` = 1 when it names the right kind (actuator or a sensor);
* ``sensor_fault.fhat_rms`` / ``sensor_fault.fhat_max`` [V]: the fault estimate while a
  sensor fault and no actuator fault acts: all of it is misattributed to the actuator.

Metrics undefined for a run (no fault: delay, isolation; no sensor fault: the
``sensor_fault.*``) are NaN, as are all of them for a run without detection.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: The metric names of this module (see the module docstring).
DETECTION_METRICS = (
    "detection.onset",
    "detection.detected",
    "detection.delay",
    "detection.alarm_at",
    "detection.false_alarms",
    "detection.false_alarm_rate",
    "detection.isolation",
    "detection.isolated",
    "detection.isolated_kind",
    "sensor_fault.fhat_rms",
    "sensor_fault.fhat_max",
)

#: Fault-free RMS of ``e_y`` per state and of ``fhat`` [rad, rad/s, V], measured on the
#: paper's scenario (disturbance std 1 held 10 ms, no noise, t in [2, 10) s, design
#: gains, controller on and off alike): the default residual scales of the paper's loop
#: (controller at every step, no delay), times the disturbance's std and combined with
#: the measurement noise (:func:`default_scales`); other loops calibrate theirs.
EY_RMS = {"theta_m": 4.65e-4, "omega_m": 3.5e-5, "theta_l": 4.66e-4, "omega_l": 1.9e-5}
FHAT_RMS = 3.3e-4
#: Smallest default scale: a run without disturbance or noise still has a finite one.
SCALE_FLOOR = 1e-6
#: Defaults of ``[detection]``.
THRESHOLD = 5.0
PERSIST = 0.02
ISOLATE_AFTER = 2.0
#: Shortest calibration window [s] (``[detection] calibrate``; docs/sensing.md, "Scales").
CALIBRATE_MIN = 1.0


@dataclass(frozen=True)
class DetectionSpec:
    """The ``[detection]`` table: residual scales (None: the defaults), threshold,
    persistence [s], start of the scored stretch [s], isolation delay [s] and the
    calibration window ``[t0, t1)`` [s] (None: the fixed scales of the paper's loop; the
    parser sets the default window of a loop at a period or with a delay)."""

    threshold: float = THRESHOLD
    persist: float = PERSIST
    start: float = 0.0
    isolate_after: float = ISOLATE_AFTER
    scale: tuple[float, ...] | None = None
    fhat_scale: float | None = None
    calibrate: tuple[float, float] | None = None


def default_scales(
    channels: list[str], d_std: float, noise_std: tuple[float, ...]
) -> tuple[np.ndarray, float]:
    """The default scales ``s_i`` of ``e_y`` (m,) and ``s_f`` of ``fhat``:
    ``sqrt((EY_RMS d_std)^2 + noise^2)`` (at least :data:`SCALE_FLOOR`)."""
    noise = np.asarray(noise_std, dtype=float) if noise_std else np.zeros(len(channels))
    s = np.hypot([EY_RMS[c] * d_std for c in channels], noise)
    return np.maximum(s, SCALE_FLOOR), max(FHAT_RMS * d_std, SCALE_FLOOR)


class Detector:
    """Online detection metrics of a batch (see the module docstring).

    Parameters
    ----------
    enabled
        (B,) whether each run is scored (the others report NaN).
    scale
        (B, 1 + m) residual scales ``[s_f, s_1 .. s_m]``; NaN: calibrated on the run's
        window ``calibrate``.
    threshold, persist, start, isolate_after
        (B,) the ``[detection]`` values (``persist`` in seconds).
    calibrate
        (B, 2) the calibration windows ``[t0, t1)`` [s] (NaN: none). A NaN scale becomes
        the RMS of its residual over the window's steps (missing samples left out, at
        least :data:`SCALE_FLOOR`), and nothing is scored before ``t1``.
    dt
        The step [s].
    t_last
        The time of the run's last step: a fault detected less than ``isolate_after``
        before it is isolated there.
    """

    def __init__(self, enabled: np.ndarray, scale: np.ndarray, threshold: np.ndarray,
                 persist: np.ndarray, start: np.ndarray, isolate_after: np.ndarray,
                 dt: float, t_last: float = math.inf,
                 calibrate: np.ndarray | None = None) -> None:  # fmt: skip
        B, c = scale.shape
        self.enabled, self.thr = enabled.astype(bool), threshold[:, None]
        self.P = np.maximum(1, np.round(persist / dt)).astype(int)[:, None]
        self.iso_after, self.dt, self.t_last = isolate_after, dt, t_last
        self.cal = np.full((B, 2), np.nan) if calibrate is None else calibrate
        self.to_cal = np.isnan(scale) & ~np.isnan(self.cal[:, :1])
        self.scale = np.where(np.isnan(scale), np.inf, scale)  # inf: r = 0 until calibrated
        self.start = np.fmax(start, self.cal[:, 1])  # scored from the window's end
        self.cal_sq, self.cal_n = np.zeros((B, c)), np.zeros((B, c))
        self.run = np.zeros((B, c), dtype=int)
        self.alarm: np.ndarray = np.zeros(B, dtype=bool)
        self.onset = np.full(B, np.nan)
        self.where = np.full(B, np.nan)  # faulty location at the onset (0: actuator)
        self.delay = np.full(B, np.nan)
        self.alarm_at = np.full(B, np.nan)
        self.iso = np.full(B, np.nan)
        self.iso_done = np.zeros(B, dtype=bool)
        self.free_steps = np.zeros(B)
        self.free_alarm = np.zeros(B)
        self.false_alarms = np.zeros(B)
        self.sf_sq = np.zeros(B)
        self.sf_n = np.zeros(B)
        self.sf_max = np.zeros(B)
        self.any_sensor = np.zeros(B, dtype=bool)

    def add(self, t: float, alive: np.ndarray, ey: np.ndarray, fhat: np.ndarray,
            missing: np.ndarray, act_on: np.ndarray, sens_on: np.ndarray) -> None:  # fmt: skip
        """One step: output error ``ey`` (B, m), fault estimate ``fhat`` (B,), missing
        samples (B, m), actuator faults acting (B,), sensor faults acting (B, m)."""
        if self.to_cal.any():
            self._calibrate(t, alive, np.concatenate([fhat[:, None], ey], axis=1))
        live = alive & self.enabled & (t >= self.start)
        faulty = act_on | sens_on.any(axis=1)
        new = faulty & np.isnan(self.onset) & live
        if new.any():
            self.onset[new] = t
            loc = np.where(act_on, 0, 1 + np.argmax(sens_on, axis=1))
            self.where[new] = loc[new]
            self.run[new] = 0
            self.alarm[new] = False
        r = np.abs(np.concatenate([fhat[:, None], ey], axis=1)) / self.scale
        r[:, 1:][missing] = np.inf
        over = (r > self.thr) & live[:, None]
        self.run = np.where(over, self.run + 1, 0)
        confirmed = self.run >= self.P
        alarm = np.asarray(confirmed.any(axis=1))
        rise = alarm & ~self.alarm
        self.alarm = alarm
        free = live & np.isnan(self.onset)
        self.free_steps += free
        self.free_alarm += free & alarm
        self.false_alarms += free & rise
        after = live & ~np.isnan(self.onset)
        hit = after & rise & np.isnan(self.delay)
        if hit.any():
            self.alarm_at[hit] = t
            steps = np.round((t - self.onset[hit]) / self.dt) - (self.P[hit, 0] - 1)
            self.delay[hit] = np.maximum(steps, 0.0) * self.dt  # on the step grid
            flagged = hit & missing.any(axis=1)  # a missing sample names its sensor at once
            self.iso[flagged] = 1 + np.argmax(missing[flagged], axis=1)
            self.iso_done |= flagged
        late = (t >= self.alarm_at + self.iso_after) | (t >= self.t_last)
        due = after & ~np.isnan(self.delay) & ~self.iso_done & late
        if due.any():
            self.iso_done |= due
            score = np.where(confirmed[:, 1:], r[:, 1:], -np.inf)
            sensor = confirmed[:, 1:].any(axis=1)
            pick = np.where(sensor, 1 + np.argmax(score, axis=1), np.where(confirmed[:, 0], 0, -1))
            self.iso[due] = np.where(pick[due] >= 0, pick[due], np.nan)
        mis = live & sens_on.any(axis=1) & ~act_on
        self.any_sensor |= mis
        self.sf_sq += mis * fhat**2
        self.sf_n += mis
        np.maximum(self.sf_max, np.where(mis, np.abs(fhat), 0.0), out=self.sf_max)

    def _calibrate(self, t: float, alive: np.ndarray, res: np.ndarray) -> None:
        """Accumulate the residuals ``res`` (B, 1 + m) of the runs inside their window;
        at its end set the scales to be calibrated to the RMS."""
        inside = alive & self.enabled & (t >= self.cal[:, 0]) & (t < self.cal[:, 1])
        if inside.any():
            ok = np.isfinite(res) & inside[:, None]
            self.cal_sq += np.where(ok, res, 0.0) ** 2
            self.cal_n += ok
        done = self.to_cal & (t >= self.cal[:, 1:])
        if done.any():
            rms = np.sqrt(self.cal_sq / np.maximum(self.cal_n, 1))
            self.scale = np.where(done, np.maximum(rms, SCALE_FLOOR), self.scale)
            self.to_cal &= ~done

    def results(self, b: int) -> dict[str, float]:
        """Run ``b``'s metrics (:data:`DETECTION_METRICS`)."""
        if not self.enabled[b]:
            return dict.fromkeys(DETECTION_METRICS, math.nan)
        faulty = not math.isnan(self.onset[b])
        det = not math.isnan(self.delay[b])
        iso = float(self.iso[b])
        free = self.free_steps[b]
        sens = bool(self.any_sensor[b])
        return {
            "detection.onset": float(self.onset[b]),
            "detection.detected": float(det) if faulty else math.nan,
            "detection.delay": float(self.delay[b]),
            "detection.alarm_at": float(self.alarm_at[b]),
            "detection.false_alarms": float(self.false_alarms[b]),
            "detection.false_alarm_rate": float(self.free_alarm[b] / free) if free else math.nan,
            "detection.isolation": iso,
            "detection.isolated": (
                float(iso == self.where[b])
                if faulty and not math.isnan(iso)
                else (0.0 if faulty else math.nan)
            ),
            "detection.isolated_kind": (
                float((iso == 0) == (self.where[b] == 0))
                if faulty and not math.isnan(iso)
                else (0.0 if faulty else math.nan)
            ),
            "sensor_fault.fhat_rms": math.sqrt(self.sf_sq[b] / self.sf_n[b]) if sens else math.nan,
            "sensor_fault.fhat_max": float(self.sf_max[b]) if sens else math.nan,
        }


def isolation_name(code: float, channels: list[str]) -> str:
    """``detection.isolation`` in words: ``actuator``, ``sensor <state>`` or ``-``."""
    if math.isnan(code):
        return "-"
    return "actuator" if code == 0 else f"sensor {channels[int(code) - 1]}"


def format_detection(runs: list[dict]) -> str:
    """The printed detection summary of ``ftc validate``: one line per scored run (runs
    whose ``detection.false_alarms`` is a number), "" when none is scored."""
    lines = []
    for run in runs:
        m = {k: math.nan if v is None else v for k, v in run["metrics"].items()}
        if math.isnan(m.get("detection.false_alarms", math.nan)):
            continue
        chans = [k.removeprefix("track_rms.") for k in m if k.startswith("track_rms.")]
        delay = m["detection.delay"]
        found = "no fault" if math.isnan(m["detection.onset"]) else (
            f"onset {m['detection.onset']:.3f} s, "
            + ("not detected" if math.isnan(delay) else f"delay {delay * 1e3:.0f} ms")
        )  # fmt: skip
        iso = isolation_name(m["detection.isolation"], chans)
        mis = m["sensor_fault.fhat_max"]
        lines.append(
            f"  {run['name']}: {found}, isolated: {iso}, false alarms "
            f"{m['detection.false_alarms']:.0f} ({100 * m['detection.false_alarm_rate']:.2f} % "
            "of the fault-free time)"
            + ("" if math.isnan(mis) else f", fhat under the sensor fault up to {mis:.3g} V")
        )
    if not lines:
        return ""
    return "\n\nfault detection (docs/sensing.md):\n" + "\n".join(lines)
