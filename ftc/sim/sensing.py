"""The engine's hooks for sensor faults, conditional triggers and detection metrics.

One object per batch, None when no scenario of the batch uses any of them (the engine
then does none of this work). Per physics step the engine calls :meth:`Sensing.trigger`
(it writes the triggered actuator faults into the current window of actuator arrays), per
sample :meth:`Sensing.measure` with the true outputs (it returns the measurement and what
the controller uses) and
:meth:`Sensing.observe` with the observer's output error and fault estimate; the metrics
of :mod:`ftc.sim.detection` come from :meth:`Sensing.results`.
"""

from __future__ import annotations

import numpy as np

from ftc.sim.actuator import ActuatorArrays, FaultSpec
from ftc.sim.detection import Detector
from ftc.sim.sensor import SensorBank
from ftc.sim.trigger import ActuatorTriggers, TriggerBank

#: At most this many start / end events per triggered fault (then one note).
MAX_TRIGGER_EVENTS = 10


class Sensing:
    """Sensor faults, triggered actuator faults and the detector of a batch of B runs.

    Parameters
    ----------
    faults
        Per run, its actuator faults (the triggered ones run here, the windows of all of
        them say when an actuator fault acts).
    sensors
        The sensor faults, or None when no run has one.
    detector
        The detector, or None when no run is scored.
    """

    def __init__(self, faults: list[list[FaultSpec]], sensors: SensorBank | None,
                 detector: Detector | None) -> None:  # fmt: skip
        self.sensors, self.detector = sensors, detector
        self.B = len(faults)
        self.triggers = None
        if any(f.trigger is not None for fs in faults for f in fs):
            self.triggers = ActuatorTriggers(faults)
        wins = [[w for f in fs if f.trigger is None for w in f.windows] for fs in faults]
        W = max((len(w) for w in wins), default=0)
        self.windows = np.full((self.B, max(W, 1), 2), np.inf)
        for b, w in enumerate(wins):
            if w:
                self.windows[b, : len(w)] = w
        self.act_on: np.ndarray = np.zeros(self.B, dtype=bool)
        self.y_meas: np.ndarray | None = None
        #: Per run, the triggered faults' starts and ends as (t, level, text) events.
        self.events: list[list[tuple[float, str, str]]] = [[] for _ in range(self.B)]
        self._logged: dict[tuple[str, int], int] = {}

    def trigger(self, t: float, x: np.ndarray, act: ActuatorArrays, j: int) -> None:
        """Physics step at time ``t``, true states ``x``: the triggered actuator faults
        acting now are added to column ``j`` of ``act`` (call at every physics step)."""
        w = self.windows
        self.act_on = np.asarray(((t >= w[..., 0]) & (t < w[..., 1])).any(axis=1))
        if self.triggers is not None:
            on = self.triggers.apply(act, j, t, x)
            np.logical_or.at(self.act_on, self.triggers.rows[on], True)
            self._log(t, "fault", self.triggers.bank, self.triggers.specs)

    def measure(
        self, k: int, t: float, y: np.ndarray, x: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The sample at step ``k``, time ``t``: (the measurement y_meas, what the
        controller uses) from the true outputs ``y`` and states ``x`` (call when the
        controller samples)."""
        if self.sensors is None:
            self.y_meas = y
            return y, y
        self.y_meas, y_ctrl = self.sensors.measure(k, t, y, x)
        bank = self.sensors.bank
        if bank is not None:
            self._log(
                t, "sensor fault", bank, [self.sensors.specs[i] for i in self.sensors.trig_idx]
            )
        return self.y_meas, y_ctrl

    def _log(self, t: float, what: str, bank: TriggerBank, specs: list) -> None:
        """Events for the faults of ``bank`` that started or ended at ``t`` (at most
        :data:`MAX_TRIGGER_EVENTS` per fault, then one note)."""
        if not (bank.started.any() or bank.stopped.any()):
            return
        for i in np.flatnonzero(bank.started | bank.stopped):
            n = self._logged.get((what, int(i)), 0) + 1
            self._logged[(what, int(i))] = n
            row, spec = int(bank.rows[i]), specs[i]
            where = f" on {spec.channel}" if what == "sensor fault" else ""
            if n <= MAX_TRIGGER_EVENTS:
                edge = "onset" if bank.started[i] else "end"
                tr = spec.trigger
                if bank.started[i]:
                    cond = f"when {tr.when.text}"
                elif tr.until is not None:
                    cond = f"until {tr.until.text}"
                else:
                    cond = "when no longer holds" if tr.repeat == "every" else "end of its window"
                self.events[row].append(
                    (
                        float(t),
                        "WARN" if bank.started[i] else "INFO",
                        f"{what} {edge}: {spec.type}{where} ({cond})",
                    )
                )
            elif n == MAX_TRIGGER_EVENTS + 1:
                self.events[row].append(
                    (
                        float(t),
                        "INFO",
                        f"{what} {spec.type}{where}: further starts and ends not listed",
                    )
                )

    def observe(self, t: float, alive: np.ndarray, ey: np.ndarray, fhat: np.ndarray) -> None:
        """The observer's output error ``ey`` (B, m) and fault estimate ``fhat`` (B, p)
        at the step of the last :meth:`measure`."""
        if self.detector is None or self.y_meas is None:
            return
        m = ey.shape[1]
        sens = (self.sensors.channel_active(self.B, m) if self.sensors is not None
                else np.zeros((self.B, m), dtype=bool))  # fmt: skip
        self.detector.add(t, alive, ey, fhat[:, 0], np.isnan(self.y_meas), self.act_on, sens)

    def results(self, b: int) -> dict[str, float] | None:
        """Run ``b``'s detection metrics (None without a detector)."""
        return None if self.detector is None else self.detector.results(b)
