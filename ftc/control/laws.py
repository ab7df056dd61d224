"""Batched laws of the closed loop: reference model (5), observer (7), PID-FTTC law (8).

The limit-aware parts (saturated command, back-calculation, stuck detector) are in
:mod:`ftc.control.antiwindup`.

Everything works on a leading batch axis ``B`` (one row per scenario). All vertex matrices
of a scenario are packed into one flat vector per vertex, so that blending them with the
memberships is a single einsum per step, with no Python loop over vertices or scenarios.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftc import FTCError, InternalError
from ftc.control.gains import Gains, anti_windup_gain
from ftc.model.ts import TSModel


def matvec(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Batched matrix-vector product (B, r, c) @ (B, c) -> (B, r)."""
    return (M @ v[..., None])[..., 0]


#: How the controller's software states advance over a control period: one explicit RK4
#: step (:func:`rk4_affine`, the default) or the matrix exponential (:func:`expm_affine`);
#: ``[controller] discretisation`` and the sampled-data certificate's ``software``.
DISCRETISATIONS = ("rk4", "exact")


def rk4_affine(M: np.ndarray, c: np.ndarray, x: np.ndarray, dt: float) -> np.ndarray:
    """One RK4 step of x' = M x + c with M (B, n, n) and c (B, n) held over the step."""
    k1 = matvec(M, x) + c
    k2 = matvec(M, x + 0.5 * dt * k1) + c
    k3 = matvec(M, x + 0.5 * dt * k2) + c
    k4 = matvec(M, x + dt * k3) + c
    return x + (dt / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)


def solve_p(M: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve M v = rhs for batched (B, p, p) and (B, p); scalar division when p = 1."""
    if M.shape[-1] == 1:
        return rhs / M[:, :, 0]
    return np.linalg.solve(M, rhs[..., None])[..., 0]


@dataclass
class Blended:
    """Membership-weighted matrices of one step, all (B, ...) views into one array.

    ``M`` = blockdiag(A, N) drives the stacked reference/observer state ``[x_r; z]``;
    ``Cin`` maps ``[u; u_f; y; fhat]`` to its input ``[B u; G u_f + L y + F fhat]``;
    ``K`` = ``[K_P, K_I, -K_f, K_D]`` acts on ``[e_yr; x_I; fhat; e_yr']``;
    ``GPhi`` = Gamma Phi drives the fault estimate; ``Bm`` is the design model's B.
    """

    M: np.ndarray
    Cin: np.ndarray
    K: np.ndarray
    GPhi: np.ndarray
    Bm: np.ndarray

    @property
    def A(self) -> np.ndarray:
        n = self.M.shape[1] // 2
        return self.M[:, :n, :n]


@dataclass
class LoopMatrices:
    """Design-model and gain matrices of a batch, packed per vertex.

    ``F`` (inside ``Cin``) is the observer's fault-input matrix: ``G = T1 B`` (corrected
    observer, default) or ``B`` (the paper's (7) as printed; see ``docs/deviations.md``).
    """

    C: np.ndarray  # (m, n), shared by the batch
    T2: np.ndarray  # (B, n, m)
    H: np.ndarray  # (B, nI, m)
    sigma: np.ndarray  # (B,)
    packed: np.ndarray  # (B, h, K)
    shapes: dict[str, tuple[int, ...]]
    #: The design model of the batch's first scenario: its premise and sector (shared by
    #: the batch) give the memberships (:meth:`ftc.model.ts.TSModel.memberships_from_xi`).
    model: TSModel
    KD_all: np.ndarray  # (B, h, p, m), for the Assumption 4 check
    B_all: np.ndarray  # (B, h, n, p)
    #: (B, nI, p) back-calculation gains E_aw (:func:`ftc.control.gains.anti_windup_gain`).
    E_aw: np.ndarray | None = None

    @classmethod
    def stack(cls, models: list[TSModel], gains: list[Gains], observers: list[str]) -> LoopMatrices:
        C = gains[0].C
        for g, m in zip(gains, models, strict=True):
            same = g.C.shape == C.shape and np.array_equal(g.C, C) and np.array_equal(m.C, C)
            if not same:
                raise InternalError("a batch must share one output matrix C")
            if (m.premise, m.lo, m.hi) != (models[0].premise, models[0].lo, models[0].hi):
                raise InternalError("a batch must share one premise and sector")
        packs, shapes = [], {}
        for g, mdl, obs in zip(gains, models, observers, strict=True):
            F = g.G if obs == "corrected" else mdl.B
            per_vertex = []
            for i in range(mdl.n_vertices):
                blocks = vertex_blocks(mdl.A[i], mdl.B[i], g, i, F[i])
                shapes = {k: v.shape for k, v in blocks.items()}
                per_vertex.append(np.concatenate([v.ravel() for v in blocks.values()]))
            packs.append(np.stack(per_vertex))
        return cls(
            C=C,
            T2=np.stack([g.T2 for g in gains]),
            H=np.stack([g.H_int for g in gains]),
            sigma=np.array([g.sigma for g in gains]),
            packed=np.stack(packs),
            shapes=shapes,
            model=models[0],
            KD_all=np.stack([g.KD for g in gains]),
            B_all=np.stack([m.B for m in models]),
            E_aw=np.stack([anti_windup_gain(g) for g in gains]),
        )

    def blend(self, mu: np.ndarray) -> Blended:
        """All blended matrices for memberships ``mu`` (B, h): one einsum."""
        flat = np.einsum("bi,bik->bk", mu, self.packed)
        B = flat.shape[0]
        return Blended(**{k: flat[:, a:b].reshape(B, *shp) for k, a, b, shp in self._slices})

    @property
    def _slices(self) -> list[tuple[str, int, int, tuple[int, ...]]]:
        if not hasattr(self, "_slice_cache"):
            out, start = [], 0
            for key, shape in self.shapes.items():
                size = int(np.prod(shape))
                out.append((key, start, start + size, shape))
                start += size
            self._slice_cache = out
        return self._slice_cache

    def check_assumption4(self) -> None:
        """Assumption 4: det(I + K_Dj C B_i) != 0 at every vertex pair, else the D term's
        algebraic loop has no solution (det(I + B K_D C) = det(I + K_D C B))."""
        D = np.einsum("bjpm,mn,binq->bijpq", self.KD_all, self.C, self.B_all)
        det = np.linalg.det(D + np.eye(D.shape[-1]))
        if np.any(np.abs(det) < 1e-9):
            b, i, j = np.argwhere(np.abs(det) < 1e-9)[0]
            raise FTCError(
                f"Assumption 4 fails for scenario {b} at vertices (i={i + 1}, j={j + 1}): "
                "I + K_D C B is singular, so the D term's algebraic loop has no solution"
            )


def vertex_blocks(
    A: np.ndarray, Bm: np.ndarray, g: Gains, i: int, F: np.ndarray
) -> dict[str, np.ndarray]:
    """The per-vertex blocks that :class:`Blended` exposes (see its docstring)."""
    n, p = Bm.shape
    m = g.C.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = A
    M[n:, n:] = g.N[i]
    Cin = np.zeros((2 * n, 1 + p + m + p))
    Cin[:n, :1] = Bm
    Cin[n:, 1 : 1 + p] = g.G[i]
    Cin[n:, 1 + p : 1 + p + m] = g.L[i]
    Cin[n:, 1 + p + m :] = F
    K = np.concatenate([g.KP[i], g.KI[i], -g.Kf[i], g.KD[i]], axis=1)
    return {"M": M, "Cin": Cin, "K": K, "GPhi": g.Gamma @ g.Phi[i], "Bm": Bm}


def expm_affine(M: np.ndarray, c: np.ndarray, x: np.ndarray, h: float) -> np.ndarray:
    """The exact step of x' = M x + c over ``h`` with M (B, n, n) and c (B, n) held.

    ``x(h) = e^{hM} x + int_0^h e^{sM} ds c``, both from one matrix exponential of the
    augmented matrix ``[[M, c], [0, 0]] h`` (Van Loan, :func:`expm_batched`), batched over
    the leading axis.
    """
    B, n = x.shape
    Z = np.zeros((B, n + 1, n + 1))
    Z[:, :n, :n] = M * h
    Z[:, :n, n] = c * h
    E = expm_batched(Z)
    return matvec(E[:, :n, :n], x) + E[:, :n, n]


def expm_batched(Z: np.ndarray, order: int = 16) -> np.ndarray:
    """Matrix exponentials of a batch (B, n, n): scaling and squaring of a Taylor series.

    Each matrix is scaled by ``2^-s`` to a 1-norm at most 1/2, its Taylor series summed to
    ``order`` (truncation below 1e-16 relative) and squared back ``s`` times; all in
    batched matmuls (``scipy.linalg.expm`` on a stack is about 100 times slower here).
    """
    norm = np.abs(Z).sum(axis=1).max(axis=1)  # 1-norm of each matrix
    # a non-finite or absurd matrix (a diverging run) gives a non-finite result, no warning
    norm = np.clip(np.nan_to_num(norm, nan=0.0, posinf=0.0), 1e-300, 2.0**60)
    s = np.maximum(0, np.ceil(np.log2(norm / 0.5))).astype(int)
    A = Z / (2.0 ** s)[:, None, None]
    eye = np.broadcast_to(np.eye(Z.shape[-1]), Z.shape)
    E = eye + A / order
    for k in range(order - 1, 0, -1):  # Horner: I + A/1 (I + A/2 (... (I + A/order)))
        E = eye + (A @ E) / k
    for _ in range(int(s.max(initial=0))):
        E = np.where((s > 0)[:, None, None], E @ E, E)
        s = s - 1
    return E


def software_matrix(
    M: np.ndarray, F: np.ndarray, GPhiC: np.ndarray, sigma: np.ndarray, out: np.ndarray
) -> np.ndarray:
    """The matrix of the controller's software state ``[x_r; z; q]`` (B, 2n + p, 2n + p).

    With ``fhat = q + Gamma Phi e_y`` and ``e_y = (I - C T2) y - C z``, (5) and (7) read
    ``x_r' = A x_r + ...``, ``z' = (N - F Gamma Phi C) z + F q + ...``,
    ``q' = -sigma Gamma Phi C z + ...`` (the inputs u, u_c, y enter the affine term).
    ``M`` = blockdiag(A, N) blended (B, 2n, 2n), ``F`` (B, n, p) the observer's fault
    input, ``GPhiC`` = Gamma Phi C (B, p, n), ``sigma`` (B,). Written into ``out``, whose
    blocks not listed here must be zero (they are never written).
    """
    n = M.shape[1] // 2
    out[:, : 2 * n, : 2 * n] = M
    out[:, n : 2 * n, n : 2 * n] -= F @ GPhiC
    out[:, n : 2 * n, 2 * n :] = F
    out[:, 2 * n :, n : 2 * n] = -sigma[:, None, None] * GPhiC
    return out
