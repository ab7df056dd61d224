"""Bounded-real LMIs built for Clarabel directly (no cvxpy canonicalisation).

The robust certificate's L2 LMIs (:func:`ftc.synthesis.robust.l2_gain`) have one small
decision vector, ``x = (svec P, g)``, and one PSD block per vertex, the same affine map of
``x`` at every vertex. cvxpy rebuilds and canonicalises that expression tree for every
active set (about half of the certificate's time on the +-20 % box); here the constraint
matrix is assembled in numpy, batched over the vertices, and passed to Clarabel in its
own form ``A x + s = b``, ``s`` in a product of PSD cones (upper triangle, column-major,
off-diagonal entries scaled by ``sqrt 2``, Clarabel's ``PSDTriangleConeT``). The solution
is re-checked in numpy by the caller at every vertex, as every LMI of the project.
"""

from __future__ import annotations

import clarabel
import numpy as np
import scipy.sparse as sp

#: Clarabel statuses whose iterate is handed to the caller's numpy re-check. Besides
#: solved and almost solved, a numerical error or a stall: on the bounded-real LMIs of
#: the +-20 % box Clarabel stops with NumericalError on some vertex subsets one digit from
#: the optimum (P's eigenvalues span six decades); the re-check at every vertex, not the
#: status, decides whether the bound holds.
ACCEPTED = ("Solved", "AlmostSolved", "NumericalError", "InsufficientProgress", "MaxIterations")


def _triu(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows, columns and scale of Clarabel's svec of an ``n x n`` symmetric matrix."""
    rows, cols = [], []
    for j in range(n):
        for i in range(j + 1):
            rows.append(i)
            cols.append(j)
    r, c = np.array(rows), np.array(cols)
    return r, c, np.where(r == c, 1.0, np.sqrt(2.0))


def svec(M: np.ndarray) -> np.ndarray:
    """Clarabel's vectorisation of (a stack of) symmetric matrices, last two axes."""
    r, c, s = _triu(M.shape[-1])
    return M[..., r, c] * s


def sym_basis(n: int) -> np.ndarray:
    """``(n (n+1) / 2, n, n)``: the basis ``E_ij`` of symmetric matrices in svec order with
    ``svec(sum_k x_k E_k) = x`` (off-diagonal basis elements scaled by ``1 / sqrt 2``)."""
    r, c, s = _triu(n)
    E = np.zeros((r.size, n, n))
    k = np.arange(r.size)
    E[k, r, c] = 1.0 / s
    E[k, c, r] = 1.0 / s
    return E


def bounded_real(
    A: np.ndarray, B: np.ndarray, Cz: np.ndarray, kappa: float, eps: float
) -> tuple[np.ndarray, float] | None:
    """Minimise ``g`` over ``eps I <= P <= kappa I`` subject to, at every vertex ``v``,
    ``[[He(P A_v) + C_z^T C_z + eps I, P B_v], [B_v^T P, -g I]] <= 0``.

    Returns ``(P, g)`` (``g = gamma^2``) when Clarabel returns a finite iterate with one
    of the :data:`ACCEPTED` statuses, else None. The caller re-checks the solution.
    """
    V, N = A.shape[0], A.shape[1]
    nw = B.shape[2]
    E = sym_basis(N)  # (m, N, N)
    m = E.shape[0]
    nb = N + nw
    # linear part of each vertex block in x = (svec P, g): (V, m + 1, nb, nb)
    lin = np.zeros((V, m + 1, nb, nb))
    EA = np.einsum("kij,vjl->vkil", E, A)  # E A_v
    lin[:, :m, :N, :N] = EA + np.swapaxes(EA, 2, 3)
    EB = np.einsum("kij,vjl->vkil", E, B)
    lin[:, :m, :N, N:] = EB
    lin[:, :m, N:, :N] = np.swapaxes(EB, 2, 3)
    lin[:, m, N:, N:] = -np.eye(nw)
    const = np.zeros((nb, nb))
    const[:N, :N] = Cz.T @ Cz + eps * np.eye(N)
    # M(x) = const + sum x_k lin_k <= 0  <=>  s = -M(x) in PSD: b = -svec(const), A = svec(lin)
    blocks = [svec(lin).transpose(0, 2, 1).reshape(-1, m + 1)]
    b = [np.tile(-svec(const), V)]
    # eps I <= P: s = P - eps I;  P <= kappa I: s = kappa I - P
    Ep = np.zeros((m, m + 1))
    Ep[:, :m] = np.eye(m)
    blocks += [-Ep, Ep]
    b += [-svec(eps * np.eye(N)), svec(kappa * np.eye(N))]
    Amat = sp.csc_matrix(np.vstack(blocks))
    bvec = np.concatenate(b)
    q = np.zeros(m + 1)
    q[m] = 1.0
    cones = [clarabel.PSDTriangleConeT(nb)] * V + [clarabel.PSDTriangleConeT(N)] * 2
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    solver = clarabel.DefaultSolver(sp.csc_matrix((m + 1, m + 1)), q, Amat, bvec, cones, settings)
    sol = solver.solve()
    x = np.asarray(sol.x)
    if str(sol.status) not in ACCEPTED or x.size != m + 1 or not np.all(np.isfinite(x)):
        return None
    P = np.einsum("k,kij->ij", x[:m], E)
    return (P + P.T) / 2, float(x[m])
