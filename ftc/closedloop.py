"""Batched laws of the closed loop: reference model (5), observer (7), PID-FTTC law (8).

Every function works on a leading batch axis ``B`` (one row per scenario); vertex matrices
carry a vertex axis after it, ``(B, h, ...)``. Blending with memberships ``mu`` (B, h)
is one einsum, with no Python loop over vertices or scenarios.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftc import FTCError
from ftc.gains import Gains
from ftc.ts import TSModel


def blend(mats: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """sum_i mu_i M_i for batched vertex matrices (B, h, r, c) and memberships (B, h)."""
    return np.einsum("bi,birc->brc", mu, mats)


def matvec(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Batched matrix-vector product (B, r, c) @ (B, c) -> (B, r)."""
    return np.einsum("brc,bc->br", M, v)


def rk4_affine(M: np.ndarray, c: np.ndarray, x: np.ndarray, dt: float) -> np.ndarray:
    """One RK4 step of x' = M x + c with M (B, n, n) and c (B, n) held over the step."""
    k1 = matvec(M, x) + c
    k2 = matvec(M, x + 0.5 * dt * k1) + c
    k3 = matvec(M, x + 0.5 * dt * k2) + c
    k4 = matvec(M, x + dt * k3) + c
    return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


@dataclass
class LoopMatrices:
    """Design-model and gain matrices of a batch, stacked on the batch axis.

    ``F`` is the observer's fault-input matrix: ``G = T1 B`` (corrected observer, default)
    or ``B`` (the paper's (7) as printed; see ``docs/deviations.md``).
    """

    C: np.ndarray  # (m, n), shared by the batch
    A: np.ndarray  # (B, h, n, n) design model
    Bm: np.ndarray  # (B, h, n, p)
    N: np.ndarray
    L: np.ndarray
    G: np.ndarray
    F: np.ndarray
    Phi: np.ndarray
    Gamma: np.ndarray  # (B, p, p)
    sigma: np.ndarray  # (B,)
    T2: np.ndarray  # (B, n, m)
    KP: np.ndarray
    KI: np.ndarray
    KD: np.ndarray
    Kf: np.ndarray
    H: np.ndarray  # (B, nI, m)
    lo: float  # premise bounds on the sector (shared)
    hi: float

    @classmethod
    def stack(cls, models: list[TSModel], gains: list[Gains], observers: list[str]) -> LoopMatrices:
        C = gains[0].C
        for g, m in zip(gains, models, strict=True):
            if g.C.shape != C.shape or not np.array_equal(g.C, C) or not np.array_equal(m.C, C):
                raise FTCError("a batch must share one output matrix C")
        F = [
            g.G if obs == "corrected" else m.B
            for g, m, obs in zip(gains, models, observers, strict=True)
        ]
        st = lambda key: np.stack([getattr(g, key) for g in gains])  # noqa: E731
        return cls(
            C=C,
            A=np.stack([m.A for m in models]),
            Bm=np.stack([m.B for m in models]),
            N=st("N"),
            L=st("L"),
            G=st("G"),
            F=np.stack(F),
            Phi=st("Phi"),
            Gamma=st("Gamma"),
            sigma=np.array([g.sigma for g in gains]),
            T2=st("T2"),
            KP=st("KP"),
            KI=st("KI"),
            KD=st("KD"),
            Kf=st("Kf"),
            H=st("H_int"),
            lo=models[0].lo,
            hi=models[0].hi,
        )

    def check_assumption4(self) -> None:
        """Assumption 4: det(I + K_Dj C B_i) != 0 at every vertex pair, else the D term's
        algebraic loop has no solution (det(I + B K_D C) = det(I + K_D C B))."""
        D = np.einsum("bjpm,mn,binq->bijpq", self.KD, self.C, self.Bm)
        D = D + np.eye(D.shape[-1])
        det = np.linalg.det(D)
        if np.any(np.abs(det) < 1e-9):
            b, i, j = np.argwhere(np.abs(det) < 1e-9)[0]
            raise FTCError(
                f"Assumption 4 fails for scenario {b} at vertices (i={i + 1}, j={j + 1}): "
                "I + K_D C B is singular, so the D term's algebraic loop has no solution"
            )


def solve_p(M: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve M v = rhs for batched (B, p, p) and (B, p); scalar division when p = 1."""
    if M.shape[-1] == 1:
        return rhs / M[:, :, 0]
    return np.linalg.solve(M, rhs[..., None])[..., 0]
