"""Certified LMI design of the observer (7) and the PID-FTTC law (8) (``--method lmi``).

The derivation is in ``docs/design.md``; in short:

* **Matched fault.** ``K_f = I``: the fault enters through the input matrix, so the
  fault-to-tracking gain ``B_i Delta_j^-1 (K_f - I)`` of the error system is exactly zero.
* **D term.** ``K_D`` is fixed (zero by default). With the causal model-based derivative
  ``(e_yr')_est = C (A (e_t + e_s) - B (v + fhat))`` the D term only re-parametrises the
  proportional gain: the tracking block becomes ``A_i - B_i Delta^-1 (K_P C + K_D C A_i)``,
  which for ``C = I4`` any ``K_P`` already spans. A user ``K_D`` (vertex-independent) is
  accepted and folded into the plant: ``A'_i = (I - B_i Delta^-1 K_D C) A_i``.
* **Integral action.** One channel ``x_I' = H_int e_yr`` (default the link angle,
  ``H_int = [0 0 1 0]``), so ``n_I = p = 1``.
* **Separation.** The error matrix is block upper-triangular: ``(e_s, e_f)`` does not see
  ``(e_t, x_I)``. The two diagonal blocks are designed separately and certified jointly
  (:func:`ftc.synthesis.certificate.certify`).

Tracking LMI (state feedback on ``zeta_c = (e_t, x_I)``, vertex pairs ``(i, j)``)::

    He(Acal_i X - Bcal_i Y_j) + 2 alpha_t X <= -eps I,   I <= X <= kappa I,
    [[rho_t I, Y_j], [Y_j^T, X]] >= 0,                  minimise rho_t,

with ``Acal_i = [[A'_i, 0], [H_int C, 0]]``, ``Bcal_i = [B_i Delta^-1; 0]`` and
``Kcal_j = [K_Pj C, K_Ij] = Y_j X^-1``. The last LMI bounds ``Kcal_j X Kcal_j^T <= rho_t``,
hence ``|Kcal_j| <= sqrt(rho_t)``. For ``C = [I3 0]`` (``outputs="partial"``) the LMI is
the full-state one and the D term on theta_l realises the ``omega_l`` column of the state
gain (``partial="derivative"``, the default; in the engine it feeds back the observer's
estimate of ``omega_l``, so the state feedback is exact in the tracking block only); the
structural alternative (``X`` block-diagonal between measured and unmeasured coordinates,
a zero ``omega_l`` column of ``Kcal_j``) is infeasible for this robot (:func:`design_tracking`).

Observer (``observer_design="matched"``, default; :func:`design_observer_matched`): first
``E`` so that ``N_k = T1 A_k + E C`` is as close to ``-sigma I`` as the decay rate allows
(then ``Phi (e_y' + sigma e_y)`` measures ``Phi C G e_f`` directly, the point of (7)'s
``sigma``: ``Phi C (N_k + sigma I)`` vanishes although ``N_k + sigma I`` does not),
then ``Phi`` by an LMI with the paper's Lyapunov structure ``diag(Q_s, Gamma^-1)`` in which
the estimation block is linear in ``Phi``: decay rate, a fault-channel rate
``He(Gamma Phi C G) >= 2 fault_bandwidth`` and the least direct disturbance gain.
``observer_design="eta"`` (:func:`design_observer_eta`): with ``eta = e_f + Gamma Phi C
e_s`` (vertex-independent ``Phi``) the estimation block is a standard observer error::

    [e_s; eta]' = (Acal_o,k - Lcal Ccal) [e_s; eta],   Ccal = [C, 0],
    Acal_o,k = [[T1 A_k, G_k], [0, 0]],   Lcal = [G_k Gamma Phi - E_k; sigma Gamma Phi],

and the minimum-gain ``Lcal`` with the decay rate is one LMI; ``Phi = Gamma^-1 Lbot /
sigma``, ``E_k = G_k Gamma Phi - Ltop``. Both: ``N_k = T1 A_k + E_k C`` (30),
``L_k = N_k T2 - E_k`` (28), ``G_k = T1 B_k`` (31), with ``T1, T2`` from (24).

Departures from the paper: this is not Theorem 1 (for that see
:mod:`ftc.synthesis.theorem1`); the observer gain and ``Phi`` are vertex-independent (this
makes the ``eta`` change of variables a constant similarity and the vertex representation
exact); the integral action has one channel, not ``n``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import cvxpy as cp
import numpy as np

from ftc import DesignError, FTCError, InternalError
from ftc.control.gains import Gains
from ftc.model.params import Params
from ftc.model.ts import TSModel
from ftc.synthesis import lmi
from ftc.synthesis.assemble import assemble_gains, gain_sizes, observer_matrices

#: Default integral channel: the link angle theta_l (state 3) when it is measured.
LINK_ANGLE = 2

#: Weight of the trace regulariser beside the gain bound: it keeps the Lyapunov variable
#: away from its scale bound (an unregularised optimum sits on ``X = kappa I`` in some
#: direction, which Clarabel reports as "optimal_inaccurate").
REG = 1e-2

#: Default design settings (also the CLI defaults).
DEFAULTS: dict[str, Any] = {
    "decay_tracking": 0.5,
    "decay_observer": 1.0,
    "design_margin": 0.1,
    "sigma": 2.0,
    "Gamma": 1.0,
    "kappa": 1e4,
    "max_gain": 1e3,
    "fault_bandwidth": 100.0,
}


def observer_split(C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``[T1 T2] = [I_n; C]^+`` (24); then ``T1 + T2 C = I_n`` (23)."""
    n = C.shape[1]
    T = np.linalg.pinv(np.vstack([np.eye(n), C]))
    T1, T2 = T[:, :n], T[:, n:]
    if not np.allclose(T1 + T2 @ C, np.eye(n), atol=1e-12):
        raise InternalError("(23) fails: [I; C]^+ does not give T1 + T2 C = I")
    return T1, T2


def default_h_int(C: np.ndarray) -> np.ndarray:
    """``H_int`` picking the link angle out of ``y`` (row of C that measures theta_l)."""
    rows = np.flatnonzero(np.isclose(C[:, LINK_ANGLE], 1.0) & (np.abs(C).sum(axis=1) == 1.0))
    if rows.size == 0:
        raise FTCError("C does not measure the link angle theta_l: give H_int explicitly")
    H = np.zeros((1, C.shape[0]))
    H[0, rows[0]] = 1.0
    return H


def _measured_split(C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Measured and unmeasured state indices for a selection matrix C (rows of I)."""
    n = C.shape[1]
    if C.shape[0] == n and np.linalg.matrix_rank(C) == n:
        return np.arange(n), np.arange(0)
    is_sel = np.all(np.isin(C, (0.0, 1.0))) and np.all(C.sum(axis=1) == 1.0)
    if not (is_sel and np.linalg.matrix_rank(C) == C.shape[0]):
        raise FTCError(
            "partial-output design needs C to select states (rows of the identity); "
            "this C mixes states"
        )
    meas = np.flatnonzero(C.sum(axis=0) > 0)
    return meas, np.setdiff1d(np.arange(n), meas)


def _as_matrix(x: Any, shape: tuple[int, int], name: str) -> np.ndarray:
    arr = np.array(x, dtype=float)
    if arr.size == shape[0] * shape[1]:
        arr = arr.reshape(shape)
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        raise FTCError(f"{name} must be a finite {shape[0]}x{shape[1]} matrix")
    return arr


def derivative_rows(ts: TSModel) -> np.ndarray:
    """Outputs whose model derivative is vertex-independent and input-free.

    For such a row ``r`` (``C_r B_i = 0`` and ``C_r A_i`` the same at every vertex) the
    model-based derivative ``(e_yr')_est,r = C_r A (e_t + e_s)`` is linear in the error
    with a constant row, and a D gain on it leaves ``Delta = I`` (Assumption 4 holds
    trivially). For this robot: theta_m (derivative omega_m) and theta_l (omega_l).
    """
    A, B, C = ts.A, ts.B, ts.C
    rows = [
        r
        for r in range(C.shape[0])
        if np.all(C[r] @ B == 0) and all(np.array_equal(C[r] @ a, C[r] @ A[0]) for a in A)
    ]
    return np.array(rows, dtype=int)


def _tracking_plant(
    ts: TSModel, H_int: np.ndarray, KD: np.ndarray
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """``Acal_i = [[A'_i, 0], [H_int C, 0]]``, ``Bcal_i = [B_i Delta_i^-1; 0]`` with a fixed
    K_D folded in: ``A'_i = (I - B_i Delta_i^-1 K_D C) A_i``."""
    A, B, C = ts.A, ts.B, ts.C
    h, n, p = B.shape
    nI = H_int.shape[0]
    Acal, Bcal = [], []
    for i in range(h):
        Dinv = np.linalg.inv(np.eye(p) + KD @ C @ B[i])
        Ai = (np.eye(n) - B[i] @ Dinv @ KD @ C) @ A[i]
        Acal.append(np.block([[Ai, np.zeros((n, nI))], [H_int @ C, np.zeros((nI, nI))]]))
        Bcal.append(np.vstack([B[i] @ Dinv, np.zeros((nI, p))]))
    return Acal, Bcal


def state_feedback_lmi(
    Acal: list[np.ndarray],
    Bcal: list[np.ndarray],
    decay: float,
    kappa: float,
    what: str,
    relax: str,
    zero_columns: np.ndarray | None = None,
) -> dict[str, Any]:
    """Decay-rate state feedback for the pairs ``(i, j)``: ``Kcal_j = Y_j X^-1``.

    ``He(Acal_i X - Bcal_i Y_j) + 2 decay X <= -eps I``, ``I <= X <= kappa I``,
    ``[[rho I, Y_j], [Y_j^T, X]] >= 0``; minimise ``rho + REG tr(X)/n``. With
    ``zero_columns`` the structural constraint ``X[u, others] = 0``, ``Y_j[:, u] = 0`` makes
    those columns of ``Kcal_j`` zero.
    """
    h = len(Acal)
    nt, p = Bcal[0].shape
    eps = lmi.margin(*Acal, *Bcal)
    X = cp.Variable((nt, nt), symmetric=True)
    Y = [cp.Variable((p, nt)) for _ in range(h)]
    rho = cp.Variable(nonneg=True)
    cons = [X >> np.eye(nt), X << kappa * np.eye(nt)]
    if zero_columns is not None and zero_columns.size:
        others = np.setdiff1d(np.arange(nt), zero_columns)
        for u in zero_columns:
            cons.append(X[int(u), others] == 0)
            cons += [Yj[:, int(u)] == 0 for Yj in Y]
    for i in range(h):
        for j in range(h):
            M = Acal[i] @ X - Bcal[i] @ Y[j]
            cons.append(lmi.sym(M + M.T + 2 * decay * X) << -eps * np.eye(nt))
    for j in range(h):
        cons.append(lmi.bmat_sym([[rho * np.eye(p), Y[j]], [None, X]]) >> 0)
    prob = cp.Problem(cp.Minimize(rho + REG * cp.trace(X) / nt), cons)
    info = lmi.solve(prob, what, relax)
    Xs = lmi.solved(X)
    Xv = (Xs + Xs.T) / 2
    Kcal = [Yj.value @ np.linalg.inv(Xv) for Yj in Y]
    worst = max(
        lmi.max_eig_sym(
            (Acal[i] - Bcal[i] @ Kcal[j]) @ Xv
            + Xv @ (Acal[i] - Bcal[i] @ Kcal[j]).T
            + 2 * decay * Xv
        )
        for i in range(h)
        for j in range(h)
    )
    if worst >= 0 or lmi.min_eig_sym(Xv) <= 0:
        raise DesignError(
            f"{what} was reported solved but fails the numpy re-check (max eig "
            f"{worst:.2e}); {relax}"
        )
    return {
        "Kcal": Kcal,
        "X": Xv,
        "info": info,
        "lmi_max_eig": worst,
        "rho": float(lmi.solved(rho)),
    }


def design_tracking(
    ts: TSModel,
    H_int: np.ndarray,
    KD: np.ndarray | None,
    decay: float,
    kappa: float,
    partial: str = "derivative",
    tracking_lmi: Callable[..., dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """Tracking LMI: returns ``KP`` (h, p, m), ``KI`` (h, p, nI), ``KD`` (h, p, m), info.

    ``tracking_lmi`` replaces :func:`state_feedback_lmi` (same arguments and result; the
    discrete-time LMI of :mod:`ftc.synthesis.discrete_design` for a control period); the
    gain recovery below only uses the structure ``v = Kcal_j (e_t, x_I)`` of the law.

    Full outputs: state feedback on ``(e_t, x_I)`` with the user's fixed ``K_D`` folded in.
    Partial outputs (``C = [I3 0]``):

    * ``partial="derivative"`` (default): the design is a full-state one and the
      unmeasured ``omega_l`` column of the state gain is realised by the D term on
      theta_l, whose model derivative is exactly ``omega_l`` (see :func:`derivative_rows`);
      ``K_P C + K_D C A = K_state`` holds exactly at every vertex. The engine's derivative
      uses the observer's estimate of ``omega_l``, so the loop is this state feedback in
      the tracking block (``e_s = 0``) only; the error system certifies the coupling.
    * ``partial="structural"``: ``X`` block-diagonal and ``Y`` zero on the unmeasured
      states. This is infeasible for this robot whatever the decay rate: ``A_44 = 0`` and
      ``B_4 = 0`` make the omega_l diagonal entry of the LMI equal to ``2 alpha X_44 >= 0``.
      The check is made before any solve and reported as such.
    """
    A, B, C = ts.A, ts.B, ts.C
    h, n, p = B.shape
    m = C.shape[0]
    meas, unmeas = _measured_split(C)
    Cp = np.linalg.pinv(C)
    sfb = state_feedback_lmi if tracking_lmi is None else tracking_lmi
    head = f"tracking LMI (decay {decay:.3g} 1/s, {h * h} vertex pairs"
    if unmeas.size == 0 or partial == "structural":
        K_D = np.zeros((p, m)) if KD is None else KD
        Acal, Bcal = _tracking_plant(ts, H_int, K_D)
        if unmeas.size:
            for u in unmeas:
                pairs = zip(Acal, Bcal, strict=True)
                if all(a[u, u] == 0 and np.all(b[u] == 0) for a, b in pairs):
                    raise DesignError(
                        f"{head}, structural constraint) is infeasible for every decay rate: "
                        f"state {u + 1} is unmeasured, has no self-damping (A[{u + 1},{u + 1}]"
                        f" = 0) and no input (B[{u + 1}] = 0), so with X block-diagonal the "
                        f"LMI's diagonal entry is 2 alpha X[{u + 1},{u + 1}] >= 0; use "
                        "--partial-method derivative or --outputs full"
                    )
        res = sfb(
            Acal,
            Bcal,
            decay,
            kappa,
            head + (", structural constraint)" if unmeas.size else ")"),
            "lower --decay-tracking or raise kappa",
            zero_columns=unmeas,
        )
        Kcal = res["Kcal"]
        KP = np.stack([Kc[:, :n] @ Cp for Kc in Kcal])
        KDs = np.stack([K_D] * h)
    elif partial == "derivative":
        if KD is not None and np.any(KD != 0):
            raise FTCError("with partial outputs K_D is set by the design: do not give --kd")
        rows = derivative_rows(ts)
        CA = C @ A[0]
        if rows.size == 0 or np.linalg.matrix_rank(CA[np.ix_(rows, unmeas)]) < unmeas.size:
            raise DesignError(
                "partial-output design: the unmeasured states are not reached by the model "
                "derivative of any output; use --outputs full"
            )
        Acal, Bcal = _tracking_plant(ts, H_int, np.zeros((p, m)))
        res = sfb(
            Acal,
            Bcal,
            decay,
            kappa,
            head + ", full state; omega_l by the D term)",
            "lower --decay-tracking or raise kappa",
        )
        Kcal = res["Kcal"]
        KP_l, KD_l = [], []
        for Kc in Kcal:
            Ks = Kc[:, :n]
            kd_r = np.linalg.lstsq(CA[np.ix_(rows, unmeas)].T, Ks[:, unmeas].T, rcond=None)[0].T
            Kd = np.zeros((p, m))
            Kd[:, rows] = kd_r
            KP_l.append((Ks - Kd @ CA) @ Cp)
            KD_l.append(Kd)
        KP, KDs = np.stack(KP_l), np.stack(KD_l)
    else:
        raise FTCError(f"partial={partial!r}: expected 'derivative' or 'structural'")
    KI = np.stack([Kc[:, n:] for Kc in Kcal])
    # numpy re-check: the tracking block of the error system built from the recovered
    # gains (as ftc.synthesis.error_system does) is the designed closed loop, pair by pair.
    err = 0.0
    for i in range(h):
        for j in range(h):
            Dinv = np.linalg.inv(np.eye(p) + KDs[j] @ C @ B[i])
            top = np.hstack(
                [A[i] - B[i] @ Dinv @ (KP[j] @ C + KDs[j] @ C @ A[i]), -B[i] @ Dinv @ KI[j]]
            )
            ref = (Acal[i] - Bcal[i] @ Kcal[j])[:n]
            err = max(err, float(np.abs(top - ref).max() / max(1.0, np.abs(ref).max())))
    if err > 1e-9:
        raise DesignError(f"{head}): gain recovery failed (error {err:.1e}); use --outputs full")
    res.update({"KP": KP, "KI": KI, "KD": KDs})
    return res


def design_observer_eta(
    ts: TSModel,
    T1: np.ndarray,
    decay: float,
    kappa: float,
) -> dict[str, Any]:
    """Minimum-gain observer LMI in the ``eta`` coordinates (``observer_design="eta"``).

    Returns ``Lcal`` ((n+p) x m), ``P_o``, solve info; see the module docstring.
    """
    A, B, C = ts.A, ts.B, ts.C
    h, n, p = B.shape
    m = C.shape[0]
    no = n + p
    Ccal = np.hstack([C, np.zeros((m, p))])
    Ao = [
        np.block([[T1 @ A[k], T1 @ B[k]], [np.zeros((p, n)), np.zeros((p, p))]]) for k in range(h)
    ]
    eps = lmi.margin(*Ao, Ccal)
    P = cp.Variable((no, no), symmetric=True)
    W = cp.Variable((no, m))
    rho = cp.Variable(nonneg=True)
    cons = [P >> np.eye(no), P << kappa * np.eye(no)]
    for k in range(h):
        M = P @ Ao[k] - W @ Ccal
        cons.append(lmi.sym(M + M.T + 2 * decay * P) << -eps * np.eye(no))
    cons.append(lmi.bmat_sym([[rho * np.eye(m), W.T], [None, P]]) >> 0)
    prob = cp.Problem(cp.Minimize(rho + REG * cp.trace(P) / no), cons)
    what = f"observer LMI (decay {decay:.3g} 1/s, {h} vertices)"
    info = lmi.solve(prob, what, "lower --decay-observer or raise kappa")
    Ps = lmi.solved(P)
    Pv = (Ps + Ps.T) / 2
    Lcal = np.linalg.solve(Pv, lmi.solved(W))
    worst = max(
        lmi.max_eig_sym((Ao[k] - Lcal @ Ccal).T @ Pv + Pv @ (Ao[k] - Lcal @ Ccal) + 2 * decay * Pv)
        for k in range(h)
    )
    if worst >= 0 or lmi.min_eig_sym(Pv) <= 0:
        raise DesignError(
            f"{what} was reported solved but fails the numpy re-check (max eig {worst:.2e}); "
            "lower --decay-observer"
        )
    return {"Lcal": Lcal, "P": Pv, "info": info, "lmi_max_eig": worst, "rho": rho.value}


def noise_weights(ts: TSModel) -> np.ndarray:
    """Row-wise disturbance weights ``diag(max(|R_r|, 0.1 max|R|))`` (n x n).

    Each row of ``R d`` is treated as an independent disturbance, so that a design cannot
    rely on an exact cancellation between rows of ``R`` (the plant realises ``R d`` on
    position rows as per-step increments, not as in the T-S model).
    """
    r = np.abs(ts.R).max(axis=(0, 2))
    if not np.any(r > 0):
        return np.eye(ts.A.shape[1])
    return np.diag(np.maximum(r, 0.1 * r.max()))


def design_observer_matched(
    ts: TSModel,
    T1: np.ndarray,
    sigma: float,
    Gamma: np.ndarray,
    decay: float,
    kappa: float,
    fault_bandwidth: float,
) -> dict[str, Any]:
    """Sigma-matched observer (``observer_design="matched"``, the default), two LMIs.

    1. ``E`` with ``N_k = T1 A_k + E C`` as close as the decay rate allows to ``-sigma I``
       (then in ``Phi (e_y' + sigma e_y) = Phi C ((N_k + sigma I) e_s + G e_f + T1 R d)``
       the first term is small: the adaptation law (7) sees the fault-estimation error
       directly, which is the point of its ``sigma`` term and what the printed
       ``N_i = -1.996 I`` do; ``docs/design.md`` gives the sizes):
       ``He(P_s T1 A_k + W C) + 2 alpha P_s <= -eps I``,
       ``I <= P_s <= kappa I``, minimise ``|W - P_s E*|_F`` with ``E*`` the least-squares
       solution of ``T1 A_k + E C = -sigma I``; ``E = P_s^-1 W``.
    2. ``Phi`` with the paper's Lyapunov structure ``P = diag(Q_s, Gamma^-1)`` on
       ``(e_s, e_f)``, in which the estimation block is linear in ``Phi``:
       ``He(P A_est,k) + 2 alpha P <= -eps I``, the fault channel's rate
       ``He(Gamma Phi C G_k) >= 2 fault_bandwidth I``, minimise the direct disturbance gain
       ``|Gamma Phi C T1 R_w|_F`` (:func:`noise_weights`).
    """
    A, B, C = ts.A, ts.B, ts.C
    h, n, p = B.shape
    m = C.shape[0]
    G = [T1 @ B[k] for k in range(h)]
    # 1. E
    rhs = np.hstack([-(T1 @ A[k] + sigma * np.eye(n)) for k in range(h)])
    E_star = np.linalg.lstsq(np.hstack([C] * h).T, rhs.T, rcond=None)[0].T
    eps = lmi.margin(*(T1 @ a for a in A), C)
    Ps = cp.Variable((n, n), symmetric=True)
    W = cp.Variable((n, m))
    cons = [Ps >> np.eye(n), Ps << kappa * np.eye(n)]
    for k in range(h):
        M = Ps @ T1 @ A[k] + W @ C
        cons.append(lmi.sym(M + M.T + 2 * decay * Ps) << -eps * np.eye(n))
    prob = cp.Problem(cp.Minimize(cp.norm(W - Ps @ E_star, "fro") + REG * cp.trace(Ps) / n), cons)
    what1 = f"observer LMI 1 (state estimate, decay {decay:.3g} 1/s, {h} vertices)"
    info1 = lmi.solve(prob, what1, "lower --decay-observer or raise kappa")
    Pss = lmi.solved(Ps)
    Psv = (Pss + Pss.T) / 2
    E = np.linalg.solve(Psv, lmi.solved(W))
    N = [T1 @ A[k] + E @ C for k in range(h)]
    worst1 = max(lmi.max_eig_sym(Psv @ N[k] + N[k].T @ Psv + 2 * decay * Psv) for k in range(h))
    if worst1 >= 0:
        raise DesignError(f"{what1} fails the numpy re-check (max eig {worst1:.2e})")
    # 2. Phi
    Gi = np.linalg.inv(Gamma)
    Rw = noise_weights(ts)
    Qs = cp.Variable((n, n), symmetric=True)
    Phi = cp.Variable((p, m))
    P = cp.bmat([[Qs, np.zeros((n, p))], [np.zeros((p, n)), Gi]])
    cons = [Qs >> 1e-3 * np.eye(n), Qs << kappa * np.eye(n)]
    eps2 = lmi.margin(*N, *G, np.eye(p) * fault_bandwidth)
    for k in range(h):
        PA = cp.bmat(
            [
                [Qs @ N[k], Qs @ G[k]],
                [-Phi @ C @ (N[k] + sigma * np.eye(n)), -Phi @ C @ G[k]],
            ]
        )
        cons.append(lmi.sym(PA + PA.T + 2 * decay * P) << -eps2 * np.eye(n + p))
        GPG = Gamma @ Phi @ C @ G[k]
        cons.append(lmi.sym(GPG + GPG.T) >> 2 * fault_bandwidth * np.eye(p))
    noise = cp.norm(Gamma @ Phi @ C @ T1 @ Rw, "fro")
    prob = cp.Problem(cp.Minimize(noise + REG * cp.norm(Phi, "fro") / fault_bandwidth), cons)
    what2 = (
        f"observer LMI 2 (fault estimate, decay {decay:.3g} 1/s, fault bandwidth "
        f"{fault_bandwidth:g} 1/s)"
    )
    info2 = lmi.solve(prob, what2, "lower --fault-bandwidth or --decay-observer")
    Phiv = lmi.solved(Phi)
    Qss = lmi.solved(Qs)
    Qv = (Qss + Qss.T) / 2
    Pv = np.block([[Qv, np.zeros((n, p))], [np.zeros((p, n)), Gi]])
    worst2 = -np.inf
    for k in range(h):
        Aest = np.block(
            [
                [N[k], G[k]],
                [-Gamma @ Phiv @ C @ (N[k] + sigma * np.eye(n)), -Gamma @ Phiv @ C @ G[k]],
            ]
        )
        worst2 = max(worst2, lmi.max_eig_sym(Pv @ Aest + Aest.T @ Pv + 2 * decay * Pv))
    if worst2 >= 0 or lmi.min_eig_sym(Qv) <= 0:
        raise DesignError(f"{what2} fails the numpy re-check (max eig {worst2:.2e})")
    return {
        "E": E,
        "Phi": Phiv,
        "info": info2,
        "info1": info1,
        "lmi_max_eig": max(worst1, worst2),
        "noise_gain": float(noise.value),
    }


def design_gains(
    ts_model: TSModel,
    decay_tracking: float = DEFAULTS["decay_tracking"],
    decay_observer: float = DEFAULTS["decay_observer"],
    design_margin: float = DEFAULTS["design_margin"],
    sigma: float = DEFAULTS["sigma"],
    Gamma: float | np.ndarray = DEFAULTS["Gamma"],
    kappa: float = DEFAULTS["kappa"],
    max_gain: float = DEFAULTS["max_gain"],
    H_int: np.ndarray | None = None,
    KD: np.ndarray | None = None,
    partial: str = "derivative",
    observer_design: str = "matched",
    fault_bandwidth: float = DEFAULTS["fault_bandwidth"],
    params: Params | dict[str, float] | None = None,
    model: str = "table1",
    name: str = "design",
    tracking_lmi: Callable[..., dict[str, Any]] | None = None,
) -> Gains:
    """Design certified observer and PID-FTTC gains by LMIs (see the module docstring).

    Parameters
    ----------
    ts_model
        Design model (vertices and C; ``C = I4`` or ``[I3 0]``).
    decay_tracking, decay_observer
        Required decay rates [1/s] of the tracking and estimation loops. The LMIs are
        solved for ``(1 + design_margin)`` times these, so that the certificate's own
        bisection (with its margins) still finds the required rates.
    sigma, Gamma
        Adaptation law scalars of (7); they scale Phi and leave the error dynamics alone.
    kappa
        Bound on the condition number of the Lyapunov variables (``I <= X <= kappa I``).
    max_gain
        Largest acceptable entry of any gain matrix; a design that needs more is refused
        (it would only work in exact arithmetic).
    H_int
        Integral channel(s), ``(nI, m)`` with ``nI <= p``; default the link angle.
    KD
        Fixed, vertex-independent derivative gain ``(p, m)``; default zero. Not allowed
        with ``partial="derivative"``, where the design sets it.
    partial
        Partial-output formulation, see :func:`design_tracking`.
    observer_design, fault_bandwidth
        ``"matched"`` (default, :func:`design_observer_matched`, with the fault channel's
        rate ``fault_bandwidth`` [1/s]) or ``"eta"`` (:func:`design_observer_eta`, the
        minimum-gain observer in the ``eta`` coordinates).
    params, model
        Recorded in the settings (so that ``ftc certify`` rebuilds the same model).
    tracking_lmi
        Replaces the tracking LMI (:func:`design_tracking`); default the continuous one.

    Returns
    -------
    Gains
        With provenance (method, solver, statuses, solve times, library versions) and the
        design settings.

    Raises
    ------
    FTCError
        On a bad argument (bad input: exit 2).
    DesignError
        If an LMI is infeasible or its solution fails the numpy re-check, or the design
        needs a gain above ``max_gain``; the message names the LMI and what to relax.
    """
    t0 = time.perf_counter()
    B, C = ts_model.B, ts_model.C
    h, n, p = B.shape
    m = C.shape[0]
    for label, val in (("decay_tracking", decay_tracking), ("decay_observer", decay_observer)):
        if not (np.isfinite(val) and val > 0):
            raise FTCError(f"{label}={val!r} must be a positive decay rate [1/s]")
    if not (np.isfinite(sigma) and sigma > 0):
        raise FTCError(f"sigma={sigma!r} must be positive")
    if not (0 <= design_margin < 10):
        raise FTCError(f"design_margin={design_margin!r} must be in [0, 10)")
    Gm = np.asarray(Gamma, dtype=float)
    Gm = Gm * np.eye(p) if Gm.ndim == 0 else Gm
    if Gm.shape != (p, p) or lmi.min_eig_sym(Gm) <= 0 or lmi.asymmetry(Gm) > 0:
        raise FTCError("Gamma must be a symmetric positive definite p x p matrix (or scalar)")
    H = default_h_int(C) if H_int is None else _as_matrix(H_int, (np.size(H_int) // m, m), "H_int")
    if H.shape[0] > p:
        raise FTCError(f"H_int has {H.shape[0]} integral channels, more than the {p} input(s)")
    K_D = None if KD is None else _as_matrix(KD, (p, m), "K_D")
    for i in range(h if K_D is not None else 0):
        if abs(np.linalg.det(np.eye(p) + K_D @ C @ B[i])) < 1e-9:
            raise FTCError("Assumption 4 fails for this K_D: I + K_D C B_i is singular")
    T1, T2 = observer_split(C)
    fac = 1.0 + design_margin
    trk = design_tracking(
        ts_model, H, K_D, decay_tracking * fac, kappa, partial, tracking_lmi
    )
    G = np.stack([T1 @ B[k] for k in range(h)])
    if observer_design == "matched":
        if not (np.isfinite(fault_bandwidth) and fault_bandwidth > 0):
            raise FTCError(f"fault_bandwidth={fault_bandwidth!r} must be positive [1/s]")
        obs = design_observer_matched(
            ts_model, T1, sigma, Gm, decay_observer * fac, kappa, fault_bandwidth
        )
        Phi = obs["Phi"]
        E = np.stack([obs["E"]] * h)
    elif observer_design == "eta":
        obs = design_observer_eta(ts_model, T1, decay_observer * fac, kappa)
        Lcal = obs["Lcal"]
        Ltop, Lbot = Lcal[:n], Lcal[n:]
        Phi = np.linalg.solve(Gm, Lbot) / sigma
        E = np.stack([G[k] @ Gm @ Phi - Ltop for k in range(h)])
    else:
        raise FTCError(f"observer_design={observer_design!r}: expected 'matched' or 'eta'")
    observer = observer_matrices(ts_model, T1, T2, E)
    wall = time.perf_counter() - t0

    KP, KI, KDs = trk["KP"], trk["KI"], trk["KD"]
    gains_abs = gain_sizes(KP=KP, KI=KI, KD=KDs, L=observer.L, N=observer.N, Phi=Phi)
    worst_gain = max(gains_abs, key=gains_abs.__getitem__)
    if gains_abs[worst_gain] > max_gain:
        raise DesignError(
            f"the design needs |{worst_gain}| up to {gains_abs[worst_gain]:.3g} > max_gain "
            f"{max_gain:g}; lower the decay rates or raise max_gain"
        )
    if isinstance(params, Params):
        params = params.to_dict()
    settings: dict[str, Any] = {
        "outputs": "full" if m == n else "partial" if m == n - 1 else "custom",
        "model": model,
        "method": "lmi",
        "decay_tracking": decay_tracking,
        "decay_observer": decay_observer,
        "design_margin": design_margin,
        "kappa": kappa,
        "max_gain": max_gain,
        "sigma": sigma,
        "Gamma": Gm.tolist(),
        "observer_design": observer_design,
        "fault_bandwidth": fault_bandwidth if observer_design == "matched" else None,
        "H_int": H.tolist(),
        "KD": None if K_D is None else K_D.tolist(),
        "partial": partial if m < n else None,
        "Kf": "identity (matched fault)",
        "observer": "corrected",
        "derivative": "model",
    }
    if params is not None:
        settings["params"] = dict(params)
    provenance = {
        "method": "lmi",
        "status": {
            "tracking": trk["info"].status,
            "observer": obs["info"].status,
            **({"observer_state": obs["info1"].status} if "info1" in obs else {}),
        },
        "solve_time_s": {
            "tracking": trk["info"].to_json(),
            "observer": obs["info"].to_json(),
            **({"observer_state": obs["info1"].to_json()} if "info1" in obs else {}),
            "total_wall_s": round(wall, 6),
        },
        "lmi_max_eig": {"tracking": trk["lmi_max_eig"], "observer": obs["lmi_max_eig"]},
        "design_decay": {"tracking": decay_tracking * fac, "observer": decay_observer * fac},
        "max_abs_gain": gains_abs,
    }
    return assemble_gains(
        ts_model,
        T1,
        T2,
        observer,
        Phi=np.stack([Phi] * h),
        Gamma=Gm,
        sigma=sigma,
        KP=KP,
        KI=KI,
        KD=KDs,
        H_int=H,
        name=name,
        settings=settings,
        provenance=provenance,
    )
