"""The frozen closed loop written from the paper's equations, for the robust tests.

Independent of ``ftc.synthesis.robust``: the plant (123) through its T-S vertices at the
sample (:func:`ftc.model.ts.build_ts_model`), the reference model (5), the observer (7) and
the PID-FTTC law (8) with the model-based derivative, as the engine runs.
"""

from __future__ import annotations

import numpy as np

from ftc.model.params import Params
from ftc.model.ts import build_ts_model


def frozen_loop(g, plant: Params, mu1: float) -> np.ndarray:
    """Autonomous frozen loop (u = d = f = 0) in the physical states ``(x, z, fhat, x_I)``.

    The reference state ``x_r`` is left out: its rows are ``x_r' = A_m x_r`` (5) alone,
    so the loop is block triangular and its other eigenvalues are those of this matrix.
    Plant: the T-S model of ``plant`` at memberships ``(mu1, 1 - mu1)`` (exact for (123));
    observer (7) corrected, law (8) with ``(e_yr')_est = C (x_r' - A_m xhat - B_m (u_f +
    fhat))``, everything built on the design model (Table 1).
    """
    mu = np.array([mu1, 1 - mu1])
    tp, tm = build_ts_model(plant, g.outputs), build_ts_model(Params(), g.outputs)

    def bl(M):
        return np.einsum("i,i...->...", mu, M)

    Ap, Bp, Am, Bm = bl(tp.A), bl(tp.B), bl(tm.A), bl(tm.B)
    C, T2, H = g.C, g.T2, g.H_int
    KP, KI, KD, Kf = bl(g.KP), bl(g.KI), bl(g.KD), bl(g.Kf)
    N, L, G, Phi = bl(g.N), bl(g.L), bl(g.G), bl(g.Phi)
    n, p, nI = 4, 1, H.shape[0]
    S = np.eye(2 * n + p + nI)
    x, z, fhat, xI = S[:n], S[n : 2 * n], S[2 * n : 2 * n + p], S[2 * n + p :]
    y = C @ x
    xhat = z + T2 @ y
    eyr = -y  # C x_r - y with x_r = 0
    rhs = KP @ eyr + KI @ xI - Kf @ fhat + KD @ C @ (Am @ (-xhat) - Bm @ fhat)
    uf = np.linalg.solve(np.eye(p) + KD @ C @ Bm, rhs)
    dx = Ap @ x + Bp @ uf
    dz = N @ z + G @ uf + L @ y + G @ fhat
    ey = y - C @ xhat
    dey = C @ dx - C @ (dz + T2 @ C @ dx)
    dfhat = g.Gamma @ Phi @ (dey + g.sigma * ey)
    return np.vstack([dx, dz, dfhat, H @ eyr])
