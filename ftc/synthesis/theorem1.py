"""Theorem 1 of the paper, reconstructed (``ftc design --method paper``).

Theorem 1 (38)-(53) cannot be transcribed as printed (``../shared/notes/paper-errata.md``;
``docs/design.md`` lists every deviation beside the equation it replaces). This module keeps
its structure: one block-diagonal Lyapunov function for the tracking loop, the observer and
the fault estimate, the congruence with ``X = diag(X_c, X_3, I)`` (89)-(92), the Lemma 1
terms ``Q_r`` of (57)-(66), and the bilinear observer cross term relaxed by Lemma 2 with
``J = I`` at the fixed scalar ``psi`` (101)-(107). With the paper's scalars ``sigma = 2,
mu = 1, psi = 1, Gamma = 1`` (``beta = 2`` has no role, see below) it solves, for every
vertex triple ``(i, j, k)``::

    [[ Lam_ijk          Y_ik      psi Z_k^T   Pq ]
     [  *              -psi I     0           0  ]
     [  *               *        -psi I       0  ]
     [  *               *         *          -Qq ]]  <= -eps I,

with, in the coordinates ``(e_t, x_I | e_s | e_f)``,

* ``Lam_ijk[c, c] = He(Acal_i X_c - Bcal_i Y_j)`` (replaces (44)/(99) and the x_t block;
  ``Y_j = [K_Pj C, K_Ij] X_c`` replaces (119)-(120)),
* ``Lam_ijk[c, f] = -[B_i; 0]`` (``K_f = I``, replaces ``W_Dij B_i K_fj``),
* ``Lam_ijk[s, s] = He(T1 A_k X_3 + S_k)`` (45), ``S_k = E_k C X_3`` (122),
* ``Lam_ijk[s, f] = F_k`` (``G_k``, corrected observer; ``B_k`` printed) (97),
* ``Lam_ijk[f, f] = -(1/sigma) He(Phi_k C F_i) + (3/mu) q I`` ((46), see the docs),
* Lemma 2 for ``-Xi_i^T C^T Phi_k^T`` in ``[s, f]``: ``Y_ik = -E_s Xi_i^T``,
  ``Z_k = C^T Phi_k^T E_f^T``, ``Xi_i = X_3 + (1/sigma)(T1 A_i X_3 + S_i)`` (47),
* Lemma 1 terms ``(2/mu) q X E_t^T E_t X`` and ``(2/mu) q X_3^2`` by the Schur columns
  ``Pq`` (113) with ``Qq = (mu / 2q) I`` (the inverse of (114)'s blocks; see the docs).

Gains: ``Kcal_j = Y_j X_c^-1`` ((48)-(49) without ``C^-1``: C = I4 here), ``E_k = S_k (C
X_3)^-1`` (Algorithm 1), ``N_k = T1 A_k + E_k C`` (51), ``L_k = N_k T2 - E_k`` (52), ``G_k =
T1 B_k`` (53), ``K_D = 0`` (replaces ``W_Dij`` and (50)), ``K_f = I``. The result is then
certified like any gains file; this module makes no stability claim of its own beyond the
numpy re-check of its LMI.
"""

from __future__ import annotations

import itertools
import time
from typing import Any

import cvxpy as cp
import numpy as np

from ftc import DesignError, FTCError
from ftc.control.gains import Gains
from ftc.model.params import Params
from ftc.model.ts import TSModel
from ftc.synthesis import lmi
from ftc.synthesis.assemble import assemble_gains, gain_sizes, observer_matrices
from ftc.synthesis.design import default_h_int, observer_split

#: The paper's scalars (section 4.2).
PAPER_SCALARS = {"sigma": 2.0, "mu": 1.0, "beta": 2.0, "psi": 1.0, "Gamma": 1.0}

#: Lemma 1 matrices Q_r = q I (the paper leaves them free; they only make the LMI harder).
Q_LEMMA1 = 1e-2

#: Bound on the summed Frobenius norms of Y_j, S_k, Phi_k (feasp's option R).
R_BOUND = 1e3

#: Bounds on the Lyapunov variables X_c and X_3 (the paper gives none).
X_BOUNDS = (1e-2, 1e4)


def design_theorem1(
    ts_model: TSModel,
    sigma: float = PAPER_SCALARS["sigma"],
    mu: float = PAPER_SCALARS["mu"],
    psi: float = PAPER_SCALARS["psi"],
    Gamma: float = PAPER_SCALARS["Gamma"],
    beta: float = PAPER_SCALARS["beta"],
    observer: str = "corrected",
    q: float = Q_LEMMA1,
    params: Params | dict[str, float] | None = None,
    name: str = "theorem1",
) -> Gains:
    """Solve Theorem 1 as reconstructed (module docstring) and recover the gains.

    Parameters
    ----------
    ts_model
        Design model; C must be I4 ((48)-(49) and Algorithm 1 invert C and C X_3).
    sigma, mu, psi, Gamma, beta
        The paper's scalars; ``beta`` is recorded but unused (the ``beta I - beta I``
        device of (116) is replaced by a full Lyapunov block on ``(e_t, x_I)``).
    observer
        ``"corrected"`` (``G_k fhat`` in z', default) or ``"printed"`` (``B_k fhat``).
    q
        Lemma 1 matrices ``Q_r = q I``.

    Raises
    ------
    FTCError
        C is not square, or a bad argument (bad input: exit 2).
    DesignError
        The LMI is infeasible or fails the numpy re-check (the message says so plainly).
    """
    t0 = time.perf_counter()
    A, B, C = ts_model.A, ts_model.B, ts_model.C
    h, n, p = B.shape
    m = C.shape[0]
    if m != n or np.linalg.matrix_rank(C) < n:
        raise FTCError(
            "Theorem 1 recovers the gains with C^-1 ((48)-(49)) and (C X_3)^-1 "
            "(Algorithm 1): it needs a square invertible C, use --outputs full"
        )
    if observer not in ("corrected", "printed"):
        raise FTCError(f"observer={observer!r}: expected 'corrected' or 'printed'")
    for label, val in (("sigma", sigma), ("mu", mu), ("psi", psi), ("Gamma", Gamma)):
        if not (np.isfinite(val) and val > 0):
            raise FTCError(f"{label}={val!r} must be a positive number")
    T1, T2 = observer_split(C)
    H = default_h_int(C)
    nI = H.shape[0]
    nc = n + nI
    Acal = [np.block([[A[i], np.zeros((n, nI))], [H @ C, np.zeros((nI, nI))]]) for i in range(h)]
    Bcal = [np.vstack([B[i], np.zeros((nI, p))]) for i in range(h)]
    Fm = np.stack([T1 @ B[k] for k in range(h)]) if observer == "corrected" else B
    eps = lmi.margin(*Acal, *Bcal, *(T1 @ a for a in A))

    Xc = cp.Variable((nc, nc), symmetric=True)
    X3 = cp.Variable((n, n), symmetric=True)
    Y = [cp.Variable((p, nc)) for _ in range(h)]
    S = [cp.Variable((n, n)) for _ in range(h)]
    Phi = [cp.Variable((p, m)) for _ in range(h)]
    lo, hi = X_BOUNDS
    cons = [
        Xc >> lo * np.eye(nc),
        Xc << hi * np.eye(nc),
        X3 >> lo * np.eye(n),
        X3 << hi * np.eye(n),
    ]
    Z0 = np.zeros
    Et = np.hstack([np.eye(n), Z0((n, nI))])
    bigs = []
    t_margin = cp.Variable()
    for i, j, k in itertools.product(range(h), repeat=3):
        Mc = Acal[i] @ Xc - Bcal[i] @ Y[j]
        Ms = T1 @ A[k] @ X3 + S[k]
        Xi = X3 + (T1 @ A[i] @ X3 + S[i]) / sigma
        PCF = Phi[k] @ C @ Fm[i]
        Lam = cp.bmat(
            [
                [Mc + Mc.T, Z0((nc, n)), -Bcal[i]],
                [Z0((n, nc)), Ms + Ms.T, Fm[k]],
                [-Bcal[i].T, Fm[k].T, -(PCF + PCF.T) / sigma + (3 * q / mu) * np.eye(p)],
            ]
        )
        Yl = cp.vstack([Z0((nc, n)), -Xi.T, Z0((p, n))])  # Lemma 2: Y, (Ntot x n)
        Zl = cp.hstack([Z0((n, nc)), Z0((n, n)), C.T @ Phi[k].T])  # Lemma 2: Z, (n x Ntot)
        Pq = cp.bmat(
            [
                [Xc @ Et.T, Z0((nc, n))],
                [Z0((n, n)), X3],
                [Z0((p, n)), Z0((p, n))],
            ]
        )
        big = lmi.bmat_sym(
            [
                [Lam, Yl, psi * Zl.T, Pq],
                [None, -psi * np.eye(n), Z0((n, n)), Z0((n, 2 * n))],
                [None, None, -psi * np.eye(n), Z0((n, 2 * n))],
                [None, None, None, -(mu / (2 * q)) * np.eye(2 * n)],
            ]
        )
        bigs.append(big)
        cons.append(big << -t_margin * np.eye(big.shape[0]))
    # MATLAB's feasp, which the paper used, maximises the margin t of L(x) < t I with the
    # decision variables bounded in norm (its option R); the same here, t capped at 1.
    size = sum(cp.norm(v, "fro") for v in (*Y, *S, *Phi))
    prob = cp.Problem(cp.Maximize(t_margin), [*cons, t_margin <= 1.0, size <= R_BOUND])
    what = (
        f"Theorem 1 LMI (38) as reconstructed (sigma={sigma:g}, mu={mu:g}, psi={psi:g}, "
        f"{h**3} vertex triples)"
    )
    info = lmi.solve(prob, what, "Theorem 1 is infeasible as reconstructed; use --method lmi")
    if t_margin.value is None:
        raise DesignError(f"{what}: the solver returned no margin; use --method lmi")
    if t_margin.value < eps:
        raise DesignError(
            f"{what} is infeasible: best margin {t_margin.value:.2e} < {eps:.1e}; use --method lmi"
        )

    Xcs, X3s = lmi.solved(Xc), lmi.solved(X3)
    Xcv = (Xcs + Xcs.T) / 2
    X3v = (X3s + X3s.T) / 2
    # numpy re-check of the LMI at the solution, every vertex triple
    worst = max(lmi.max_eig_sym(lmi.solved(b)) for b in bigs)
    if worst > -0.5 * eps or lmi.min_eig_sym(Xcv) <= 0 or lmi.min_eig_sym(X3v) <= 0:
        raise DesignError(f"{what} was reported solved but fails the numpy re-check")
    Kcal = [Yj.value @ np.linalg.inv(Xcv) for Yj in Y]
    Cinv = np.linalg.inv(C)
    KP = np.stack([Kc[:, :n] @ Cinv for Kc in Kcal])
    KI = np.stack([Kc[:, n:] for Kc in Kcal])
    E = np.stack([Sk.value @ np.linalg.inv(C @ X3v) for Sk in S])
    obs = observer_matrices(ts_model, T1, T2, E)
    Phiv = np.stack([lmi.solved(ph) for ph in Phi])
    wall = time.perf_counter() - t0
    if isinstance(params, Params):
        params = params.to_dict()
    settings: dict[str, Any] = {
        "outputs": "full",
        "model": "table1",
        "method": "paper",
        "sigma": sigma,
        "mu": mu,
        "beta": beta,
        "psi": psi,
        "Gamma": Gamma,
        "q_lemma1": q,
        "x_bounds": list(X_BOUNDS),
        "r_bound": R_BOUND,
        "observer": observer,
        "derivative": "model",
        "H_int": H.tolist(),
        "Kf": "identity (matched fault)",
        "KD": "zero (replaces W_Dij)",
    }
    if params is not None:
        settings["params"] = dict(params)
    gabs = gain_sizes(KP=KP, KI=KI, L=obs.L, N=obs.N, Phi=Phiv)
    provenance = {
        "method": "paper (Theorem 1 reconstructed)",
        "status": info.status,
        "solve_time_s": {"theorem1": info.to_json(), "total_wall_s": round(wall, 6)},
        "lmi_max_eig": worst,
        "lmi_margin": float(t_margin.value),
        "max_abs_gain": gabs,
    }
    return assemble_gains(
        ts_model,
        T1,
        T2,
        obs,
        Phi=Phiv,
        Gamma=np.array([[Gamma]]) if p == 1 else Gamma * np.eye(p),
        sigma=sigma,
        KP=KP,
        KI=KI,
        KD=np.zeros((h, p, m)),
        H_int=H,
        name=name,
        settings=settings,
        provenance=provenance,
    )
