"""The certificate: a common quadratic Lyapunov function for every vertex of the error system.

For the vertex matrices ``A_v`` of :mod:`ftc.synthesis.error_system` the certificate looks
for ``P`` with

.. math::

    A_v^T P + P A_v + 2 \\alpha P \\preceq -\\varepsilon I \\quad \\forall v, \\qquad
    I \\preceq P \\preceq \\kappa I,

an LMI in ``P`` alone, and maximises the decay rate ``alpha`` by bisection (each step one
Clarabel solve of the same compiled problem, ``alpha`` a :class:`cvxpy.Parameter`). Then
``V = zeta^T P zeta`` gives ``V' <= -2 alpha V`` on the whole membership simplex, so
``|zeta(t)| <= sqrt(kappa) exp(-alpha t) |zeta(0)|``. The solver is never taken at its
word: a candidate ``alpha`` counts as feasible only when the returned ``P`` passes the numpy
re-check (symmetry, ``eig(P) > 0``, ``eig(A_v^T P + P A_v + 2 alpha P) < 0`` at every
vertex). This replaces the paper's stability argument (54)-(88), whose Lambda_ijk (80) has
an identically zero diagonal block and cannot be negative definite (see
``docs/design.md``).

The certificate also reports each vertex's slowest eigenvalue (a necessary condition: a
vertex with ``Re lambda >= 0`` rules out any common ``P``), the decay rates of the tracking
block ``(e_t, x_I)`` and of the estimation block ``(e_s, e_f)`` on their own, and how
exactly the vertex sum reproduces the blended loop
(:func:`ftc.synthesis.error_system.representation_residual`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import cvxpy as cp
import numpy as np

from ftc import FTCError
from ftc.control.gains import Gains
from ftc.model.params import Params, params_from_mapping
from ftc.model.ts import TSModel, build_ts_model, printed_ts_model
from ftc.synthesis import lmi
from ftc.synthesis.error_system import (
    ErrorSystem,
    build_error_system,
    representation_residual,
)

#: Default bound on the Lyapunov matrix's condition number.
KAPPA = 1e6

#: Largest relative representation residual accepted for a certificate.
RESIDUAL_TOL = 1e-9


@dataclass(frozen=True)
class DecayResult:
    """Largest decay rate certified for one set of vertex matrices (None: none found)."""

    decay_rate: float | None
    P: np.ndarray | None
    upper_bound: float
    solves: int
    solve_time: float
    lmi_max_eig: np.ndarray | None = None


@dataclass(frozen=True)
class Certificate:
    """Result of :func:`certify`, plain data.

    Attributes
    ----------
    certified
        True only when a common P was found and re-checked in numpy, with decay rate
        ``>= min_decay`` and an exact vertex representation.
    decay_rate
        Largest certified decay rate of the whole error system [1/s] (None: none).
    tracking_decay, estimation_decay
        The same for the ``(e_t, x_I)`` and ``(e_s, e_f)`` diagonal blocks alone.
    slowest
        Per-vertex eigenvalue with the largest real part (complex array, (V,)).
    index
        Per-vertex 0-based ``(i, j, k)``.
    P
        The Lyapunov matrix (None when not certified).
    reason
        One line: why it is or is not certified.
    """

    certified: bool
    decay_rate: float | None
    tracking_decay: float | None
    estimation_decay: float | None
    slowest: np.ndarray
    index: np.ndarray
    P: np.ndarray | None
    reason: str
    kappa: float
    margin: float
    min_decay: float
    representation_residual: float
    block_triangular: bool
    lmi_max_eig: np.ndarray | None
    solves: int
    solve_time: float
    system: ErrorSystem = field(repr=False)

    @property
    def condition_number(self) -> float:
        """Condition number of the whole loop's P (nan when there is none)."""
        if self.P is None:
            return float("nan")
        ev = np.linalg.eigvalsh(self.P)
        return float(ev[-1] / ev[0])

    @property
    def slowest_vertex(self) -> tuple[int, int, int]:
        v = int(np.argmax(self.slowest.real))
        i, j, k = (int(x) for x in self.index[v])
        return i, j, k

    def table(self) -> str:
        """Human-readable report (1-based vertex indices, as the paper numbers rules)."""
        es = self.system
        lines = [
            f"error system: {es.size} states ({', '.join(es.state_order)})",
            f"observer={es.observer} derivative={es.derivative} labelling: {es.labelling}",
            "",
            f"{'vertex (i,j,k)':>15} {'slowest eigenvalue':>26} {'max eig LMI':>13}",
        ]
        for v, (idx, lam) in enumerate(zip(self.index, self.slowest, strict=True)):
            lab = "(" + ",".join(str(int(x) + 1) for x in idx) + ")"
            lam_s = f"{lam.real:+.4e}" + (f" {lam.imag:+.3e}j" if abs(lam.imag) > 0 else "")
            lmi_s = "-" if self.lmi_max_eig is None else f"{self.lmi_max_eig[v]:+.3e}"
            flag = "  UNSTABLE" if lam.real >= 0 else ""
            lines.append(f"{lab:>15} {lam_s:>26} {lmi_s:>13}{flag}")

        def rate(x: float | None) -> str:
            return "none" if x is None else f"{x:.4f} 1/s"

        lines += [
            "",
            f"decay rate, whole loop        : {rate(self.decay_rate)}",
            f"decay rate, tracking (e_t,x_I): {rate(self.tracking_decay)}",
            f"decay rate, estimation (e_s,e_f): {rate(self.estimation_decay)}",
            f"vertex bound on decay rate    : {-float(np.max(self.slowest.real)):.4e} 1/s",
            f"representation residual       : {self.representation_residual:.2e}",
            f"condition number of P         : {self.condition_number:.3g}",
            f"kappa={self.kappa:g} margin={self.margin:.2e} solves={self.solves} "
            f"time={self.solve_time:.3f} s",
            ("verdict: certified: " if self.certified else "verdict: not certified: ")
            + self.reason,
        ]
        return "\n".join(lines)

    def summary(self) -> dict[str, object]:
        """JSON-friendly summary (for provenance and reports)."""
        return {
            "certified": self.certified,
            "decay_rate": self.decay_rate,
            "tracking_decay": self.tracking_decay,
            "estimation_decay": self.estimation_decay,
            "slowest_eigenvalue": float(np.max(self.slowest.real)),
            "slowest_vertex": [x + 1 for x in self.slowest_vertex],
            "representation_residual": self.representation_residual,
            "kappa": self.kappa,
            "reason": self.reason,
        }


def check_lyapunov(
    A: np.ndarray, P: np.ndarray, alpha: float, tol: float = 0.0
) -> tuple[bool, np.ndarray]:
    """Numpy re-check of ``A_v^T P + P A_v + 2 alpha P < -tol I`` and ``P > 0``.

    Returns the verdict and the per-vertex largest eigenvalue of the LMI block.
    """
    if lmi.asymmetry(P) > 1e-8:
        return False, np.full(A.shape[0], np.inf)
    Ps = (P + P.T) / 2
    worst = np.array([lmi.max_eig_sym(a.T @ Ps + Ps @ a + 2 * alpha * Ps) for a in A])
    ok = lmi.min_eig_sym(Ps) > 0 and bool(np.all(worst < -tol))
    return ok, worst


def unique_vertices(A: np.ndarray) -> np.ndarray:
    """Distinct vertex matrices (exact duplicates removed; the LMI is the same)."""
    A = np.asarray(A, dtype=float)
    _, first = np.unique(A.reshape(A.shape[0], -1), axis=0, return_index=True)
    return A[np.sort(first)]


def max_decay(
    A: np.ndarray,
    kappa: float = KAPPA,
    rel_tol: float = 1e-3,
    margin_rel: float = lmi.MARGIN_REL,
    upper: float | None = None,
) -> DecayResult:
    """Largest ``alpha >= 0`` with a common ``P`` (``I <= P <= kappa I``) for all ``A_v``.

    Bisection between 0 and the vertex bound ``-max_v max Re eig(A_v)`` (which no common P
    can beat) or ``upper`` if smaller, trying the top of the bracket first; a point is
    feasible only if Clarabel says optimal *and* the numpy re-check passes. Returns
    ``decay_rate=None`` when not even ``alpha = 0`` is certified.
    """
    t0 = time.perf_counter()
    A_all = np.asarray(A, dtype=float)
    A = unique_vertices(A_all)
    bound = -float(max(np.linalg.eigvals(a).real.max() for a in A))
    upper = bound if upper is None else min(bound, upper)
    if upper <= 0:
        return DecayResult(None, None, upper, 0, time.perf_counter() - t0)
    N = A.shape[1]
    eps = lmi.margin(*A, rel=margin_rel)
    P = cp.Variable((N, N), symmetric=True)
    alpha = cp.Parameter(nonneg=True)
    cons = [P >> np.eye(N), P << kappa * np.eye(N)]
    for a in A:
        cons.append(lmi.sym(a.T @ P + P @ a + 2 * alpha * P) << -eps * np.eye(N))
    prob = cp.Problem(cp.Minimize(0), cons)
    solves = 0
    best: tuple[float, np.ndarray, np.ndarray] | None = None

    def feasible(x: float) -> float | None:
        nonlocal solves, best
        alpha.value = x
        solves += 1
        info = lmi.try_solve(prob)
        if info.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or P.value is None:
            return None
        Pv = (P.value + P.value.T) / 2
        ok, worst = check_lyapunov(A_all, P.value, x, tol=0.5 * eps)
        if ok and (best is None or x > best[0]):
            best = (x, Pv, worst)
        return x if ok else None

    if not bisect_rate(feasible, upper, rel_tol):
        return DecayResult(None, None, upper, solves, time.perf_counter() - t0)
    assert best is not None
    return DecayResult(best[0], best[1], upper, solves, time.perf_counter() - t0, best[2])


def bisect_rate(
    feasible: Callable[[float], float | None], upper: float, rel_tol: float
) -> bool:
    """Bisection of a decay rate on ``[0, upper]``: the top of the bracket
    ``upper (1 - rel_tol)`` first, then ``0``, then halving until the bracket is
    ``rel_tol`` relative. ``feasible(x)`` returns None (not certified) or a certified rate
    ``>= x`` (the rate its Lyapunov matrix actually gives, which moves the bracket's lower
    end past ``x``) and records its best point; returns False when not even ``0`` is
    certified."""
    lo, hi = 0.0, upper
    top = upper * (1 - rel_tol)
    if feasible(top) is not None:
        return True
    got = feasible(lo)
    if got is None:
        return False
    lo, hi = got, top
    while hi - lo > rel_tol * hi:
        mid = 0.5 * (lo + hi)
        got = feasible(mid)
        if got is not None:
            lo = got
        else:
            hi = mid
    return True


def certify(
    ts_model: TSModel,
    gains: Gains,
    observer: str = "corrected",
    derivative: str = "model",
    kappa: float = KAPPA,
    min_decay: float = 0.0,
) -> Certificate:
    """Certify gains on the closed-loop error system of every vertex combination.

    Parameters
    ----------
    ts_model
        T-S model the loop runs on (for the paper's gains: :func:`ftc.model.ts.printed_ts_model`).
    gains
        Observer (7) and controller (8) gains.
    observer, derivative
        Variants, see :func:`ftc.synthesis.error_system.build_error_system`.
    kappa
        Bound on the condition number of P.
    min_decay
        Decay rate [1/s] the whole loop must reach to count as certified.
    """
    t0 = time.perf_counter()
    es = build_error_system(ts_model, gains, observer, derivative)
    slowest = np.array(
        [max(np.linalg.eigvals(a), key=lambda z: (z.real, abs(z.imag))) for a in es.A]
    )
    resid = representation_residual(ts_model, gains, es)
    rt = max_decay(es.A[:, es.tracking, es.tracking], kappa=kappa)
    re = max_decay(es.A[:, es.estimation, es.estimation], kappa=kappa)
    trk, est = rt.decay_rate, re.decay_rate
    solves = rt.solves + re.solves
    # A common P of the whole restricts to certificates of both diagonal blocks with the
    # same kappa (P11 for (e_t, x_I); (P^-1)_22 for (e_s, e_f), since the system is block
    # upper-triangular), so min(block rates) bounds the whole loop's rate.
    if not es.is_block_triangular():
        whole = max_decay(es.A, kappa=kappa, upper=None)
    elif trk is None or est is None:
        whole = DecayResult(None, None, min(rt.upper_bound, re.upper_bound), 0, 0.0)
    else:
        whole = max_decay(es.A, kappa=kappa, upper=min(trk, est))
    solves += whole.solves
    worst_v = int(np.argmax(slowest.real))
    lab = "(" + ",".join(str(int(x) + 1) for x in es.index[worst_v]) + ")"
    if slowest[worst_v].real >= 0:
        reason = (
            f"vertex {lab} has eigenvalue {slowest[worst_v].real:+.3e} >= 0, "
            "so no common Lyapunov matrix exists"
        )
    elif whole.decay_rate is None:
        reason = (
            f"every vertex is stable (slowest {slowest[worst_v].real:+.3e} at {lab}) but no "
            f"common quadratic Lyapunov matrix with condition number <= {kappa:g} was found"
        )
    elif whole.decay_rate < min_decay:
        reason = (
            f"certified decay rate {whole.decay_rate:.4f} 1/s is below the required "
            f"{min_decay:g} 1/s"
        )
    elif resid > RESIDUAL_TOL:
        reason = (
            f"the vertex representation is not exact for these gains (residual {resid:.1e}; "
            "vertex-dependent K_D makes the D term's loop rational in the memberships)"
        )
    else:
        reason = f"common P found, decay rate {whole.decay_rate:.4f} 1/s, re-checked in numpy"
    certified = (
        whole.decay_rate is not None
        and whole.decay_rate >= min_decay
        and resid <= RESIDUAL_TOL
        and slowest[worst_v].real < 0
    )
    return Certificate(
        certified=bool(certified),
        decay_rate=whole.decay_rate,
        tracking_decay=trk,
        estimation_decay=est,
        slowest=slowest,
        index=es.index,
        P=whole.P,
        reason=reason,
        kappa=kappa,
        margin=lmi.margin(*es.A),
        min_decay=min_decay,
        representation_residual=resid,
        block_triangular=es.is_block_triangular(),
        lmi_max_eig=whole.lmi_max_eig,
        solves=solves,
        solve_time=time.perf_counter() - t0,
        system=es,
    )


def model_for_gains(gains: Gains, params: Params | None = None) -> TSModel:
    """The T-S model a gains file is certified on.

    ``params`` given: that plant. Otherwise the gains' own settings: ``model = "printed"``
    (the paper's gains) gives :func:`ftc.model.ts.printed_ts_model`, a ``params`` table the
    plant the design was made for, else Table 1. C is always the gains' C.
    """
    outputs = gains.outputs
    if params is None and gains.settings.get("model") == "printed":
        ts = printed_ts_model(outputs if outputs != "custom" else "full")
    else:
        if params is None and isinstance(gains.settings.get("params"), dict):
            try:
                params = params_from_mapping(gains.settings["params"])
            except FTCError as exc:
                raise FTCError(f"gains settings 'params': {exc}") from None
        ts = build_ts_model(params, outputs if outputs != "custom" else "full")
    if outputs == "custom":
        ts = replace(ts, C=gains.C.copy())
    return ts


def export_payload(cert: Certificate) -> dict[str, object]:
    """``--export`` JSON: the vertex matrices (0-based ``index``), P and the verdict."""
    return with_verdict(cert.system.export(), cert.summary(), cert.decay_rate, cert.P)


def with_verdict(
    out: dict[str, object],
    summary: dict[str, object],
    decay_rate: float | None,
    P: np.ndarray | None,
) -> dict[str, object]:
    """An export payload ``out`` with the verdict keys every certificate exports:
    ``certificate`` (the summary), ``decay_rate`` and ``P`` (null without one)."""
    out["certificate"] = summary
    out["decay_rate"] = decay_rate
    out["P"] = None if P is None else P.tolist()
    return out
