"""Measured decay rate of a tracking-error envelope, and the certificate's envelope bound.

A certificate with decay rate ``alpha`` and Lyapunov matrix ``P`` (``A_v^T P + P A_v + 2
alpha P < 0`` at every vertex of the error loop ``zeta' = A(t) zeta``) gives, for any
output ``y = M zeta`` and ``V = zeta^T P zeta``,

.. math::

    \\|y(t)\\| \\le \\sqrt{\\lambda_{\\max}(M P^{-1} M^T)}\\,\\sqrt{V(t_0)}\\,
    e^{-\\alpha (t - t_0)}, \\qquad
    \\int_{t_1}^{\\infty} \\|y\\|^2 dt \\le \\lambda_{\\max}(M P^{-1} M^T)\\,
    \\frac{V(t_0)\\, e^{-2 \\alpha (t_1 - t_0)}}{2 \\alpha}

(:func:`peak_gain`, :func:`envelope_bound`, :func:`rms_bound`). What a simulation can
measure without the loop's internal states is the decay of the envelope of ``|y|``:

**Definition (measured decay rate).** For samples ``y_k = y(t_k)`` on a grid and the fit
window ``[t_a, t_b]``, the *envelope* is the backward running maximum
``E_k = max_{j >= k} |y_j|`` over the rest of the run (non-increasing; for a damped
oscillation it is the staircase through its peaks). The measured rate is
``lambda = -slope`` of the least-squares line through ``(t_k, ln E_k)`` for the grid points
in the window with ``E_k`` above ``floor``. For ``y = c e^{-lambda t}`` it is ``lambda``
exactly; for a damped oscillation ``e^{-lambda t} cos(omega t)`` the staircase deviates from
the line through its peaks by a periodic sawtooth (height ``lambda pi / omega`` in
``ln``), so the fit's error falls like (half period / window length); for a sum of decaying
modes it tends to the slowest excited mode. The window must end at least one half-period
of the slowest oscillation before the run ends (the envelope of the last half-period is
only the signal's falling flank, which would bias the rate up) and start after the
excitation's transient (a non-normal loop may first grow: a certificate bounds that growth
by the factor ``sqrt(lambda_max(M P^-1 M^T) V(t_0)) / |y(t_0)|``, not the rate).

This departs from nothing in the paper (which measures no decay); the soak suite's drift
metric ``track_growth_rate.<y>`` (:mod:`ftc.sim.metrics`) is the two-window version of the
same idea (RMS over the first and the last fifth of the window).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "DECAY_METRICS",
    "DecayFit",
    "envelope",
    "fit_decay",
    "peak_gain",
    "envelope_bound",
    "rms_bound",
]

#: Metrics a certified-box campaign's run adds to the engine's
#: (:func:`ftc.campaign.certified.decay_metrics`).
DECAY_METRICS = (
    "decay_rate",
    "decay_fit_residual",
    "envelope_ratio",
    "fault_eq_est_rms_bound",
    "fault_eq_bound_ratio",
)


@dataclass(frozen=True)
class DecayFit:
    """A measured decay rate (NaN when fewer than three points were usable).

    Attributes
    ----------
    rate
        ``-slope`` of the line through ``ln E`` [1/s].
    points
        Grid points used.
    start, end
        The first and last time used [s] (the end is earlier than asked when the envelope
        reached the floor).
    residual
        RMS of the fit's residual in ``ln`` units (the sawtooth of an oscillation).
    """

    rate: float
    points: int
    start: float
    end: float
    residual: float


def envelope(y: np.ndarray) -> np.ndarray:
    """Backward running maximum of ``|y|`` along the last axis (``E_k = max_{j>=k} |y_j|``);
    ``y`` may be ``(T,)`` or ``(B, T)``. NaN samples (a run stopped early) count as 0."""
    a = np.nan_to_num(np.abs(np.asarray(y, dtype=float)), nan=0.0)
    return np.maximum.accumulate(a[..., ::-1], axis=-1)[..., ::-1]


def fit_decay(
    t: np.ndarray, y: np.ndarray, start: float, end: float, floor: float = 0.0
) -> DecayFit:
    """The measured decay rate of ``|y|`` over ``[start, end]`` (module docstring).

    Parameters
    ----------
    t
        ``(T,)`` sample times [s], increasing.
    y
        ``(T,)`` signal (a norm or one channel); the envelope is taken over all of it.
    start, end
        Fit window [s].
    floor
        Envelope values at or below it are not fitted (a numerical floor), so the window
        ends where the envelope reaches it.
    """
    t = np.asarray(t, dtype=float)
    E = envelope(y)
    use = (t >= start) & (t <= end) & (E > floor) & np.isfinite(t)
    n = int(use.sum())
    if n < 3:
        return DecayFit(math.nan, n, math.nan, math.nan, math.nan)
    tt, ll = t[use], np.log(E[use])
    if np.ptp(tt) <= 0:
        return DecayFit(math.nan, n, float(tt[0]), float(tt[-1]), math.nan)
    slope, icpt = np.polyfit(tt, ll, 1)
    res = ll - (slope * tt + icpt)
    return DecayFit(
        float(-slope), n, float(tt[0]), float(tt[-1]), float(np.sqrt(np.mean(res * res)))
    )


def peak_gain(M: np.ndarray, P: np.ndarray) -> float:
    """``sqrt(lambda_max(M P^-1 M^T))``: the largest ``||M zeta||`` on ``zeta^T P zeta = 1``."""
    M = np.atleast_2d(np.asarray(M, dtype=float))
    S = M @ np.linalg.solve(P, M.T)
    return float(math.sqrt(max(0.0, float(np.linalg.eigvalsh((S + S.T) / 2).max()))))


def envelope_bound(t: np.ndarray, t0: float, V0: float, gain: float, alpha: float) -> np.ndarray:
    """The certificate's bound on ``||y(t)||`` for ``t >= t0`` (``inf`` before ``t0``):
    ``gain sqrt(V0) exp(-alpha (t - t0))``, ``gain`` from :func:`peak_gain`."""
    t = np.asarray(t, dtype=float)
    b = gain * math.sqrt(max(V0, 0.0)) * np.exp(-alpha * (t - t0))
    return np.where(t >= t0, b, np.inf)


def rms_bound(t0: float, t1: float, t2: float, V0: float, gain: float, alpha: float) -> float:
    """The certificate's bound on the RMS of ``||y||`` over ``[t1, t2]`` (``t1 >= t0``):
    ``sqrt(gain^2 V0 e^{-2 alpha (t1 - t0)} (1 - e^{-2 alpha (t2 - t1)}) / (2 alpha (t2 -
    t1)))``, the integral of the squared peak bound over the window (tighter than the
    infinite-horizon energy bound of the module docstring, and implied by it pointwise)."""
    if not (t2 > t1 >= t0) or alpha <= 0:
        return math.nan
    span = t2 - t1
    energy = gain**2 * V0 * math.exp(-2 * alpha * (t1 - t0)) * -math.expm1(-2 * alpha * span)
    return float(math.sqrt(energy / (2 * alpha * span)))
