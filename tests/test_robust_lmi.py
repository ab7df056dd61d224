"""The bounded-real LMI assembled for Clarabel directly, against the same LMI written in
cvxpy, and its bound and the fixed-P (GEVP) bound against the H-infinity norm of every
vertex (a frequency sweep of ``C_z (j w I - A_v)^-1 B_v``, no LMI involved)."""

from __future__ import annotations

import cvxpy as cp
import numpy as np

from ftc.synthesis.lmi_direct import bounded_real, svec, sym_basis
from ftc.synthesis.robust import l2_gain_fixed_p


def _vertices(seed: int, V: int = 4, n: int = 4, nw: int = 2):
    rng = np.random.default_rng(seed)
    A0 = rng.normal(size=(n, n))
    A0 -= (np.linalg.eigvals(A0).real.max() + 1.0) * np.eye(n)
    A = A0 + 0.2 * rng.normal(size=(V, n, n))  # near one another: a common P exists
    B = rng.normal(size=(V, n, nw))
    Cz = rng.normal(size=(1, n))
    return A, B, Cz


def _hinf(A: np.ndarray, B: np.ndarray, Cz: np.ndarray) -> float:
    w = np.concatenate([[0.0], np.logspace(-3, 3, 2000)])
    n = A.shape[0]
    G = Cz @ np.linalg.solve(1j * w[:, None, None] * np.eye(n) - A, B)
    return float(np.linalg.svd(G, compute_uv=False).max())


def test_svec_basis_roundtrip():
    rng = np.random.default_rng(0)
    M = rng.normal(size=(5, 5))
    M = M + M.T
    x = svec(M)
    np.testing.assert_allclose(np.einsum("k,kij->ij", x, sym_basis(5)), M, atol=1e-12)
    # Clarabel's svec is an isometry: <svec X, svec Y> = tr(X Y)
    Y = rng.normal(size=(5, 5))
    Y = Y + Y.T
    assert abs(svec(M) @ svec(Y) - np.trace(M @ Y)) < 1e-10


def test_direct_bounded_real_matches_cvxpy_and_bounds_hinf():
    A, B, Cz = _vertices(3)
    n, nw = A.shape[1], B.shape[2]
    eps, kappa = 1e-6, 1e6
    P_d, g_d = bounded_real(A, B, Cz, kappa, eps)
    # the same LMI written in cvxpy
    P = cp.Variable((n, n), symmetric=True)
    g = cp.Variable(nonneg=True)
    cons = [P >> eps * np.eye(n), P << kappa * np.eye(n)]
    for a, b in zip(A, B, strict=True):
        top = a.T @ P + P @ a + Cz.T @ Cz + eps * np.eye(n)
        M = cp.bmat([[top, P @ b], [b.T @ P, -g * np.eye(nw)]])
        cons.append((M + M.T) / 2 << 0)
    cp.Problem(cp.Minimize(g), cons).solve(solver=cp.CLARABEL)
    assert abs(g_d - g.value) <= 1e-5 * max(1.0, g.value)
    # numpy re-check of the direct solution, slightly inflated, at every vertex
    gam2 = g_d * (1 + 1e-4)
    for a, b in zip(A, B, strict=True):
        M = np.block([[a.T @ P_d + P_d @ a + Cz.T @ Cz, P_d @ b], [b.T @ P_d, -gam2 * np.eye(nw)]])
        assert np.linalg.eigvalsh(M).max() < 0
        # the common-P bound is at least every vertex's own H-infinity norm
        assert _hinf(a, b, Cz) <= np.sqrt(gam2)


def test_fixed_p_bound_bounds_hinf_and_matches_sdp_at_its_p():
    """The fixed-P (GEVP) bound: at the SDP's own P it gives the SDP's bound (no larger);
    with a P from one vertex's Lyapunov equation it is larger, and never below any
    vertex's H-infinity norm."""
    from scipy.linalg import solve_continuous_lyapunov

    A, B, Cz = _vertices(5)
    P_d, g_d = bounded_real(A, B, Cz, 1e6, 1e-6)
    at_sdp = l2_gain_fixed_p(A, B, Cz, P_d)
    assert at_sdp is not None and at_sdp <= np.sqrt(g_d) * (1 + 1e-6)
    assert at_sdp >= 0.99 * np.sqrt(g_d)
    P0 = solve_continuous_lyapunov(A[0].T, -np.eye(A.shape[1]))
    other = l2_gain_fixed_p(A, B, Cz, P0)
    assert other is not None and other >= at_sdp * (1 - 1e-6)
    for a, b in zip(A, B, strict=True):
        assert _hinf(a, b, Cz) <= at_sdp
    # an input that enters nowhere has gain 0
    assert l2_gain_fixed_p(A, 0 * B, Cz, P0) == 0.0
