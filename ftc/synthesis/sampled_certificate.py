"""The certificate of the sampled-data loop: a common quadratic Lyapunov function of the
one-period maps (:mod:`ftc.synthesis.sampled`).

For the maps ``A_v`` (frozen memberships: the vertices and a grid) it searches ``P`` with

.. math::

    A_v^T P A_v \\preceq \\rho^2 P - \\varepsilon T_s I \\quad \\forall v, \\qquad
    I \\preceq P \\preceq \\kappa I,

linear in ``P`` for a fixed ``rho``, and minimises ``rho`` by bisection on the rate
``alpha = -ln(rho) / Ts`` [1/s] (so that it compares with the continuous certificate's
decay rate, :mod:`ftc.synthesis.certificate`). Then ``V = zeta^T P zeta`` gives
``V[k+1] <= rho^2 V[k]`` for every sequence of maps of the set, that is for memberships
switching arbitrarily between the grid's values from one control period to the next, and
``|zeta[k]| <= sqrt(kappa) exp(-alpha k Ts) |zeta[0]|``. The LMI is assembled for Clarabel
directly (:class:`ftc.synthesis.lmi_direct.SteinDecay`, written in ``D_v = (A_v - I) /
Ts``), and a candidate counts only when the numpy re-check passes: ``P`` symmetric, ``eig(P)
> 0`` and the largest eigenvalue of ``(A_v^T P A_v - rho^2 P) / Ts`` below ``-eps / 2`` at
every map.

The spectral radius of every map is reported beside it (a necessary condition: no common
``P`` can beat ``max_v rho(A_v)``; a map with ``rho(A_v) >= 1`` is unstable at that frozen
membership). This replaces nothing in the paper, which has no sampled-data analysis.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ftc.control.gains import Gains
from ftc.model.ts import TSModel
from ftc.synthesis import lmi
from ftc.synthesis.certificate import KAPPA, bisect_rate, with_verdict
from ftc.synthesis.lmi_direct import SteinDecay
from ftc.synthesis.sampled import SampledLoop, Timing, build_sampled_loop


def stein_residual(A: np.ndarray, P: np.ndarray, rho: float, Ts: float) -> np.ndarray:
    """Largest eigenvalue of ``(A_v^T P A_v - rho^2 P) / Ts`` per map (numpy)."""
    Ps = (P + P.T) / 2
    return np.array([lmi.max_eig_sym((a.T @ Ps @ a - rho**2 * Ps) / Ts) for a in A])


def check_stein(
    A: np.ndarray, P: np.ndarray, rho: float, Ts: float, tol: float = 0.0
) -> tuple[bool, np.ndarray]:
    """Numpy re-check of ``A_v^T P A_v - rho^2 P < -tol Ts I`` and ``P > 0``; returns the
    verdict and :func:`stein_residual`."""
    if lmi.asymmetry(P) > 1e-8:
        return False, np.full(A.shape[0], np.inf)
    worst = stein_residual(A, P, rho, Ts)
    return bool(lmi.min_eig_sym(P) > 0 and np.all(worst < -tol)), worst


@dataclass(frozen=True)
class DiscreteDecay:
    """Best rate of one set of maps (None: not even ``rho < 1`` is certified)."""

    rate: float | None
    P: np.ndarray | None
    bound: float
    solves: int
    lmi_max_eig: np.ndarray | None


def max_discrete_decay(
    A: np.ndarray, Ts: float, kappa: float = KAPPA, rel_tol: float = 1e-3
) -> DiscreteDecay:
    """Largest ``alpha`` with a common ``P`` and ``A_v^T P A_v <= exp(-2 alpha Ts) P``.

    Bisection on ``[0, -ln(max_v rho(A_v)) / Ts]`` (:func:`ftc.synthesis.certificate.bisect_rate`,
    the top of the bracket first); each point one Clarabel solve and the numpy re-check.
    """
    A = np.asarray(A, dtype=float)
    sr = max(float(np.abs(np.linalg.eigvals(a)).max()) for a in A)
    bound = -math.log(sr) / Ts if sr > 0 else math.inf
    if not bound > 0:
        return DiscreteDecay(None, None, bound, 0, None)
    n = A.shape[1]
    D = (A - np.eye(n)) / Ts
    eps = lmi.margin(*D)
    lmi_ = SteinDecay(D, Ts, kappa, eps)
    solves = 0
    best: list[tuple[float, np.ndarray, np.ndarray]] = []

    def feasible(alpha: float) -> float | None:
        nonlocal solves
        rho = math.exp(-alpha * Ts)
        solves += 1
        P = lmi_.solve(-math.expm1(-2 * alpha * Ts) / Ts)
        if P is None:
            return None
        ok, worst = check_stein(A, P, rho, Ts, tol=0.5 * eps)
        if not ok:
            return None
        if not best or alpha > best[0][0]:
            best[:] = [(alpha, P, worst)]
        return alpha

    if not bisect_rate(feasible, bound, rel_tol):
        return DiscreteDecay(None, None, bound, solves, None)
    alpha, P, worst = best[0]
    return DiscreteDecay(alpha, P, bound, solves, worst)


@dataclass(frozen=True)
class SampledCertificate:
    """Result of :func:`certify_sampled`, plain data.

    Attributes
    ----------
    certified
        A common ``P`` found and re-checked, rate ``>= min_decay``.
    decay_rate
        ``-ln(rho) / Ts`` [1/s] of the certified ``rho`` (None: none).
    rho
        Certified contraction factor per period.
    spectral_radius
        Per map (``loop.mu`` gives its memberships; the vertices first).
    rate_bound
        ``-ln(max spectral radius) / Ts``: no common ``P`` does better.
    residual_xr
        Per map, the largest entry of ``B_xr`` (the reference state's residual map).
    """

    certified: bool
    decay_rate: float | None
    rho: float | None
    spectral_radius: np.ndarray
    rate_bound: float
    P: np.ndarray | None
    lmi_max_eig: np.ndarray | None
    residual_xr: np.ndarray
    reason: str
    kappa: float
    min_decay: float
    solves: int
    solve_time: float
    loop: SampledLoop = field(repr=False)

    def table(self) -> str:
        """Human-readable report, one row per map."""
        lp, t = self.loop, self.loop.timing
        lines = [
            f"sampled-data loop: period {t.period * 1e3:g} ms ({t.steps} physics steps of "
            f"{t.dt * 1e3:g} ms), input delay {t.input_delay:g}, measurement delay "
            f"{t.measurement_delay:g} periods; {lp.size} states",
            f"states: {', '.join(lp.state_order)}",
            "",
            f"{'memberships':>16} {'spectral radius':>16} {'rate [1/s]':>11} "
            f"{'max eig LMI':>12} {'|B_xr|max':>10}",
        ]
        for v, (mu, sr) in enumerate(zip(lp.mu, self.spectral_radius, strict=True)):
            lab = "(" + ", ".join(f"{x:.2f}" for x in mu) + ")"
            rate = -math.log(sr) / t.period if sr > 0 else math.inf
            lmi_s = "-" if self.lmi_max_eig is None else f"{self.lmi_max_eig[v]:+.3e}"
            flag = "  UNSTABLE" if sr >= 1 else ""
            lines.append(
                f"{lab:>16} {sr:>16.8f} {rate:>11.4f} {lmi_s:>12} "
                f"{self.residual_xr[v]:>10.3g}{flag}"
            )
        rate_s = "none" if self.decay_rate is None else f"{self.decay_rate:.4f} 1/s"
        rho_s = "none" if self.rho is None else f"{self.rho:.8f}"
        lines += [
            "",
            f"certified rate -ln(rho)/Ts   : {rate_s} (rho = {rho_s} per period)",
            f"spectral bound on the rate   : {self.rate_bound:.4f} 1/s",
            f"kappa={self.kappa:g} solves={self.solves} time={self.solve_time:.3f} s",
            ("verdict: certified: " if self.certified else "verdict: not certified: ")
            + self.reason,
        ]
        return "\n".join(lines)

    def summary(self) -> dict[str, object]:
        """JSON-friendly summary."""
        t = self.loop.timing
        return {
            "certified": self.certified,
            "decay_rate": self.decay_rate,
            "rho": self.rho,
            "period": t.period,
            "input_delay": t.input_delay,
            "measurement_delay": t.measurement_delay,
            "max_spectral_radius": float(self.spectral_radius.max()),
            "rate_bound": self.rate_bound,
            "maps": int(self.spectral_radius.size),
            "kappa": self.kappa,
            "reason": self.reason,
        }


def certify_sampled(
    ts_model: TSModel,
    gains: Gains,
    timing: Timing,
    observer: str = "corrected",
    kappa: float = KAPPA,
    min_decay: float = 0.0,
    points: int = 11,
) -> SampledCertificate:
    """Certify gains implemented at a control period (with delays) on the sampled loop.

    Parameters
    ----------
    ts_model, gains
        As for :func:`ftc.synthesis.certificate.certify` (model-based derivative only).
    timing
        Period, physics step and delays (:class:`ftc.synthesis.sampled.Timing`).
    observer
        Variant of (7).
    kappa
        Bound on the condition number of ``P``.
    min_decay
        Rate [1/s] required for ``certified``.
    points
        Membership grid per edge (11: the vertices and nine interior points for two
        rules; 1: the vertices only).
    """
    t0 = time.perf_counter()
    loop = build_sampled_loop(ts_model, gains, timing, observer, points)
    sr = loop.spectral_radius()
    Ts = timing.period
    res = max_discrete_decay(loop.A, Ts, kappa)
    worst = int(np.argmax(sr))
    lab = "(" + ", ".join(f"{x:.2f}" for x in loop.mu[worst]) + ")"
    if sr[worst] >= 1:
        reason = (
            f"the map at memberships {lab} has spectral radius {sr[worst]:.6f} >= 1: the "
            "loop is unstable at this period"
        )
    elif res.rate is None:
        reason = (
            f"every map is stable (largest spectral radius {sr[worst]:.6f} at {lab}) but no "
            f"common quadratic Lyapunov matrix with condition number <= {kappa:g} was found"
        )
    elif res.rate < min_decay:
        reason = f"certified rate {res.rate:.4f} 1/s is below the required {min_decay:g} 1/s"
    else:
        reason = f"common P found, rate {res.rate:.4f} 1/s, re-checked in numpy"
    certified = res.rate is not None and res.rate >= min_decay and sr[worst] < 1
    return SampledCertificate(
        certified=bool(certified),
        decay_rate=res.rate,
        rho=None if res.rate is None else math.exp(-res.rate * Ts),
        spectral_radius=sr,
        rate_bound=res.bound,
        P=res.P,
        lmi_max_eig=res.lmi_max_eig,
        residual_xr=np.abs(loop.B_xr).max(axis=(1, 2)),
        reason=reason,
        kappa=kappa,
        min_decay=min_decay,
        solves=res.solves,
        solve_time=time.perf_counter() - t0,
        loop=loop,
    )


def export_payload(cert: SampledCertificate) -> dict[str, object]:
    """``--export`` JSON: the maps, ``P`` and the verdict."""
    return with_verdict(cert.loop.export(), cert.summary(), cert.decay_rate, cert.P)
