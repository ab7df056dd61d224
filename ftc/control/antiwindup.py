"""The limit-aware parts of the law (8): saturated command, back-calculation, stuck detector.

Not in the paper, which has no actuator limit. The law is derived in ``docs/closed_loop.md``
("Actuator limits"):

* the controller knows the drive's voltage limit ``V`` and sends ``u_c = sat_V(u_f)``,
  ``u_f`` from (8) unchanged; the observer (7) and its fault estimate are driven by
  ``u_c``, the command actually sent (the voltage after the fault is not measured);
* the integral state gets static back-calculation,
  ``x_I' = H_int e_yr + E_aw (u_c - u_f)`` (:func:`integral_step`, ``E_aw`` from
  :func:`ftc.control.gains.anti_windup_gain`);
* a stuck actuator is recognised from what the controller has (:class:`StuckDetector`):
  the observer's estimate of the applied voltage ``a = u_c + fhat`` stops following the
  nominal input ``u``.

Everything works on a leading batch axis; no Python loop over scenarios.
"""

from __future__ import annotations

import numpy as np

#: High-pass time constant [s] of the detector's signals (removes offsets and slow faults).
TAU_HP = 0.3
#: Averaging time constant [s] of the detector's signal energies.
TAU_ENERGY = 0.3
#: Stuck when rms(hp(a)) < RATIO rms(hp(u)) ...
RATIO = 0.08
#: ... while rms(hp(u)) exceeds this [V] (enough excitation to tell) ...
MIN_EXCITATION = 5e-3
#: ... without a break for this long [s].
HOLD = 0.4
#: Time constant [s] of the low-passed applied-voltage estimate reported as the stuck value.
TAU_VALUE = 0.1
#: An applied-voltage estimate beyond this fraction of the limit is the limit itself (the
#: fault exceeds the actuator's authority), not a stuck actuator.
LIMIT_FRACTION = 0.9
#: The detection delay this detector is documented (and tested) to meet [s]: from the
#: onset of a stuck actuator under the default sinusoidal input (``docs/closed_loop.md``).
DETECTION_DELAY = 4.5


def saturate(u_f: np.ndarray, limit: np.ndarray, active: np.ndarray) -> np.ndarray:
    """The command sent, ``u_c = sat_V(u_f)`` where ``active``, else ``u_f`` itself (B,)."""
    return np.where(active, np.clip(u_f, -limit, limit), u_f)


def integral_step(
    xI: np.ndarray,
    eyr: np.ndarray,
    excess: np.ndarray,
    H: np.ndarray,
    E_aw: np.ndarray,
    dt: float,
    active: np.ndarray,
) -> np.ndarray:
    """One forward-Euler step of ``x_I' = H_int e_yr + E_aw (u_c - u_f)``.

    ``excess`` = ``u_c - u_f`` (B, p); the back-calculation term is added only where
    ``active`` (B,), so inactive rows get exactly ``xI + dt H_int e_yr`` (the paper's law).
    """
    out = xI + dt * (H @ eyr[..., None])[..., 0]
    if active.any():
        out = out + (active[:, None] * dt) * (E_aw @ excess[..., None])[..., 0]
    return out


class StuckDetector:
    """Online test, per run, of "the actuator no longer follows the command".

    The observer (7) models the applied voltage as ``a = u_c + fhat``. With a working
    actuator the law compensates the fault estimate, so ``a = u + PID`` follows the nominal
    input ``u`` (also under a loss of effectiveness: ``fhat -> -rho u_c`` and
    ``u_c -> (u + PID)/(1 - rho)`` give ``a -> u + PID``). With the actuator stuck at ``s``,
    ``fhat -> s - u_c`` and ``a -> s``: constant whatever ``u`` does. The test compares the
    energies of the high-passed signals (first-order high-pass, :data:`TAU_HP`; energies
    averaged over :data:`TAU_ENERGY`): stuck when ``rms(hp(a)) < RATIO rms(hp(u))`` and
    ``rms(hp(u)) > MIN_EXCITATION`` for :data:`HOLD` seconds without a break, and the
    estimate ``|a|`` (low-passed, :data:`TAU_VALUE`) is inside ``LIMIT_FRACTION V``.

    Detection is latched (a stuck drive needs maintenance). A total loss of effectiveness
    (rho = 1) is a stuck actuator at 0 V and is reported as one; without excitation of
    ``u`` nothing can be told and nothing is reported.
    """

    def __init__(self, B: int, dt: float, active: np.ndarray, limit: np.ndarray) -> None:
        self.dt = dt
        self.active = np.asarray(active, dtype=bool)
        self.limit = np.asarray(limit, dtype=float)
        self.started = False
        self.lp_u = np.zeros(B)
        self.lp_a = np.zeros(B)
        self.e_u = np.zeros(B)
        self.e_a = np.zeros(B)
        self.value = np.zeros(B)
        self.count = np.zeros(B)
        self.detected = np.zeros(B, dtype=bool)
        self.at = np.full(B, np.nan)
        self.stuck_value = np.full(B, np.nan)

    def update(self, t: float, u: np.ndarray, a: np.ndarray, alive: np.ndarray) -> np.ndarray:
        """Feed one step (B,): the input ``u`` and the estimate ``a`` of the applied
        voltage; returns the runs detected at this step (a bool mask)."""
        if not self.started:
            self.lp_u[:], self.lp_a[:], self.value[:] = u, a, a
            self.started = True
        dt = self.dt
        self.lp_u += (dt / TAU_HP) * (u - self.lp_u)
        self.lp_a += (dt / TAU_HP) * (a - self.lp_a)
        self.value += (dt / TAU_VALUE) * (a - self.value)
        hu, ha = u - self.lp_u, a - self.lp_a
        self.e_u += (dt / TAU_ENERGY) * (hu * hu - self.e_u)
        self.e_a += (dt / TAU_ENERGY) * (ha * ha - self.e_a)
        cond = (
            (self.e_a < RATIO**2 * self.e_u)
            & (self.e_u > MIN_EXCITATION**2)
            & (np.abs(self.value) < LIMIT_FRACTION * self.limit)
        )
        self.count = np.where(cond, self.count + 1.0, 0.0)
        new = (self.count * dt >= HOLD) & self.active & alive & ~self.detected
        if new.any():
            self.detected |= new
            self.at[new] = t
            self.stuck_value[new] = self.value[new]
        return new
