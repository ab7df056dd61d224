"""A design made for a control period: the tracking gains by discrete-time LMIs at ``Ts``.

The continuous design (:mod:`ftc.synthesis.design`) implemented at a period degrades
(``docs/sampled.md``). Here the tracking gains are designed on the sampled tracking loop
itself. With ``e_s = 0``, ``e_f = 0``, no delay and ``K_D = 0`` (folded into the state
gain for partial outputs, as in the continuous design) the law (8) at the control instant
is ``v = Kcal (e_t, x_I)``, ``Kcal = [K_P C, K_I]``, the plant (6) is held over the period
(ZOH: ``Ad = e^{A Ts}``, ``Bd = int_0^Ts e^{A s} ds B``) and the integral is forward
Euler, so the augmented tracking system is

.. math::

    \\xi_{k+1} = (\\Phi - \\Gamma \\mathcal{K}) \\xi_k, \\quad
    \\Phi = \\begin{bmatrix} A_d & 0 \\\\ T_s H_{int} C & I \\end{bmatrix}, \\quad
    \\Gamma = \\begin{bmatrix} B_d \\\\ 0 \\end{bmatrix}.

Decay ``rho = exp(-alpha Ts)``: ``(Phi - Gamma K) X (Phi - Gamma K)^T <= rho^2 X`` with
``Y = K X``; written in ``W = D X - G Y``, ``D = (Phi - I) / Ts``, ``G = Gamma / Ts`` (so
that it does not cancel at small periods and reduces to the continuous LMI as ``Ts -> 0``)
it is, by a Schur complement, linear in ``(X, Y)``::

    [[He(W) + c X, sqrt(Ts) W], [sqrt(Ts) W^T, -X]] <= -eps I,    c = (1 - rho^2) / Ts,

at every membership ``mu`` of the grid (vertices and interior points; the one-period map
is not affine in ``mu``, and with ``K(mu) X = sum mu_j Y_j`` each grid point is an exact
LMI), ``I <= X <= kappa I``, ``[[r I, Y_j], [Y_j^T, X]] >= 0``, minimise ``r + REG tr(X)/n``
as the continuous design does.

The observer keeps the continuous matched design
(:func:`ftc.synthesis.design.design_observer_matched`) with its fault-channel rate limited
for the period: the default ``fault_bandwidth`` of 100 1/s makes the fault channel's
eigenvalue times ``Ts`` reach 2 at 20 ms, where the sampled loop is already unstable, so
:func:`design_for_period` tries the default and then the bandwidths of
:data:`BANDWIDTH_FACTORS` times ``1 / Ts`` (capped at the default), fastest first, and
keeps the first whose sampled-data certificate reaches the required tracking decay rate
(else the best one): the fastest fault channel the period allows. This is a choice of the
continuous observer for the period, not a discrete observer LMI.

Departures from the paper: the paper has no period; its Theorem 1 is continuous.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import cvxpy as cp
import numpy as np

from ftc import DesignError, FTCError
from ftc.control.gains import Gains
from ftc.model.ts import TSModel
from ftc.synthesis import lmi
from ftc.synthesis.design import DEFAULTS, REG, design_gains
from ftc.synthesis.sampled import Timing, membership_points, zoh
from ftc.synthesis.sampled_certificate import SampledCertificate, certify_sampled

#: Fault-channel rates tried by :func:`design_for_period`, times ``1 / Ts`` (capped at
#: ``fault_bandwidth``).
BANDWIDTH_FACTORS = (0.2, 0.35, 0.5, 0.75)


def discrete_tracking_lmi(
    period: float, n: int, points: int = 11
) -> Callable[..., dict[str, Any]]:
    """A replacement of :func:`ftc.synthesis.design.state_feedback_lmi` for the period
    ``period`` (``n`` plant states; the continuous ``Acal_i = [[A_i, 0], [H_int C, 0]]``,
    ``Bcal_i = [B_i; 0]`` it receives are blended on the membership grid and discretised
    there)."""

    def solve(
        Acal: list[np.ndarray],
        Bcal: list[np.ndarray],
        decay: float,
        kappa: float,
        what: str,
        relax: str,
        zero_columns: np.ndarray | None = None,
    ) -> dict[str, Any]:
        if zero_columns is not None and zero_columns.size:
            raise FTCError("a design for a period supports --partial-method derivative only")
        h = len(Acal)
        nt, p = Bcal[0].shape
        Ts = period
        mus = membership_points(h, points)
        D, G = [], []
        for mu in mus:
            Ac = np.einsum("i,i...->...", mu, np.stack(Acal))
            Bc = np.einsum("i,i...->...", mu, np.stack(Bcal))
            Ad, Bd = zoh(Ac[:n, :n], Bc[:n], Ts)
            Phi = np.eye(nt)
            Phi[:n, :n] = Ad
            Phi[n:, :n] = Ts * Ac[n:, :n]
            Gam = np.vstack([Bd, np.zeros((nt - n, p))])
            D.append((Phi - np.eye(nt)) / Ts)
            G.append(Gam / Ts)
        rho = math.exp(-decay * Ts)
        c = -math.expm1(-2 * decay * Ts) / Ts
        eps = lmi.margin(*D, *G)
        X = cp.Variable((nt, nt), symmetric=True)
        Y = [cp.Variable((p, nt)) for _ in range(h)]
        r = cp.Variable(nonneg=True)
        cons = [X >> np.eye(nt), X << kappa * np.eye(nt)]
        st = math.sqrt(Ts)
        for mu, Dm, Gm in zip(mus, D, G, strict=True):
            W = Dm @ X - Gm @ sum(float(mu[j]) * Y[j] for j in range(h))
            blk = lmi.bmat_sym([[W + W.T + c * X, st * W], [None, -X]])
            cons.append(blk << -eps * np.eye(2 * nt))
        for j in range(h):
            cons.append(lmi.bmat_sym([[r * np.eye(p), Y[j]], [None, X]]) >> 0)
        prob = cp.Problem(cp.Minimize(r + REG * cp.trace(X) / nt), cons)
        what_d = what.replace("tracking LMI", f"discrete tracking LMI at {Ts * 1e3:g} ms")
        info = lmi.solve(prob, what_d, relax)
        Xs = lmi.solved(X)
        Xv = (Xs + Xs.T) / 2
        Kcal = [lmi.solved(Yj) @ np.linalg.inv(Xv) for Yj in Y]
        # numpy re-check: A_cl X A_cl^T - rho^2 X < 0 at every grid point (the closed
        # loop Phi - Gamma K(mu) from the recovered gains)
        worst = -np.inf
        for mu, Dm, Gm in zip(mus, D, G, strict=True):
            K = sum(mu[j] * Kcal[j] for j in range(h))
            Acl = np.eye(nt) + Ts * (Dm - Gm @ K)
            worst = max(worst, lmi.max_eig_sym((Acl @ Xv @ Acl.T - rho**2 * Xv) / Ts))
        if worst >= 0 or lmi.min_eig_sym(Xv) <= 0:
            raise DesignError(
                f"{what_d} was reported solved but fails the numpy re-check (max eig "
                f"{worst:.2e}); {relax}"
            )
        return {
            "Kcal": Kcal, "X": Xv, "info": info, "lmi_max_eig": worst,
            "rho": float(lmi.solved(r)),
        }  # fmt: skip

    return solve


def design_for_period(
    ts_model: TSModel,
    period: float,
    dt: float = 1e-3,
    points: int = 11,
    **settings: Any,
) -> tuple[Gains, SampledCertificate]:
    """Gains designed for the control period ``period`` and their sampled certificate.

    Parameters
    ----------
    ts_model
        Design model.
    period, dt
        Control period and physics step [s] (``period`` a whole number of steps).
    points
        Membership grid of the tracking LMI and the certificate.
    **settings
        As for :func:`ftc.synthesis.design.design_gains` (``KD`` is refused: the discrete
        tracking LMI folds no fixed D term).

    Returns
    -------
    (Gains, SampledCertificate)
        The gains carry ``period`` (``docs/gains.md``) and ``settings["period_design"]``;
        the certificate is that of the fault bandwidth kept (no delay).
    """
    timing = Timing(period, dt)
    if settings.get("KD") is not None:
        raise FTCError("--kd does not apply to a design for a period (K_D = 0)")
    n = ts_model.A.shape[1]
    fb_max = float(settings.pop("fault_bandwidth", DEFAULTS["fault_bandwidth"]))
    need = float(settings.get("decay_tracking", DEFAULTS["decay_tracking"]))
    tried: list[dict[str, Any]] = []
    best: tuple[Gains, SampledCertificate] | None = None
    cands = sorted({fb_max, *(min(fb_max, f / period) for f in BANDWIDTH_FACTORS)}, reverse=True)
    solve = discrete_tracking_lmi(period, n, points)
    solved: dict[tuple[Any, ...], dict[str, Any]] = {}

    def tracking_once(*args: Any, **kw: Any) -> dict[str, Any]:
        # the tracking LMI does not depend on the observer: solve it once
        key = tuple(repr(a) for a in (*args[2:], *sorted(kw.items())))
        if key not in solved:
            solved[key] = solve(*args, **kw)
        return solved[key]

    for fb in cands:
        gains = design_gains(ts_model, fault_bandwidth=fb, tracking_lmi=tracking_once, **settings)
        cert = certify_sampled(ts_model, gains, timing, points=points)
        tried.append({"fault_bandwidth": fb, "sampled_decay": cert.decay_rate})
        if best is None or (cert.decay_rate or -1.0) > (best[1].decay_rate or -1.0):
            best = (gains, cert)
        if (cert.decay_rate or -1.0) >= need:  # the fastest fault channel that meets it
            best = (gains, cert)
            break
    assert best is not None
    gains, cert = best
    st = dict(gains.settings)
    st["period_design"] = {
        "method": "discrete tracking LMI (ZOH), continuous matched observer",
        "period": period,
        "dt": dt,
        "points": points,
        "fault_bandwidth": st.get("fault_bandwidth"),
        "tried": tried,
    }
    prov = dict(gains.provenance)
    prov["sampled_certificate"] = cert.summary()
    name = gains.name if "name" in settings else f"design_{period * 1e3:g}ms"
    return replace(gains, name=name, period=period, settings=st, provenance=prov), cert
