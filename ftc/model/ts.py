"""Takagi-Sugeno fuzzy model of the flexible joint robot by sector nonlinearity.

Sections 2.1 and 4.1 of the paper. The nonlinear vector field (123) is

    x' = A0 x + xi(x) * A_xi x + B u,    xi(x) = sin(x3) / x3,

so that on a sector where ``lo <= xi <= hi`` it equals exactly the convex blend
``sum_i mu_i(xi) (A_i x + B_i u)`` of the two vertices ``A_1 = A0 + hi A_xi`` (vertex 1,
xi at its upper bound, as printed) and ``A_2 = A0 + lo A_xi``.

Departures from the paper
-------------------------
* The sector is symmetric, ``|x3| <= pi/2``: xi is even, so the paper's ``[-pi/2, 0]``
  gives the same bounds and the model is exact on the whole symmetric interval.
* The printed A has ``(J_l - x3)`` in a denominator; (123) is followed instead.
* Both output matrices are available: ``C = I4`` (``outputs="full"``, what the printed
  gains were computed with) and ``C = [I3 0]`` (``outputs="partial"``, the printed C).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import overload

import numpy as np

from ftc import FTCError
from ftc.model.params import Params

#: State order of x, as in section 4.1.
STATE_NAMES = ("theta_m", "omega_m", "theta_l", "omega_l")

#: Disturbance distribution printed in section 4.1, R_1 = R_2.
PAPER_R = np.array([[0.02], [0.01], [0.02], [0.0]])


def sinc(x: np.ndarray) -> np.ndarray:
    """sin(x)/x with its removable singularity at 0 filled in (value 1)."""
    return np.sinc(np.asarray(x, dtype=float) / np.pi)


@dataclass(frozen=True)
class Premise:
    """A scalar premise variable xi = fn(x[index]) and the sector it is bounded on.

    Parameters
    ----------
    fn
        Vectorised function of the premise state component.
    index
        Which state component feeds ``fn``.
    sector
        Interval ``(a, b)`` of that component on which the T-S model is exact.
    name
        Label for reports.
    """

    fn: Callable[[np.ndarray], np.ndarray] = sinc
    index: int = 2
    sector: tuple[float, float] = (-np.pi / 2, np.pi / 2)
    name: str = "sin(x3)/x3"

    def bounds(self, samples: int = 20001) -> tuple[float, float]:
        """Lower and upper bound of xi over the sector (dense sampling, endpoints and 0)."""
        a, b = self.sector
        if not (np.isfinite(a) and np.isfinite(b) and a < b):
            raise FTCError(f"premise sector {self.sector!r} is not a finite interval a < b")
        grid = np.concatenate([np.linspace(a, b, samples), [0.0] if a < 0 < b else []])
        vals = self.fn(grid)
        return float(vals.min()), float(vals.max())


def output_matrix(outputs: str) -> np.ndarray:
    """Output matrix C: ``"full"`` is I4, ``"partial"`` is [I3 0] (omega_l not measured)."""
    if outputs == "full":
        return np.eye(4)
    if outputs == "partial":
        return np.eye(4)[:3]
    raise FTCError(f"outputs={outputs!r}: expected 'full' or 'partial'")


@dataclass(frozen=True)
class TSModel:
    """Vertex matrices and memberships of a two-rule T-S model.

    Attributes
    ----------
    A, B, R
        Vertex matrices stacked on a leading axis: ``A[i]`` is A_{i+1} (shape (h, n, n)),
        ``B`` is (h, n, p), ``R`` is (h, n, q).
    C
        Output matrix (m, n).
    lo, hi
        Bounds of the premise on its sector.
    A0, A_xi
        Affine split ``A(xi) = A0 + xi A_xi`` the vertices come from.
    """

    A: np.ndarray
    B: np.ndarray
    R: np.ndarray
    C: np.ndarray
    lo: float
    hi: float
    A0: np.ndarray
    A_xi: np.ndarray
    premise: Premise = field(default_factory=Premise)

    @property
    def n_vertices(self) -> int:
        return self.A.shape[0]

    def xi(self, x: np.ndarray) -> np.ndarray:
        """Premise value for a batch of states (..., n)."""
        return self.premise.fn(np.asarray(x)[..., self.premise.index])

    def memberships_from_xi(
        self, xi: np.ndarray, clip: bool = True, out: np.ndarray | None = None
    ) -> np.ndarray:
        """mu_1 = (xi - lo)/(hi - lo), mu_2 = (hi - xi)/(hi - lo), shape (..., 2).

        With ``clip`` the premise is clipped to [lo, hi] first, so the weights stay a
        convex combination when the state leaves the sector (the model is then no
        longer exact; see :meth:`in_sector`). ``out`` (shape (..., 2)) receives the result
        without a new array (the engine's per-step call).
        """
        xi = np.asarray(xi, dtype=float)
        if clip:
            xi = np.clip(xi, self.lo, self.hi)
        mu1 = (xi - self.lo) / (self.hi - self.lo)
        if out is None:
            return np.stack([mu1, 1.0 - mu1], axis=-1)
        out[..., 0] = mu1
        np.subtract(1.0, mu1, out=out[..., 1])
        return out

    @overload
    def blend_weight(self, xi: float) -> float: ...
    @overload
    def blend_weight(self, xi: np.ndarray) -> np.ndarray: ...
    def blend_weight(self, xi: float | np.ndarray) -> float | np.ndarray:
        """Clipped mu_1 as the weight of the affine blend ``M_2 + mu_1 (M_1 - M_2)``.

        With two rules the memberships sum to one, so the blend ``sum_i mu_i M_i`` of the
        vertex matrices is ``M_2 + mu_1 (M_1 - M_2)`` and one weight suffices:
        ``mu_1 = (min(max(xi, lo), hi) - lo) * (1 / (hi - lo))``, for a float in plain
        Python arithmetic (no numpy scalars: per-step loops call it) and for an array
        elementwise; NaN stays NaN. It is mu_1 of :meth:`memberships_from_xi` but with
        the reciprocal of the sector width instead of a division, so the two agree to
        the last bit only most of the time (about 80 % of values); :mod:`ftc.sim.mismatch`
        uses this one.
        """
        lo, hi = self.lo, self.hi
        if isinstance(xi, float):
            xi = hi if xi > hi else (lo if xi < lo else xi)
        else:
            xi = np.minimum(np.maximum(xi, lo), hi)
        return (xi - lo) * (1.0 / (hi - lo))

    def memberships(self, x: np.ndarray, clip: bool = True) -> np.ndarray:
        """Memberships (..., 2) of a batch of states (..., n)."""
        return self.memberships_from_xi(self.xi(x), clip=clip)

    def in_sector(self, x: np.ndarray) -> np.ndarray:
        """Boolean mask: the premise state lies inside the sector."""
        a, b = self.premise.sector
        s = np.asarray(x)[..., self.premise.index]
        return (s >= a) & (s <= b)

    def blend(self, mats: np.ndarray, mu: np.ndarray) -> np.ndarray:
        """sum_i mu_i M_i for vertex matrices (h, r, c) and memberships (..., h)."""
        return np.einsum("...i,irc->...rc", mu, mats)

    def vector_field(self, x: np.ndarray, u: np.ndarray, clip: bool = True) -> np.ndarray:
        """T-S right-hand side sum_i mu_i (A_i x + B_i u) for batches (..., n), (..., p)."""
        mu = self.memberships(x, clip=clip)
        return np.einsum("...i,irc,...c->...r", mu, self.A, x) + np.einsum(
            "...i,irc,...c->...r", mu, self.B, u
        )


def split_matrices(p: Params) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A0, A_xi and B of (124) with the gravity term written as xi(x3) * x3."""
    A0 = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-p.k / p.Jm, -p.Bv / p.Jm, p.k / p.Jm, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [p.k / p.Jl, 0.0, -p.k / p.Jl, 0.0],
        ]
    )
    A_xi = np.zeros((4, 4))
    A_xi[3, 2] = -p.mgh / p.Jl
    B = np.array([[0.0], [p.Ktau / p.Jm], [0.0], [0.0]])
    return A0, A_xi, B


def build_ts_model(
    params: Params | None = None,
    outputs: str = "full",
    premise: Premise | None = None,
    R: np.ndarray | None = None,
) -> TSModel:
    """Build the T-S model of section 4.1 from physical parameters.

    Parameters
    ----------
    params
        Physical parameters (Table 1 by default).
    outputs
        ``"full"`` (C = I4) or ``"partial"`` (C = [I3 0]).
    premise
        Premise variable and sector; default xi = sin(x3)/x3 on |x3| <= pi/2.
    R
        Disturbance distribution (n, q); default the printed ``[0.02 0.01 0.02 0]^T``.
    """
    params = params or Params()
    premise = premise or Premise()
    lo, hi = premise.bounds()
    if not hi > lo:
        raise FTCError(f"premise {premise.name} is constant on its sector: no T-S split")
    A0, A_xi, B = split_matrices(params)
    A = np.stack([A0 + hi * A_xi, A0 + lo * A_xi])
    Rm = PAPER_R if R is None else np.asarray(R, dtype=float).reshape(4, -1)
    return TSModel(
        A=A,
        B=np.stack([B, B]),
        R=np.stack([Rm, Rm]),
        C=output_matrix(outputs),
        lo=lo,
        hi=hi,
        A0=A0,
        A_xi=A_xi,
        premise=premise,
    )


def nonlinear_vector_field(p: Params, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Equation (123) for a batch of states (..., 4) and inputs (..., 1)."""
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)[..., 0]
    th_m, w_m, th_l, w_l = np.moveaxis(x, -1, 0)
    return np.stack(
        [
            w_m,
            p.k / p.Jm * (th_l - th_m) - p.Bv / p.Jm * w_m + p.Ktau / p.Jm * u,
            w_l,
            -p.k / p.Jl * (th_l - th_m) - p.mgh / p.Jl * np.sin(th_l),
        ],
        axis=-1,
    )


def printed_ts_model(outputs: str = "full") -> TSModel:
    """The vertex matrices exactly as printed in section 4.1 (rounded to 3 digits).

    The printed gains were designed on these; the certificate uses them for the paper's
    gains so that its eigenvalues match the paper's own model (see ``docs/deviations.md``).
    """
    base = build_ts_model(outputs=outputs)
    common = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-48.6, -1.25, 48.6, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [1.95, 0.0, 0.0, 0.0],
        ]
    )
    A = np.stack([common.copy(), common.copy()])
    A[0, 3, 2], A[1, 3, 2] = -2.28, -2.16
    B = np.array([[0.0], [21.6], [0.0], [0.0]])
    # The affine split A(xi) = A0 + xi A_xi through both printed vertices, so that
    # A0 + hi A_xi = A_1 and A0 + lo A_xi = A_2 as for build_ts_model.
    A_xi = (A[0] - A[1]) / (base.hi - base.lo)
    return TSModel(
        A=A,
        B=np.stack([B, B]),
        R=base.R,
        C=base.C,
        lo=base.lo,
        hi=base.hi,
        A0=A[0] - base.hi * A_xi,
        A_xi=A_xi,
        premise=base.premise,
    )
