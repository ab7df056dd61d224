"""Sensor faults: what the controller measures given the true outputs, for a batch.

Each ``[[sensor_fault]]`` acts on one output channel (a row of ``C``: ``theta_m``,
``omega_m``, ``theta_l`` and, with ``outputs = "full"``, ``omega_l``) on ``[start, end)``
or when its trigger holds (:mod:`ftc.sim.trigger`), and is one of

* ``bias``: ``y + value``;
* ``drift``: ``y + offset + slope (t - t_on)`` (a ramp from the onset ``t_on``);
* ``scale``: ``gain y``;
* ``stuck``: the sensor reads ``value`` (without ``value``: its last sample before the
  onset);
* ``dropout``: samples missing; ``mode = "hold"`` (default) repeats the last sample
  before the onset (a silent stale value), ``mode = "nan"`` delivers NaN (the sample
  flagged missing);
* ``noise``: a burst of extra zero-mean Gaussian noise of standard deviation ``std``,
  drawn from a generator of its own (``seed``, default the scenario's seed and the
  fault's index), so the same file gives the same burst whatever the batch.

Faults on one channel compose in that order: scale, then the additive ones (bias, drift,
noise), then stuck and dropout, which override. The measurement noise of ``[noise]`` is
part of the true sensor (added before the faults).

What the controller does with a NaN: it treats it as a missing sample and uses its last
valid measurement of that channel (a zero-order hold of the sensor), so the observer is
never fed a NaN. The measurement ``y_meas`` (with NaN) is recorded in the trajectory
columns ``y_<state>``; the true state stays in ``<state>``. The plant never sees a sensor
fault. Not in the paper (its section 4 measures every state perfectly).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ftc.sim.actuator import fault_wave
from ftc.sim.condition import Trigger
from ftc.sim.metrics import output_names
from ftc.sim.trajectory import STATE
from ftc.sim.trigger import TriggerBank, group_kinds, live_get

SENSOR_KINDS = ("bias", "drift", "scale", "stuck", "dropout", "noise")
#: Keys each kind accepts (besides type, channel, start, end and the trigger keys).
SENSOR_KEYS: dict[str, tuple[str, ...]] = {
    "bias": ("value",),
    "drift": ("slope", "offset"),
    "scale": ("gain",),
    "stuck": ("value",),
    "dropout": ("mode",),
    "noise": ("std", "seed"),
}
DROPOUT_MODES = ("hold", "nan")
#: The additive sensor kinds and the actuator fault kind giving their value
#: (:func:`ftc.sim.actuator.fault_wave`).
_WAVE = {"bias": "bias", "drift": "ramp"}
#: Noise bursts are drawn in blocks of this many steps.
NOISE_BLOCK = 1000


@dataclass(frozen=True)
class SensorFaultSpec:
    """One sensor fault on output ``channel``; ``end = inf``: to the end of the run."""

    type: str
    channel: str
    start: float = 0.0
    end: float = float("inf")
    values: dict[str, float] = field(default_factory=dict)
    mode: str = "hold"  # dropout: "hold" or "nan"
    trigger: Trigger | None = None

    def get(self, key: str, default: float = 0.0) -> float:
        return float(self.values.get(key, default))


class SensorBank:
    """The sensor faults of a batch, evaluated for all scenarios at each step.

    Parameters
    ----------
    faults
        Per scenario, its sensor faults.
    channels
        The output names, in the order of the rows of ``C``.
    seeds
        (B,) the scenarios' seeds (the default seed of a noise burst).
    """

    def __init__(self, faults: list[list[SensorFaultSpec]], channels: list[str],
                 seeds: list[int]) -> None:  # fmt: skip
        pairs = [(b, i, f) for b, fs in enumerate(faults) for i, f in enumerate(fs)]
        self.specs = [f for _, _, f in pairs]
        self.rows = np.array([b for b, _, _ in pairs], dtype=int)
        self.ch = np.array([channels.index(f.channel) for f in self.specs], dtype=int)
        F = len(self.specs)
        self.start = np.array([f.start for f in self.specs])
        self.end = np.array([f.end for f in self.specs])
        self.trig_idx = np.array([i for i, f in enumerate(self.specs) if f.trigger], dtype=int)
        self.bank = None
        if self.trig_idx.size:
            trig = [t for i in self.trig_idx if (t := self.specs[i].trigger) is not None]
            win = np.stack([self.start[self.trig_idx], self.end[self.trig_idx]], axis=1)
            self.bank = TriggerBank(self.rows[self.trig_idx], trig, win)
        self.groups = group_kinds(self.specs)
        self.nan = np.array([f.type == "dropout" and f.mode == "nan" for f in self.specs])
        self.rng = [
            np.random.default_rng(
                np.random.SeedSequence([int(f.values.get("seed", seeds[b])), 15, i])
            )  # fmt: skip
            if f.type == "noise"
            else None
            for b, i, f in pairs
        ]
        self.draws = np.zeros((F, 0))
        self.k0 = 0
        self.was_on = np.zeros(F, dtype=bool)
        self.held = np.zeros(F)
        self.last_valid: np.ndarray | None = None
        #: (F,) whether each fault acts at the current step.
        self.active = np.zeros(F, dtype=bool)

    def _noise(self, k: int, idx: np.ndarray) -> np.ndarray:
        """The standard normal draws of the noise faults ``idx`` at step ``k``."""
        if k - self.k0 >= self.draws.shape[1] or k < self.k0:
            self.k0 = k - k % NOISE_BLOCK
            self.draws = np.zeros((len(self.specs), NOISE_BLOCK))
            for i in np.flatnonzero([r is not None for r in self.rng]):
                self.draws[i] = self.rng[i].standard_normal(NOISE_BLOCK)  # type: ignore[union-attr]
        return self.draws[idx, k - self.k0]

    def measure(
        self, k: int, t: float, y: np.ndarray, x: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The measurement ``y_meas`` (B, m) at step ``k`` (time ``t``) of true outputs
        ``y`` (with their measurement noise) and true states ``x``, and what the
        controller uses: ``y_meas`` with every NaN replaced by the channel's last valid
        sample."""
        if self.last_valid is None:
            self.last_valid = y.copy()
        on = (t >= self.start) & (t < self.end)
        tau = t - self.start
        if self.bank is not None:
            trig_on = self.bank.update(t, x)
            on[self.trig_idx] = trig_on
            tau[self.trig_idx] = t - self.bank.t_on
        self.active = on
        y_meas = y.copy()
        for kind in ("scale", "bias", "drift", "noise"):  # the order of the module docstring
            for g_kind, idx, get in self.groups:
                if g_kind != kind or not on[idx].any():
                    continue
                mask = on[idx]
                live, sub = idx[mask], live_get(get, mask)
                where = (self.rows[live], self.ch[live])
                if kind == "scale":
                    np.multiply.at(y_meas, where, sub("gain", 1.0))
                elif kind == "noise":
                    np.add.at(y_meas, where, sub("std", 0.0) * self._noise(k, live))
                else:
                    wave = fault_wave(_WAVE[kind], sub, np.full(live.size, t), tau[live])
                    np.add.at(y_meas, where, np.broadcast_to(wave, live.shape))
        for g_kind, idx, get in self.groups:
            if g_kind not in ("stuck", "dropout"):
                continue
            mask = on[idx]
            onset = idx[mask & ~self.was_on[idx]]
            if onset.size:
                last = self.last_valid[self.rows[onset], self.ch[onset]]
                value = get("value", np.nan)[mask & ~self.was_on[idx]]
                self.held[onset] = np.where(np.isnan(value), last, value)
            live = idx[mask]
            y_meas[self.rows[live], self.ch[live]] = self.held[live]
        drop = on & self.nan
        if drop.any():
            y_meas[self.rows[drop], self.ch[drop]] = np.nan
        self.was_on = on
        y_ctrl = np.where(np.isnan(y_meas), self.last_valid, y_meas)
        self.last_valid = y_ctrl
        return y_meas, y_ctrl

    def channel_active(self, B: int, m: int) -> np.ndarray:
        """(B, m) bool: the channels with a sensor fault acting at the current step."""
        out = np.zeros((B, m), dtype=bool)
        out[self.rows[self.active], self.ch[self.active]] = True
        return out


def output_states(C: np.ndarray) -> np.ndarray:
    """(m,) the index in :data:`ftc.sim.trajectory.STATE` of the state each row of ``C``
    measures."""
    return np.array([STATE.index(n) for n in output_names(C)], dtype=int)


def measured_columns(y_meas: np.ndarray, states: np.ndarray) -> np.ndarray:
    """(B, 4) the trajectory columns ``y_<state>``: the measurement of each state, NaN for
    a state not measured (``states`` from :func:`output_states`)."""
    out = np.full((y_meas.shape[0], len(STATE)), np.nan)
    out[:, states] = y_meas
    return out
