"""Region of attraction of the loop under a voltage limit (generalised sector condition).

The saturated loop (``docs/saturation.md``): the controller computes ``u_f`` by (8) as
without a limit and commands ``u_c = sat_V(u_f)``; the observer (7) and the fault estimate
receive ``u_c``; the integral state has static back-calculation anti-windup,
``x_I' = H_int e_yr + E_aw (u_c - u_f)``; the constant additive fault ``f`` acts on
``u_c`` and the drive clips again, so the plant receives ``sat_V(u_c + f)``. With the two
dead zones ``psi_1 = u_f - sat_V(u_f)`` and ``psi_2 = (u_c + f) - sat_V(u_c + f)`` the error
system of :mod:`ftc.synthesis.error_system` (state ``zeta = (e_t, x_I, e_s, e_f)``) becomes,
vertex by vertex,

.. math::

    \\zeta' = A_v \\zeta + B_{1v} \\psi_1 + B_{2v} \\psi_2, \\qquad
    u_f = u + K_v \\zeta + k_{fv} f,

``B_1 = [B_i; -E_aw; 0; 0]`` (the limiter: the plant and the integral see it, the observer
does not, since it receives ``u_c``) and ``B_2 = [B_i; 0; -T1 B_i; Gamma Phi_k C T1 B_i]``
(the drive's clip: nobody measures it, so it also enters the estimation errors). ``K_v`` is
the row of ``v = u_f - u`` that :func:`ftc.synthesis.error_system.vertex_blocks` already
substitutes into ``e_t'``; the fault and the reference enter only through the dead zones'
arguments (with ``K_f = I`` and the corrected observer the linear part sees neither).

Generalised sector condition (Gomes da Silva and Tarbouriech, IEEE TAC 50(1), 2005): for any
``c`` with ``|a - c| <= V``, ``psi(a) (psi(a) - c) <= 0``. With ``c_1 = G_1 zeta`` and
``c_2 = G_2 zeta - psi_1`` the conditions are ``|(K_v - G_s) zeta + w_s| <= V`` with
``w_1 = u + k_f f`` and ``w_2 = u + (1 + k_f) f``. With ``W = P^-1``, ``Y_s = G_s W``,
``S_s = T_s^-1`` (the S-procedure multipliers) and a decay rate ``alpha``:

.. math::

    \\begin{bmatrix} A_v W + W A_v^T + 2\\alpha W & B_{1v} S_1 + Y_1^T & B_{2v} S_2 + Y_2^T \\\\
    \\star & -2 S_1 & -S_1 \\\\ \\star & \\star & -2 S_2 \\end{bmatrix} \\prec 0, \\qquad
    \\begin{bmatrix} W & W K_v^T - Y_s^T \\\\ \\star & (V - \\bar w_s)^2 \\end{bmatrix}
    \\succeq 0,

at every vertex ``v`` (the memberships weight ``(A_v, K_v)`` jointly, so the vertex LMIs
cover the whole simplex). Then ``E = {zeta^T P zeta <= 1}`` is invariant, every trajectory
starting in it converges to 0 with ``V' <= -2 alpha V`` for every reference with
``|u(t)| <= r`` and every constant fault with ``|f| <= f_bar`` such that
``r + |k_f| f_bar <= w_bar_1`` and ``r + |1 + k_f| f_bar <= w_bar_2``. ``psi_2 = 0`` satisfies
its sector condition, so the same certificate holds for a drive that does not clip after
the fault. ``E_aw`` enters only through ``B_1 S_1``: with ``Z = E_aw S_1`` as the variable
the anti-windup synthesis is the same LMI (:func:`design_anti_windup`).

The region is maximised along the link-angle error: the largest ``beta`` with
``beta e_{theta_l} in E`` (a fault step ``f_bar`` from the equilibrium, ``e_f = f_bar``, is
required to lie in ``E`` too), with ``W_{theta_l theta_l} <= (pi/2)^2`` (no link-angle error
wider than the T-S sector's half width is claimed) and ``W <= W_CAP I``. Every solution is
re-checked in numpy (:func:`recheck`): ``P > 0``, the eigenvalues of both LMI blocks at every
vertex, and the sector inclusions computed directly; the decay rate reported is the largest
``alpha`` at which the re-check passes for the solved ``W, Y, S``.

Not in the paper, which has no limit. Not covered: time-varying faults (``fdot`` enters
``e_f``), gains whose fault column ``Bf`` of the error system is not zero (``K_f != I``, the
printed observer; then only ``f = 0`` is certified), the ideal derivative, and the plant
outside the T-S sector ``|theta_l| <= pi/2`` (where the T-S model is not the robot).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import cvxpy as cp
import numpy as np

from ftc import FTCError
from ftc.control import gains as gains_module
from ftc.control.gains import Gains
from ftc.model.ts import TSModel
from ftc.synthesis import lmi
from ftc.synthesis.error_system import ErrorSystem, build_error_system

__all__ = [
    "Region",
    "SaturatedLoop",
    "SaturationCertificate",
    "certify_saturation",
    "check_limit",
    "design_anti_windup",
    "recheck",
    "saturated_loop",
    "solve_region",
]

#: Upper bound on ``W = P^-1`` (keeps the problem bounded when the loop is globally stable
#: in some directions).
W_CAP = 1e4
#: Largest link-angle error [rad] the region may claim: the T-S sector's half width.
THETA_CAP = math.pi / 2
#: Relative tolerance of the bisections on the fault and the reference amplitude.
REL_TOL = 2e-2
#: Largest shrink factor applied to a solved ellipsoid whose sector inclusion the numpy
#: re-check finds violated by the solver's inaccuracy (beyond it the solution is refused).
SHRINK_MAX = 1.01
#: Relative slack the LMI keeps on the sector inclusions and the fault step's containment,
#: so that a solution accurate to the solver's tolerance passes the exact numpy re-check.
SOLVER_SLACK = 2e-3
#: Decay rate [1/s] the region's LMI imposes unless a larger one is asked for.
DECAY = 0.1


@dataclass(frozen=True)
class SaturatedLoop:
    """Vertex matrices of the saturated loop (see the module docstring).

    ``A`` (V, N, N), ``K`` (V, p, N), ``k_f`` (V, p, p), ``B1`` (V, N, p) with ``E_aw``
    substituted, ``B1_free`` the same with ``E_aw = 0``, ``J`` (N, nI) the rows of ``x_I``,
    ``B2`` (V, N, p).
    """

    system: ErrorSystem
    A: np.ndarray
    K: np.ndarray
    k_f: np.ndarray
    B1: np.ndarray
    B1_free: np.ndarray
    J: np.ndarray
    B2: np.ndarray
    E_aw: np.ndarray
    limit: float
    fault_enters: bool

    @property
    def theta_l(self) -> int:
        """Index of ``e_t:theta_l`` in ``zeta``."""
        return self.system.state_order.index("e_t:theta_l")

    @property
    def e_f(self) -> int:
        """Index of the (first) fault-estimate error in ``zeta``."""
        return self.system.n + self.system.n_int + self.system.n

    def fault_factors(self) -> tuple[float, float]:
        """``(max |k_f|, max |1 + k_f|)`` over the vertices (row sums): how much a fault of
        magnitude 1 moves the arguments of the limiter and of the drive's clip."""
        p = self.k_f.shape[1]
        a1 = np.abs(self.k_f).sum(axis=2).max()
        a2 = np.abs(self.k_f + np.eye(p)).sum(axis=2).max()
        return float(a1), float(a2)

    def margins(self, reference: float, fault: float) -> tuple[float, float]:
        """``(w_bar_1, w_bar_2)``: bounds on the dead zones' exogenous offsets."""
        a1, a2 = self.fault_factors()
        return reference + a1 * fault, reference + a2 * fault


def check_limit(limit: float, reference: float, fault: float) -> None:
    """One-line errors for a voltage limit, a reference amplitude and a fault that cannot
    be certified (before any work)."""
    if not (isinstance(limit, int | float) and math.isfinite(limit) and limit > 0):
        raise FTCError(f"--voltage-limit {limit!r} must be a positive finite number [V]")
    if not (math.isfinite(reference) and reference >= 0):
        raise FTCError(f"--reference {reference!r} must be a finite number >= 0 [V]")
    if not (math.isfinite(fault) and fault >= 0):
        raise FTCError(f"--fault {fault!r} must be a finite number >= 0 [V]")
    if reference + fault >= limit:
        raise FTCError(
            f"--reference {reference:g} plus --fault {fault:g} must stay below --voltage-limit "
            f"{limit:g}: the loop has no unsaturated equilibrium otherwise"
        )


def default_anti_windup(gains: Gains) -> np.ndarray:
    """``E_aw`` of the gains: the gains module's ``anti_windup_gain`` where it exists (the
    gains file's ``anti_windup`` or the law's default back-calculation rule), else zero (no
    anti-windup)."""
    rule = getattr(gains_module, "anti_windup_gain", None)
    if rule is not None:
        return np.asarray(rule(gains), dtype=float)
    return np.zeros((gains.H_int.shape[0], gains.G.shape[2]))


def saturated_loop(
    ts: TSModel,
    gains: Gains,
    limit: float,
    E_aw: np.ndarray | None = None,
    observer: str = "corrected",
) -> SaturatedLoop:
    """The vertex matrices of the saturated loop for these gains (model derivative).

    Parameters
    ----------
    ts, gains
        T-S model and gains, as for :func:`ftc.synthesis.error_system.build_error_system`.
    limit
        Voltage limit ``V`` of the limiter and of the drive.
    E_aw
        Anti-windup gain (nI x p); None: :func:`default_anti_windup`.
    observer
        Variant of (7).
    """
    es = build_error_system(ts, gains, observer, "model")
    n, nI, p = es.n, es.n_int, es.p
    N = es.size
    E = default_anti_windup(gains) if E_aw is None else np.asarray(E_aw, dtype=float)
    if E.shape != (nI, p) or not np.all(np.isfinite(E)):
        raise FTCError(f"anti-windup gain of shape {E.shape}: expected {nI} x {p}, finite")
    C, T1 = gains.C, gains.T1
    J = np.zeros((N, nI))
    J[n : n + nI] = np.eye(nI)
    Ks, kfs, B1s, B2s = [], [], [], []
    for i, j, k in es.index:
        A_i, B_i, B_j = ts.A[i], ts.B[i], ts.B[j]
        KD = gains.KD[j]
        Di = np.linalg.inv(np.eye(p) + KD @ C @ B_j)  # Assumption 4 checked by es
        Kfm = gains.Kf[j] + KD @ C @ B_j
        K = Di @ np.hstack([gains.KP[j] @ C + KD @ C @ A_i, gains.KI[j], KD @ C @ A_i, Kfm])
        Ks.append(K)
        kfs.append(-Di @ Kfm)
        b1 = np.zeros((N, p))
        b1[:n] = B_i
        B1s.append(b1)
        b2 = np.zeros((N, p))
        b2[:n] = B_i
        b2[n + nI : 2 * n + nI] = -T1 @ B_i
        b2[2 * n + nI :] = gains.Gamma @ gains.Phi[k] @ C @ T1 @ B_i
        B2s.append(b2)
    K_all = np.stack(Ks)
    B1_free = np.stack(B1s)
    # the e_t rows of A are [A_i 0 0 0] - B_i K: the same K the dead zones see
    lin = es.A[:, :n, :] + np.einsum("vnp,vpm->vnm", B1_free[:, :n], K_all)
    lin[:, :, :n] -= ts.A[es.index[:, 0]]
    if np.abs(lin).max() > 1e-9 * max(1.0, float(np.abs(es.A).max())):
        raise FTCError("internal: the saturated loop's K does not reproduce the error system")
    return SaturatedLoop(
        system=es,
        A=es.A,
        K=K_all,
        k_f=np.stack(kfs),
        B1=B1_free - np.einsum("nq,qp->np", J, E)[None],
        B1_free=B1_free,
        J=J,
        B2=np.stack(B2s),
        E_aw=E,
        limit=float(limit),
        fault_enters=bool(np.abs(es.Bf).max() > 1e-12),
    )


@dataclass(frozen=True)
class Region:
    """A solved and re-checked region: ``E = {zeta^T P zeta <= 1}``.

    ``W = P^-1``, ``Y`` (2, p, N) the sector matrices times ``W``, ``S`` (2, p) the
    multipliers, ``E_aw`` the anti-windup gain it holds for, ``beta`` the link-angle error
    [rad] it contains, ``decay_rate`` the largest rate the numpy re-check passes at,
    ``reference`` and ``fault`` what it was solved for, ``lmi_max_eig`` per vertex at
    ``decay_rate = 0`` and ``inclusion`` the largest ``|(K_v - G_s) zeta| / (V - w_bar_s)``
    over ``E`` (at most 1).
    """

    W: np.ndarray
    Y: np.ndarray
    S: np.ndarray
    E_aw: np.ndarray
    beta: float
    decay_rate: float
    reference: float
    fault: float
    lmi_max_eig: np.ndarray
    inclusion: float

    @property
    def P(self) -> np.ndarray:
        return np.linalg.inv(self.W)

    def level(self, zeta: np.ndarray) -> np.ndarray:
        """``zeta^T P zeta`` for error states ``zeta`` (..., N): at most 1 inside ``E``."""
        z = np.asarray(zeta, dtype=float)
        return np.einsum("...i,...i->...", z, np.linalg.solve(self.W, z[..., None])[..., 0])

    def contains(self, zeta: np.ndarray) -> np.ndarray:
        """Whether error states ``zeta`` (..., N) start inside the certified region."""
        return self.level(zeta) <= 1.0


def _blocks(
    loop: SaturatedLoop, W: np.ndarray, Y: np.ndarray, S: np.ndarray, E_aw: np.ndarray,
    alpha: float,
) -> np.ndarray:
    """The decay LMI's matrix at every vertex (V, N + 2p, N + 2p), numpy."""
    N, p = loop.A.shape[1], loop.K.shape[1]
    S1, S2 = np.diag(S[0]), np.diag(S[1])
    B1 = loop.B1_free - np.einsum("nq,qp->np", loop.J, E_aw)[None]
    out = np.zeros((loop.A.shape[0], N + 2 * p, N + 2 * p))
    for v, a in enumerate(loop.A):
        m11 = a @ W + W @ a.T + 2 * alpha * W
        m12 = B1[v] @ S1 + Y[0].T
        m13 = loop.B2[v] @ S2 + Y[1].T
        out[v] = np.block([[m11, m12, m13], [m12.T, -2 * S1, -S1], [m13.T, -S1, -2 * S2]])
    return (out + out.transpose(0, 2, 1)) / 2


def recheck(
    loop: SaturatedLoop,
    W: np.ndarray,
    Y: np.ndarray,
    S: np.ndarray,
    E_aw: np.ndarray,
    reference: float,
    fault: float,
    tol: float = 0.0,
) -> tuple[bool, np.ndarray, float]:
    """Numpy re-check of a region at decay rate 0: ``W > 0``, ``S > 0``, the decay LMI's
    largest eigenvalue ``< -tol`` at every vertex, and the sector inclusions
    ``(K_v W - Y_s) W^-1 (K_v W - Y_s)^T <= (V - w_bar_s)^2``.

    Returns the verdict, the per-vertex largest eigenvalue and the worst inclusion ratio.
    """
    if lmi.asymmetry(W) > 1e-8 or lmi.min_eig_sym(W) <= 0 or np.any(S <= 0):
        return False, np.full(loop.A.shape[0], np.inf), math.inf
    Ws = (W + W.T) / 2
    worst = np.array([np.linalg.eigvalsh(m)[-1] for m in _blocks(loop, Ws, Y, S, E_aw, 0.0)])
    ratio = inclusion_ratio(loop, Ws, Y, reference, fault)
    return bool(np.all(worst < -tol) and ratio <= 1.0), worst, ratio


def inclusion_ratio(
    loop: SaturatedLoop, W: np.ndarray, Y: np.ndarray, reference: float, fault: float
) -> float:
    """Largest ``max_{zeta in E} |(K_v - G_s)_r zeta| / (V - w_bar_s)`` (1: on the edge)."""
    worst = 0.0
    for s, wbar in enumerate(loop.margins(reference, fault)):
        room = loop.limit - wbar
        if room <= 0:
            return math.inf
        for Kv in loop.K:
            R = Kv @ W - Y[s]  # (K - G) W
            # (K - G) W (K - G)^T = R W^-1 R^T
            q = np.diag(R @ np.linalg.solve(W, R.T))
            worst = max(worst, float(np.sqrt(q.max())) / room)
    return worst


def certified_decay(
    loop: SaturatedLoop, W: np.ndarray, Y: np.ndarray, S: np.ndarray, E_aw: np.ndarray
) -> float:
    """Largest ``alpha`` at which the decay LMI's blocks stay negative definite (numpy
    bisection on the solved ``W, Y, S``)."""
    def ok(alpha: float) -> bool:
        return all(np.linalg.eigvalsh(m)[-1] < 0 for m in _blocks(loop, W, Y, S, E_aw, alpha))

    if not ok(0.0):
        return 0.0
    hi = 1.0
    while ok(hi) and hi < 1e3:
        hi *= 2
    lo = 0.0
    while hi - lo > 1e-4 * hi:
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


class _Problem:
    """The region LMI, compiled once; the reference, fault and decay are parameters."""

    def __init__(self, loop: SaturatedLoop, design: bool) -> None:
        A = loop.A
        V, N, _ = A.shape
        p = loop.K.shape[1]
        nI = loop.J.shape[1]
        # duplicate vertices give the same LMIs: keep the distinct (A, K, B1, B2)
        flat = np.concatenate(
            [A.reshape(V, -1), loop.K.reshape(V, -1), loop.B1_free.reshape(V, -1),
             loop.B2.reshape(V, -1)], axis=1,
        )  # fmt: skip
        _, first = np.unique(flat, axis=0, return_index=True)
        keep = np.sort(first)
        self.loop, self.design = loop, design
        self.W = cp.Variable((N, N), symmetric=True)
        self.Y = [cp.Variable((p, N)) for _ in range(2)]
        self.s = [cp.Variable(p) for _ in range(2)]
        self.Z = cp.Variable((nI, p)) if design else None
        self.beta = cp.Variable(nonneg=True)
        self.alpha = cp.Parameter(nonneg=True)
        self.room = [cp.Parameter(nonneg=True) for _ in range(2)]  # (V - w_bar_s)^2
        self.fault = cp.Parameter(nonneg=True)
        self.eps = lmi.margin(*A, *loop.B1, *loop.B2, rel=lmi.MARGIN_REL)
        W = self.W
        S1, S2 = cp.diag(self.s[0]), cp.diag(self.s[1])
        cons = [W >> 1e-6 * np.eye(N), W << W_CAP * np.eye(N)]
        cons += [self.s[0] >= 1e-6, self.s[1] >= 1e-6]
        for v in keep:
            if self.Z is None:
                m12 = loop.B1[v] @ S1 + self.Y[0].T
            else:
                m12 = loop.B1_free[v] @ S1 - loop.J @ self.Z + self.Y[0].T
            m13 = loop.B2[v] @ S2 + self.Y[1].T
            M = lmi.bmat_sym(
                [
                    [A[v] @ W + W @ A[v].T + 2 * self.alpha * W, m12, m13],
                    [None, -2 * S1, -S1],
                    [None, None, -2 * S2],
                ]
            )
            cons.append(M << -self.eps * np.eye(N + 2 * p))
        _, first_k = np.unique(loop.K.reshape(V, -1), axis=0, return_index=True)
        for v in np.sort(first_k):  # the sector inclusions need only the distinct K_v
            for s in range(2):
                R = loop.K[v] @ W - self.Y[s]
                for r in range(p):
                    room = cp.reshape(self.room[s], (1, 1), order="C")
                    blk = lmi.bmat_sym([[W, R[r : r + 1].T], [None, room]])
                    cons.append(blk >> 0)
        e = np.zeros((N, 1))
        e[loop.theta_l] = 1.0
        cons.append(lmi.bmat_sym([[np.ones((1, 1)), self.beta * e.T], [None, W]]) >> 0)
        ef = np.zeros((N, 1))
        ef[loop.e_f] = 1.0
        cons.append(lmi.bmat_sym([[np.ones((1, 1)), self.fault * ef.T], [None, W]]) >> 0)
        cons.append(W[loop.theta_l, loop.theta_l] <= THETA_CAP**2)
        self.problem = cp.Problem(cp.Maximize(self.beta), cons)

    def solve(self, reference: float, fault: float, alpha: float) -> Region | None:
        loop = self.loop
        rooms = [loop.limit - w for w in loop.margins(reference, fault)]
        if min(rooms) <= 0:
            return None
        for par, room in zip(self.room, rooms, strict=True):
            par.value = (room * (1 - SOLVER_SLACK)) ** 2
        self.fault.value = fault * (1 + 5 * SOLVER_SLACK)
        self.alpha.value = alpha
        info = lmi.try_solve(self.problem)
        if info.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or self.W.value is None:
            return None
        W = (lmi.solved(self.W) + lmi.solved(self.W).T) / 2
        Y = np.stack([lmi.solved(y) for y in self.Y])
        S = np.stack([lmi.solved(s) for s in self.s])
        E_aw = loop.E_aw if self.Z is None else lmi.solved(self.Z) @ np.diag(1.0 / S[0])
        # The solver's inclusions hold to its accuracy only; the LMIs are homogeneous in
        # (W, Y, S), so shrinking the ellipsoid by the numpy ratio makes them exact.
        ratio = inclusion_ratio(loop, W, Y, reference, fault) if lmi.min_eig_sym(W) > 0 else 0
        if 1.0 < ratio <= SHRINK_MAX:
            c = (ratio * (1 + 1e-9)) ** 2
            W, Y, S = W / c, Y / c, S / c
        ok, worst, ratio = recheck(loop, W, Y, S, E_aw, reference, fault, tol=0.0)
        if not ok:
            return None
        P = np.linalg.inv(W)
        beta = 1.0 / math.sqrt(P[loop.theta_l, loop.theta_l])
        if fault > 0 and fault**2 * P[loop.e_f, loop.e_f] > 1.0 + 1e-9:
            return None  # the fault step is not inside after all
        return Region(
            W=W, Y=Y, S=S, E_aw=E_aw, beta=beta,
            decay_rate=certified_decay(loop, W, Y, S, E_aw),
            reference=reference, fault=fault, lmi_max_eig=worst, inclusion=ratio,
        )  # fmt: skip


def solve_region(
    loop: SaturatedLoop, reference: float, fault: float, alpha: float = DECAY,
    design: bool = False,
) -> Region | None:
    """The largest re-checked region for ``|u| <= reference``, a fault step ``fault`` (None
    when the LMI is infeasible or its solution fails the numpy re-check)."""
    return _Problem(loop, design).solve(reference, fault, alpha)


def _bisect(feasible: Callable[[float], Region | None], hi: float) -> tuple[float, Region | None]:
    """Largest ``x`` in ``[0, hi)`` with ``feasible(x)`` a region (``feasible(0)`` first)."""
    best = feasible(0.0)
    if best is None:
        return 0.0, None
    lo = 0.0
    top = hi * (1 - REL_TOL)
    r = feasible(top)
    if r is not None:
        return top, r
    while hi - lo > REL_TOL * hi:
        mid = (lo + hi) / 2
        r = feasible(mid)
        if r is not None:
            lo, best = mid, r
        else:
            hi = mid
    return lo, best


@dataclass(frozen=True)
class SaturationCertificate:
    """Result of :func:`certify_saturation`, plain data.

    ``region`` is the certificate at the asked ``reference`` and ``fault`` (None: none);
    ``max_fault`` the largest constant fault certified at that reference, with its region
    ``fault_region``; ``max_reference`` the largest reference amplitude certified with that
    fault, with ``reference_region``; ``designed`` whether ``loop.E_aw`` was synthesised.
    """

    loop: SaturatedLoop
    reference: float
    fault: float
    min_decay: float
    region: Region | None
    max_fault: float
    fault_region: Region | None
    max_reference: float
    reference_region: Region | None
    designed: bool
    solve_time: float

    @property
    def certified(self) -> bool:
        r = self.region
        return r is not None and r.decay_rate >= self.min_decay

    def sizes(self, region: Region) -> dict[str, float]:
        """Physical sizes of a region: the largest link-angle error and fault-estimate error
        it contains (each alone), and the largest of each over the region."""
        P, W, lp = region.P, region.W, self.loop
        th, ef = lp.theta_l, lp.e_f
        return {
            "link_angle_error_rad": 1.0 / math.sqrt(P[th, th]),
            "fault_estimate_error_V": 1.0 / math.sqrt(P[ef, ef]),
            "link_angle_extent_rad": math.sqrt(W[th, th]),
            "fault_estimate_extent_V": math.sqrt(W[ef, ef]),
        }

    def table(self) -> str:
        """Human-readable report."""
        lp = self.loop
        es = lp.system
        lines = [
            f"saturated loop: {es.size} states ({', '.join(es.state_order)}), "
            f"voltage limit {lp.limit:g} V",
            "u_c = sat_V(u_f) to the observer and the fault estimate; plant input "
            "sat_V(u_c + f) (or u_c + f)",
            f"anti-windup E_aw = {np.array2string(lp.E_aw.ravel(), precision=5)}"
            + (" (designed by LMI)" if self.designed else ""),
            f"asked: |u(t)| <= {self.reference:g} V, constant fault |f| <= {self.fault:g} V, "
            f"decay >= {self.min_decay:g} 1/s",
            "",
        ]

        def describe(label: str, reg: Region | None) -> list[str]:
            if reg is None:
                return [f"{label}: none certified"]
            s = self.sizes(reg)
            return [
                f"{label}: |u| <= {reg.reference:.4g} V, |f| <= {reg.fault:.4g} V",
                f"  contains a link-angle error of {s['link_angle_error_rad']:.4g} rad "
                f"({math.degrees(s['link_angle_error_rad']):.3g} deg) and a fault-estimate "
                f"error of {s['fault_estimate_error_V']:.4g} V (each alone)",
                f"  largest over the region: |e_t:theta_l| {s['link_angle_extent_rad']:.4g} rad,"
                f" |e_f| {s['fault_estimate_extent_V']:.4g} V",
                f"  decay rate inside {reg.decay_rate:.4f} 1/s; max eig of the LMI "
                f"{float(np.max(reg.lmi_max_eig)):+.3e}; sector inclusion "
                f"{reg.inclusion:.4f} (<= 1)",
            ]

        lines += describe("region at the asked point", self.region)
        lines += describe(f"largest fault at |u| <= {self.reference:g} V: "
                          f"{self.max_fault:.4g} V", self.fault_region)
        lines += describe(f"largest reference amplitude with |f| <= {self.fault:g} V: "
                          f"{self.max_reference:.4g} V", self.reference_region)
        if lp.fault_enters:
            lines.append("note: the fault enters the error system linearly (K_f != I or the "
                         "printed observer): only f = 0 is certified")
        verdict = "verdict: certified: " if self.certified else "verdict: not certified: "
        if self.region is None:
            why = "no ellipsoid passes the LMI and its numpy re-check at the asked point"
        elif not self.certified:
            why = (f"decay rate {self.region.decay_rate:.4f} 1/s is below the required "
                   f"{self.min_decay:g} 1/s")
        else:
            why = ("invariant ellipsoid zeta^T P zeta <= 1 found and re-checked in numpy "
                   f"(solve time {self.solve_time:.2f} s)")
        lines.append(verdict + why)
        return "\n".join(lines)

    def summary(self) -> dict[str, object]:
        """JSON-friendly summary."""

        def reg(r: Region | None) -> dict[str, object] | None:
            if r is None:
                return None
            return {"reference": r.reference, "fault": r.fault, "decay_rate": r.decay_rate,
                    "beta": r.beta, "inclusion": r.inclusion, **self.sizes(r)}  # fmt: skip

        return {
            "certified": self.certified,
            "voltage_limit": self.loop.limit,
            "reference": self.reference,
            "fault": self.fault,
            "min_decay": self.min_decay,
            "anti_windup": self.loop.E_aw.tolist(),
            "designed_anti_windup": self.designed,
            "region": reg(self.region),
            "max_fault": self.max_fault,
            "fault_region": reg(self.fault_region),
            "max_reference": self.max_reference,
            "reference_region": reg(self.reference_region),
        }


def certify_saturation(
    ts: TSModel,
    gains: Gains,
    limit: float,
    reference: float = 0.0,
    fault: float = 0.0,
    E_aw: np.ndarray | None = None,
    observer: str = "corrected",
    min_decay: float = DECAY,
    design: bool = False,
) -> SaturationCertificate:
    """Certify the saturated loop: the region at ``(reference, fault)``, the largest fault
    at ``reference`` and the largest reference amplitude with ``fault``.

    ``min_decay`` is the decay rate every region's LMI imposes. ``design`` synthesises
    ``E_aw`` with the region at ``(reference, fault)`` (see :func:`design_anti_windup`); the
    three regions are then computed for that gain.
    """
    t0 = time.perf_counter()
    check_limit(limit, reference, fault)
    loop = saturated_loop(ts, gains, limit, E_aw, observer)
    if loop.fault_enters and fault > 0:
        raise FTCError(
            "--fault needs gains whose error system the fault does not enter (K_f = I, the "
            "corrected observer); these gains are certified for f = 0 only"
        )
    designed = False
    if design:
        reg = _Problem(loop, True).solve(reference, fault, min_decay)
        designed = reg is not None
        if reg is not None:
            loop = replace(loop, E_aw=reg.E_aw,
                           B1=loop.B1_free - np.einsum("nq,qp->np", loop.J, reg.E_aw)[None])
    prob = _Problem(loop, False)
    region = prob.solve(reference, fault, min_decay)
    if loop.fault_enters:
        fmax, freg = 0.0, prob.solve(reference, 0.0, min_decay)
    else:
        a1, a2 = loop.fault_factors()
        f_hi = (limit - reference) / max(a1, a2, 1e-12)
        fmax, freg = _bisect(lambda f: prob.solve(reference, f, min_decay), f_hi)
    a1, a2 = loop.fault_factors()
    r_hi = limit - max(a1, a2) * fault
    rmax, rreg = _bisect(lambda r: prob.solve(r, fault, min_decay), r_hi)
    return SaturationCertificate(
        loop=loop, reference=reference, fault=fault, min_decay=min_decay, region=region,
        max_fault=fmax, fault_region=freg, max_reference=rmax, reference_region=rreg,
        designed=designed, solve_time=time.perf_counter() - t0,
    )  # fmt: skip


def design_anti_windup(
    ts: TSModel, gains: Gains, limit: float, reference: float = 0.0, fault: float = 0.0,
    observer: str = "corrected", min_decay: float = DECAY,
) -> Region | None:
    """An anti-windup gain ``E_aw`` that maximises the region at ``(reference, fault)``:
    the same LMI with ``Z = E_aw S_1`` as a variable, ``E_aw = Z S_1^-1`` (``Region.E_aw``),
    re-checked in numpy with that ``E_aw`` substituted."""
    check_limit(limit, reference, fault)
    loop = saturated_loop(ts, gains, limit, None, observer)
    return _Problem(loop, True).solve(reference, fault, min_decay)


def export_payload(cert: SaturationCertificate) -> dict[str, object]:
    """``--export`` JSON: the vertex matrices of the saturated loop, each region's ``P``,
    ``W``, ``Y``, ``S`` (0-based vertex indices) and the summary."""
    lp = cert.loop
    out = lp.system.export()
    out["kind"] = "saturation"
    out["vertices"] = [
        {"index": [int(x) for x in idx], "A": a.tolist(), "K": K.tolist(), "k_f": kf.tolist(),
         "B1": b1.tolist(), "B2": b2.tolist()}
        for idx, a, K, kf, b1, b2 in zip(
            lp.system.index, lp.A, lp.K, lp.k_f, lp.B1, lp.B2, strict=True
        )
    ]  # fmt: skip

    def reg(r: Region | None) -> dict[str, object] | None:
        if r is None:
            return None
        return {"P": r.P.tolist(), "level": 1.0, "W": r.W.tolist(), "Y": r.Y.tolist(),
                "S": r.S.tolist(), "E_aw": r.E_aw.tolist(), "reference": r.reference,
                "fault": r.fault, "decay_rate": r.decay_rate}  # fmt: skip

    out["regions"] = {
        "asked": reg(cert.region),
        "max_fault": reg(cert.fault_region),
        "max_reference": reg(cert.reference_region),
    }
    out["certificate"] = cert.summary()
    return out
