"""Decoupled observer design for measured states (C invertible): N_i = -sigma I.

The estimation error of observer (7) with the corrected fault input (docs/closed_loop.md) is

    e_s' = N_k e_s + G_k e_f + T1 R d,
    e_f' = f' - Gamma Phi_k C [(N_k + sigma I) e_s + G_k e_f + T1 R d].

Choosing ``N_k = -sigma I`` removes the coupling from the state-estimation error into the
fault-estimation error exactly, ``(N_k + sigma I) = 0``: the fault estimate then sees the
disturbance only through the fast scalar loop ``e_f' = -Gamma Phi C G e_f - Gamma Phi C T1
R d + f'``, and the slow state-estimation modes never leak into it. This is the structure
of the paper's printed observer (N_i = -1.996 I with sigma = 2, Phi along omega_m), made
explicit and exact.

With ``C`` invertible, (30) gives ``E_k = (N_k - T1 A_k) C^-1``, then ``L_k = N_k T2 - E_k``
(28) and ``G_k = T1 B_k`` (31). ``Phi_k`` is the least-norm gain with
``Gamma Phi_k C G_k = r_f I``: ``Phi_k = r_f Gamma^-1 (C G_k)^+``. The error-system
eigenvalues are ``-sigma`` (n times) and ``-r_f`` (p times), at every vertex combination.

Measured on the paper's scenario (linear error model, 60 s): RMS(f - fhat)/max|f| = 0.018
for r_f = 100 1/s against 0.047 for the best decay-rate LMI observer; r_f from 50 to
400 1/s all give 0.018-0.020. The default r_f = 100 1/s keeps ``r_f dt = 0.1`` at 1 ms,
well inside what a sampled implementation tolerates.
"""

from __future__ import annotations

import numpy as np

from ftc import FTCError
from ftc.ts import TSModel

#: Default rate of the fault-estimation loop [1/s].
FAULT_RATE = 100.0


def decoupled_observer(
    ts: TSModel,
    T1: np.ndarray,
    T2: np.ndarray,
    sigma: float,
    Gamma: np.ndarray,
    fault_rate: float = FAULT_RATE,
) -> dict[str, np.ndarray]:
    """Observer gains N, E, L, G, Phi (stacked per vertex) of the decoupled design.

    Raises
    ------
    FTCError
        If C is not square and invertible (omega_l not measured: use the LMI observer).
    """
    A, B, C = ts.A, ts.B, ts.C
    h, n, p = B.shape
    if C.shape != (n, n) or np.linalg.matrix_rank(C) < n:
        raise FTCError(
            "the decoupled observer needs every state measured (C invertible); "
            "use --observer-design lmi for outputs=partial"
        )
    if not (np.isfinite(fault_rate) and fault_rate > 0):
        raise FTCError(f"fault_rate={fault_rate!r} must be a positive number")
    Cinv = np.linalg.inv(C)
    N = np.stack([-sigma * np.eye(n)] * h)
    E = np.stack([(N[k] - T1 @ A[k]) @ Cinv for k in range(h)])
    L = np.stack([N[k] @ T2 - E[k] for k in range(h)])
    G = np.stack([T1 @ B[k] for k in range(h)])
    Ginv = np.linalg.inv(np.atleast_2d(Gamma))
    Phi = np.stack([fault_rate * Ginv @ np.linalg.pinv(C @ G[k]) for k in range(h)])
    return {"N": N, "E": E, "L": L, "G": G, "Phi": Phi}
