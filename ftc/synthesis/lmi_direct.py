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


def _he_svec(E: np.ndarray, A: np.ndarray) -> np.ndarray:
    """``(V, m, nb, nb)`` blocks of ``He(E_k A_v)`` padded to ``nb`` (top-left), per vertex
    and basis element."""
    EA = np.einsum("kij,vjl->vkil", E, A)
    return EA + np.swapaxes(EA, 2, 3)


def _bounds_rows(N: int, nx: int, lower: float, kappa: float) -> tuple[list, list]:
    """Rows of ``lower I <= P <= kappa I`` for ``x = (svec P, ...)`` of length ``nx``."""
    m = N * (N + 1) // 2
    Ep = np.zeros((m, nx))
    Ep[:, :m] = np.eye(m)
    # lower I <= P: s = P - lower I;  P <= kappa I: s = kappa I - P
    return [-Ep, Ep], [-svec(lower * np.eye(N)), svec(kappa * np.eye(N))]


def _solve(
    rows: list[np.ndarray], b: list[np.ndarray], sizes: list[int], q: np.ndarray
) -> tuple[np.ndarray, str]:
    """Clarabel on ``min q^T x``, ``A x + s = b``, ``s`` in PSD cones of ``sizes``."""
    nx = q.size
    cones = [clarabel.PSDTriangleConeT(n) for n in sizes]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    solver = clarabel.DefaultSolver(
        sp.csc_matrix((nx, nx)), q, sp.csc_matrix(np.vstack(rows)), np.concatenate(b), cones,
        settings,
    )  # fmt: skip
    sol = solver.solve()
    return np.asarray(sol.x), str(sol.status)


def _usable(x: np.ndarray, status: str, nx: int) -> bool:
    return status in ACCEPTED and x.size == nx and bool(np.all(np.isfinite(x)))


def bounded_real(
    A: np.ndarray, B: np.ndarray, Cz: np.ndarray, kappa: float, eps: float
) -> tuple[np.ndarray, float] | None:
    """Minimise ``g`` over ``eps I <= P <= kappa I`` subject to, at every vertex ``v``,
    ``[[He(P A_v) + C_z^T C_z + eps I, P B_v], [B_v^T P, -g I]] <= 0``.

    Returns ``(P, g)`` (``g = gamma^2``) when Clarabel returns a finite iterate with one
    of the :data:`ACCEPTED` statuses, else None. The caller re-checks the solution.
    """
    N, nw = A.shape[1], B.shape[2]
    const = np.zeros((A.shape[0], N + nw, N + nw))
    const[:, :N, :N] = Cz.T @ Cz + eps * np.eye(N)
    return _min_gamma(A, B, const, kappa, eps)


def _min_gamma(
    A: np.ndarray, B: np.ndarray, const: np.ndarray, kappa: float, eps: float
) -> tuple[np.ndarray, float] | None:
    """Minimise ``g`` over ``x = (svec P, g)``, ``eps I <= P <= kappa I``, subject to
    ``const_v + [[He(P A_v), P B_v, 0], [B_v^T P, -g I, 0], [0, 0, -g I]] <= 0`` at every
    vertex (``const`` of shape ``(V, nb, nb)``, the ``-g I`` block filling all rows past
    ``N``); the bounded-real forms of :func:`bounded_real` and
    :func:`bounded_real_linear`."""
    V, N, nw, nb = A.shape[0], A.shape[1], B.shape[2], const.shape[1]
    E = sym_basis(N)  # (m, N, N)
    m = E.shape[0]
    # linear part of each vertex block in x = (svec P, g): (V, m + 1, nb, nb)
    lin = np.zeros((V, m + 1, nb, nb))
    lin[:, :m, :N, :N] = _he_svec(E, A)
    EB = np.einsum("kij,vjl->vkil", E, B)
    lin[:, :m, :N, N : N + nw] = EB
    lin[:, :m, N : N + nw, :N] = np.swapaxes(EB, 2, 3)
    lin[:, m, N:, N:] = -np.eye(nb - N)
    # M(x) = const + sum x_k lin_k <= 0  <=>  s = -M(x) in PSD: b = -svec(const), A = svec(lin)
    rows, b = _bounds_rows(N, m + 1, eps, kappa)
    rows.append(svec(lin).transpose(0, 2, 1).reshape(-1, m + 1))
    b.append(-svec(const).reshape(-1))
    q = np.zeros(m + 1)
    q[m] = 1.0
    x, status = _solve(rows, b, [N, N] + [nb] * V, q)
    if not _usable(x, status, m + 1):
        return None
    P = np.einsum("k,kij->ij", x[:m], E)
    return (P + P.T) / 2, float(x[m])


class LyapunovDecay:
    """Feasibility of ``A_v^T P + P A_v + 2 alpha P <= -eps I``, ``I <= P <= kappa I`` on
    subsets of the vertices ``A`` (the decay LMI of
    :func:`ftc.synthesis.robust.robust_decay`), the per-vertex rows assembled once."""

    def __init__(self, A: np.ndarray, kappa: float, eps: float) -> None:
        self.N = A.shape[1]
        self.E = sym_basis(self.N)
        m = self.E.shape[0]
        self.he = svec(_he_svec(self.E, A)).transpose(0, 2, 1)  # (V, svec rows, m)
        self.two_e = 2 * svec(self.E).T  # svec rows of 2 E_k, (svec rows, m)
        self.kappa, self.eps, self.m = kappa, eps, m

    def solve(self, active: np.ndarray, alpha: float) -> np.ndarray | None:
        """``P`` (None: no usable iterate) for the vertices ``active`` at rate ``alpha``."""
        N, m = self.N, self.m
        rows, b = _bounds_rows(N, m, 1.0, self.kappa)
        # s = -eps I - M(x) in PSD, M(x) = sum x_k (He(E_k A_v) + 2 alpha E_k)
        rows.append((self.he[active] + alpha * self.two_e).reshape(-1, m))
        b.append(np.tile(-svec(self.eps * np.eye(N)), active.size))
        x, status = _solve(rows, b, [N, N] + [N] * active.size, np.zeros(m))
        if not _usable(x, status, m):
            return None
        P = np.einsum("k,kij->ij", x, self.E)
        return (P + P.T) / 2


def state_feedback_box(
    Acal: np.ndarray, Bcal: np.ndarray, h: int, decay: float, kappa: float, eps: float,
    reg: float,
) -> tuple[np.ndarray, list[np.ndarray], float] | None:  # fmt: skip
    """The robust design's tracking LMI (:func:`ftc.synthesis.robust_design.design_tracking_box`)
    for Clarabel: ``x = (svec X, vec Y_1, ..., vec Y_h, rho)``;
    ``He(Acal_v X - Bcal_v Y_j) + 2 decay X <= -eps I`` for every plant ``v`` and rule ``j``,
    ``I <= X <= kappa I``, ``[[rho I, Y_j], [Y_j^T, X]] >= 0``; minimise
    ``rho + reg tr(X) / n``. Returns ``(X, [Y_j], rho)`` or None; the caller re-checks."""
    V, n, p = Bcal.shape
    E = sym_basis(n)
    mX = E.shape[0]
    ny = p * n
    nx = mX + h * ny + 1
    # Y basis: F_rc = e_r e_c^T (row-major over (r, c)), shape (ny, p, n)
    F = np.zeros((ny, p, n))
    F[np.arange(ny), np.repeat(np.arange(p), n), np.tile(np.arange(n), p)] = 1.0
    rows, b = _bounds_rows(n, nx, 1.0, kappa)
    # decay blocks: M(x) + eps I <= 0, s = -eps I - M(x)
    # He(Acal X) = Acal X + X Acal^T: _he_svec of Acal^T, (V, mX, n, n)
    lin_x = _he_svec(E, np.swapaxes(Acal, 1, 2)) + 2 * decay * E[None]
    BF = np.einsum("vij,kjl->vkil", Bcal, F)  # (V, ny, n, n)
    lin_y = -(BF + np.swapaxes(BF, 2, 3))
    sx = svec(lin_x).transpose(0, 2, 1)  # (V, svec rows, mX)
    sy = svec(lin_y).transpose(0, 2, 1)  # (V, svec rows, ny)
    r0 = svec(-eps * np.eye(n))
    for j in range(h):
        blk = np.zeros((V, sx.shape[1], nx))
        blk[:, :, :mX] = sx
        blk[:, :, mX + j * ny : mX + (j + 1) * ny] = sy
        rows.append(blk.reshape(-1, nx))
        b.append(np.tile(r0, V))
    # Schur blocks: M(x) >= 0, s = M(x): A = -svec(lin), b = 0
    nb = p + n
    lin = np.zeros((nx, nb, nb))
    lin[:mX, p:, p:] = E
    lin[-1, :p, :p] = np.eye(p)
    for j in range(h):
        lj = lin.copy()
        lj[mX + j * ny : mX + (j + 1) * ny, :p, p:] = F
        lj[mX + j * ny : mX + (j + 1) * ny, p:, :p] = np.swapaxes(F, 1, 2)
        rows.append(-svec(lj).T)
        b.append(np.zeros(nb * (nb + 1) // 2))
    q = np.zeros(nx)
    q[-1] = 1.0
    diag = np.flatnonzero(_triu(n)[0] == _triu(n)[1])
    q[diag] = reg / n
    x, status = _solve(rows, b, [n, n] + [n] * (V * h) + [nb] * h, q)
    if status not in ("Solved", "AlmostSolved") or x.size != nx or not np.all(np.isfinite(x)):
        return None
    X = np.einsum("k,kij->ij", x[:mX], E)
    Y = [x[mX + j * ny : mX + (j + 1) * ny].reshape(p, n) for j in range(h)]
    return (X + X.T) / 2, Y, float(x[-1])


def bounded_real_linear(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, kappa: float, eps: float
) -> tuple[np.ndarray, float] | None:
    """Minimise ``gamma`` over ``eps I <= P <= kappa I`` subject to, at every vertex ``v``,
    ``[[He(P A_v), P B_v, C_v^T], [B_v^T P, -gamma I, D_v^T], [C_v, D_v, -gamma I]]
    <= -eps I`` (the bounded real lemma in its linear form, with a vertex-dependent output
    ``z = C_v zeta + D_v w``). Returns ``(P, gamma)`` or None; the caller re-checks."""
    V, N = A.shape[0], A.shape[1]
    nw, nz = B.shape[2], C.shape[1]
    nb = N + nw + nz
    const = np.zeros((V, nb, nb))
    const[:, N + nw :, :N] = C
    const[:, :N, N + nw :] = np.swapaxes(C, 1, 2)
    const[:, N + nw :, N : N + nw] = D
    const[:, N : N + nw, N + nw :] = np.swapaxes(D, 1, 2)
    return _min_gamma(A, B, const + eps * np.eye(nb), kappa, eps)


class SteinDecay:
    """Feasibility of the discrete-time decay LMI ``A_v^T P A_v <= rho^2 P`` (strictly,
    with margin ``eps Ts``), ``I <= P <= kappa I``, for the one-period maps ``A_v`` of a
    control period ``Ts`` (:mod:`ftc.synthesis.sampled_certificate`).

    Written divided by ``Ts`` in ``D_v = (A_v - I) / Ts``:
    ``D_v^T P + P D_v + Ts D_v^T P D_v + c P <= -eps I`` with ``c = (1 - rho^2) / Ts``, the
    same LMI without the cancellation of ``A^T P A - P`` at small periods; as ``Ts -> 0``
    with ``rho = exp(-alpha Ts)`` it is the continuous decay LMI of
    :class:`LyapunovDecay` (``c -> 2 alpha``). Rows assembled once for all maps."""

    def __init__(self, D: np.ndarray, Ts: float, kappa: float, eps: float) -> None:
        self.N = D.shape[1]
        self.E = sym_basis(self.N)
        m = self.E.shape[0]
        quad = Ts * np.einsum("vji,kjl,vlm->vkim", D, self.E, D)  # Ts D^T E_k D
        self.lin = svec(_he_svec(self.E, D) + quad).transpose(0, 2, 1)  # (V, svec rows, m)
        self.e = svec(self.E).T  # svec rows of E_k, (svec rows, m)
        self.kappa, self.eps, self.m = kappa, eps, m

    def solve(self, c: float) -> np.ndarray | None:
        """``P`` (None: no usable iterate) at ``c = (1 - rho^2) / Ts``."""
        N, m = self.N, self.m
        rows, b = _bounds_rows(N, m, 1.0, self.kappa)
        V = self.lin.shape[0]
        rows.append((self.lin + c * self.e).reshape(-1, m))
        b.append(np.tile(-svec(self.eps * np.eye(N)), V))
        x, status = _solve(rows, b, [N, N] + [N] * V, np.zeros(m))
        if not _usable(x, status, m):
            return None
        P = np.einsum("k,kij->ij", x, self.E)
        return (P + P.T) / 2
