"""The closed-loop error system of section 3.1, vertex by vertex.

State ``zeta = (e_t, x_I, e_s, e_f)`` with ``e_t = x_r - x`` (tracking error, (11)),
``x_I`` the integral state (``x_I' = H_int e_yr``; the paper's ``x_t = int e_t`` of (12)
collapsed to the channels that are fed back, see :mod:`ftc.control.gains`), ``e_s = x - xhat`` and
``e_f = f - fhat``. The loop is the reference model (5), the plant (6), the observer (7)
and the PID-FTTC law (8) with all memberships computed from the same measured premise, so
that ``mu_i = mu_j = mu_k``:

.. math::

    \\zeta' = \\sum_{i,j,k} \\mu_i \\mu_j \\mu_k (A_{ijk} \\zeta + B^f_{ijk} f
              + B^{\\dot f}_{ijk} \\dot f + B^d_{ijk} d).

Derivation (``v = u_f - u``, ``Delta_j = I_p + K_Dj C B_j``; Assumption 4 is
``det Delta_j != 0`` since ``det(I + B K_D C) = det(I + K_D C B)``):

* plant minus reference: ``e_t' = A e_t - B v - B f - R d``;
* law (8) with the causal model-based derivative ``(e_yr')_est = C(A (e_t + e_s) - B v -
  B fhat)`` (``derivative="model"``):
  ``v = Delta^-1 [(K_P C + K_D C A) e_t + K_I x_I + K_D C A e_s - (K_f + K_D C B)(f - e_f)]``;
  with the ideal derivative ``e_yr' = C e_t'`` (``derivative="ideal"``) it is the paper's
  (18) with ``Delta_ij = I_n + B_i K_Dj C``;
* observer (7), (22)-(32): ``e_s' = N e_s + F e_f + (T1 B - F) f + T1 R d`` with ``F = G``
  (``observer="corrected"``) or ``F = B`` (``"printed"``: then ``T1 B - F`` is the paper's
  ``M_i`` of (27), the bias of the printed observer); the terms ``T1 (A_i - A_k) x`` and
  ``T1 (B_i - B_k) u_f`` of (26) vanish identically in the membership sum (equal weights,
  no other factor), they are an identity, not a bound;
* adaptation law (7): ``e_f' = fdot - Gamma Phi C (e_s' + sigma e_s)``.

Vertex labelling (where this departs from a naive reading). A product of two blended
quantities, such as ``Phi(mu) C N(mu)``, equals ``sum_k mu_k Phi_k C N_k`` only if one of
them is vertex-independent. The labels are chosen so that the triple sum is *exact*:

* the plant's ``A`` in the derivative estimate carries the plant index ``i`` for both
  ``e_t`` and ``e_s`` (controller factors carry ``j``);
* in the ``e_f`` row ``Phi`` carries ``k`` and the observer's ``N``, ``F`` carry ``k`` too
  when ``Phi`` is vertex-independent (exact, and no mixed vertices), else the plant index
  ``i`` (exact, more conservative).

What remains inexact is reported, not hidden: :func:`representation_residual` compares the
vertex sum with :func:`blended_matrix` (equations (5)-(8) evaluated with blended matrices at
a membership value) on a grid. It is zero when ``B_i`` is vertex-independent (true for this
robot: the premise enters ``A`` only) and ``K_D`` is vertex-independent; the paper's gains
have a vertex-dependent ``K_D`` and give a residual of order 1e-6.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from ftc import DesignError, FTCError
from ftc.control.gains import Gains
from ftc.model.ts import STATE_NAMES, TSModel

OBSERVERS = ("corrected", "printed")
DERIVATIVES = ("model", "ideal")


@dataclass(frozen=True)
class ErrorSystem:
    """Vertex matrices of the closed-loop error system.

    Attributes
    ----------
    state_order
        Names of the components of ``zeta``.
    index
        ``(V, 3)`` array of 0-based vertex indices ``(i, j, k)`` (plant, controller,
        observer).
    A, Bf, Bfdot, Bd
        ``(V, N, N)`` autonomous matrices and ``(V, N, p)``, ``(V, N, p)``, ``(V, N, q)``
        gains of the fault, its derivative and the disturbance.
    n, n_int, p
        Sizes of ``e_t`` (and ``e_s``), ``x_I`` and ``e_f``.
    observer, derivative
        Variant of (7) and of the D term the matrices model.
    labelling
        How the ``e_f`` row is labelled (see the module docstring).
    """

    state_order: tuple[str, ...]
    index: np.ndarray
    A: np.ndarray
    Bf: np.ndarray
    Bfdot: np.ndarray
    Bd: np.ndarray
    n: int
    n_int: int
    p: int
    observer: str
    derivative: str
    labelling: str

    @property
    def size(self) -> int:
        return self.A.shape[1]

    @property
    def tracking(self) -> slice:
        """Slice of ``(e_t, x_I)``."""
        return slice(0, self.n + self.n_int)

    @property
    def estimation(self) -> slice:
        """Slice of ``(e_s, e_f)``."""
        return slice(self.n + self.n_int, self.size)

    def is_block_triangular(self, tol: float = 0.0) -> bool:
        """True when no vertex feeds ``(e_t, x_I)`` into ``(e_s, e_f)``."""
        return bool(np.all(np.abs(self.A[:, self.estimation, self.tracking]) <= tol))

    def export(self) -> dict[str, object]:
        """The ``--export`` payload: state order and every vertex matrix (0-based index)."""
        return {
            "state_order": list(self.state_order),
            "index_base": 0,
            "index_meaning": ["plant i", "controller j", "observer k"],
            "observer": self.observer,
            "derivative": self.derivative,
            "labelling": self.labelling,
            "vertices": [
                {"index": [int(v) for v in idx], "A": a.tolist()}
                for idx, a in zip(self.index, self.A, strict=True)
            ],
        }


def state_order(n: int, n_int: int, p: int) -> tuple[str, ...]:
    """Names ``e_t:theta_m, ..., x_I:0, e_s:theta_m, ..., e_f:0``."""
    names = STATE_NAMES if n == len(STATE_NAMES) else tuple(f"x{r + 1}" for r in range(n))
    return (
        *(f"e_t:{s}" for s in names),
        *(f"x_I:{r}" for r in range(n_int)),
        *(f"e_s:{s}" for s in names),
        *(f"e_f:{r}" for r in range(p)),
    )


def check_inputs(ts: TSModel, gains: Gains, observer: str, derivative: str) -> None:
    """Gains, model and variants fit together (vertices, C, the observer and derivative
    variants known), else an :class:`ftc.FTCError` naming what does not."""
    if observer not in OBSERVERS:
        raise FTCError(f"observer={observer!r}: expected one of {', '.join(OBSERVERS)}")
    if derivative not in DERIVATIVES:
        raise FTCError(f"derivative={derivative!r}: expected one of {', '.join(DERIVATIVES)}")
    if gains.N.shape[0] != ts.n_vertices:
        raise FTCError(f"gains have {gains.N.shape[0]} vertices, the T-S model has {ts.n_vertices}")
    if gains.C.shape != ts.C.shape or not np.allclose(gains.C, ts.C):
        raise FTCError(
            f"gains were designed for C of shape {gains.C.shape} ({gains.outputs}), "
            f"the T-S model has C of shape {ts.C.shape}"
        )
    if gains.N.shape[1] != ts.A.shape[1] or gains.G.shape[2] != ts.B.shape[2]:
        raise FTCError("gains and T-S model disagree on the number of states or inputs")


def _delta_inv(K_D: np.ndarray, C: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``(I_p + K_D C B)^-1``; Assumption 4 in its p x p form."""
    D = np.eye(K_D.shape[0]) + K_D @ C @ B
    if abs(np.linalg.det(D)) < 1e-9:  # the gains cannot be certified: exit 3
        raise DesignError(
            "Assumption 4 fails: I + K_D C B is singular, the D term's algebraic loop has "
            "no solution"
        )
    return np.linalg.inv(D)


def phi_is_common(gains: Gains) -> bool:
    """True when every vertex has the same ``Phi`` (exactly)."""
    return bool(np.all(gains.Phi == gains.Phi[0]))


def vertex_blocks(
    ts: TSModel,
    gains: Gains,
    i: int,
    j: int,
    k: int,
    observer: str = "corrected",
    derivative: str = "model",
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(A, Bf, Bfdot, Bd)`` of vertex ``(i, j, k)`` (0-based), see the module docstring."""
    A_i, B_i, R_i = ts.A[i], ts.B[i], ts.R[i]
    C = gains.C
    n, p = B_i.shape
    q = R_i.shape[1]
    nI = gains.H_int.shape[0]
    KP, KI, KD, Kf = gains.KP[j], gains.KI[j], gains.KD[j], gains.Kf[j]
    N_k = gains.N[k]
    F = gains.G if observer == "corrected" else ts.B
    F_k = F[k]
    l_ef = k if phi_is_common(gains) else i
    N_l, F_l = gains.N[l_ef], F[l_ef]
    GPhiC = gains.Gamma @ gains.Phi[k] @ C
    T1 = gains.T1

    size = 2 * n + nI + p
    et, xi_, es, ef = (
        slice(0, n),
        slice(n, n + nI),
        slice(n + nI, 2 * n + nI),
        slice(2 * n + nI, size),
    )
    A = np.zeros((size, size))
    Bf = np.zeros((size, p))
    Bfd = np.zeros((size, p))
    Bd = np.zeros((size, q))

    # Tracking error e_t' = A_i e_t - B_i v - B_i f - R_i d with v from (8).
    if derivative == "model":
        B_j = ts.B[j]
        Di = _delta_inv(KD, C, B_j)
        A[et, et] = A_i - B_i @ Di @ (KP @ C + KD @ C @ A_i)
        A[et, xi_] = -B_i @ Di @ KI
        A[et, es] = -B_i @ Di @ KD @ C @ A_i
        A[et, ef] = -B_i @ Di @ (Kf + KD @ C @ B_j)
        Bf[et] = B_i @ Di @ (Kf + KD @ C @ B_j) - B_i
        Bd[et] = -R_i
    else:  # the paper's (18): Delta_ij = I_n + B_i K_Dj C
        D = np.eye(n) + B_i @ KD @ C
        if abs(np.linalg.det(D)) < 1e-9:
            raise DesignError("Assumption 4 fails: I + B_i K_Dj C is singular")
        Dinv = np.linalg.inv(D)
        A[et, et] = Dinv @ (A_i - B_i @ KP @ C)
        A[et, xi_] = -Dinv @ B_i @ KI
        A[et, ef] = -Dinv @ B_i @ Kf
        Bf[et] = Dinv @ (B_i @ Kf - B_i)
        Bd[et] = -Dinv @ R_i

    # Integral state x_I' = H_int e_yr = H_int C e_t.
    A[xi_, et] = gains.H_int @ C

    # State-estimation error (32) with F = G (corrected) or B (printed).
    A[es, es] = N_k
    A[es, ef] = F_k
    Bf[es] = T1 @ B_i - F_k
    Bd[es] = T1 @ R_i

    # Fault-estimation error e_f' = fdot - Gamma Phi C (e_s' + sigma e_s).
    A[ef, es] = -GPhiC @ (N_l + gains.sigma * np.eye(n))
    A[ef, ef] = -GPhiC @ F_l
    Bf[ef] = -GPhiC @ (T1 @ B_i - F_l)
    Bfd[ef] = np.eye(p)
    Bd[ef] = -GPhiC @ T1 @ R_i
    return A, Bf, Bfd, Bd


def build_error_system(
    ts: TSModel,
    gains: Gains,
    observer: str = "corrected",
    derivative: str = "model",
) -> ErrorSystem:
    """All ``h^3`` vertex matrices of the error system for these gains on this T-S model.

    Parameters
    ----------
    ts
        T-S model (vertices A_i, B_i, R_i); its C must be the gains' C.
    gains
        Observer and controller gains.
    observer
        ``"corrected"`` (``G_i fhat`` in z', the default) or ``"printed"`` (``B_i fhat``, (7)
        as printed).
    derivative
        ``"model"`` (causal model-based estimate of ``e_yr'``, what the engine runs) or
        ``"ideal"`` (the paper's (18)).
    """
    check_inputs(ts, gains, observer, derivative)
    h = ts.n_vertices
    idx, mats = [], []
    for i, j, k in itertools.product(range(h), repeat=3):
        idx.append((i, j, k))
        mats.append(vertex_blocks(ts, gains, i, j, k, observer, derivative))
    n, p = ts.B.shape[1:]
    nI = gains.H_int.shape[0]
    return ErrorSystem(
        state_order=state_order(n, nI, p),
        index=np.array(idx, dtype=int),
        A=np.stack([m[0] for m in mats]),
        Bf=np.stack([m[1] for m in mats]),
        Bfdot=np.stack([m[2] for m in mats]),
        Bd=np.stack([m[3] for m in mats]),
        n=n,
        n_int=nI,
        p=p,
        observer=observer,
        derivative=derivative,
        labelling="Phi_k N_k (Phi common)" if phi_is_common(gains) else "Phi_k N_i",
    )


def blended_matrix(
    ts: TSModel,
    gains: Gains,
    mu: np.ndarray,
    observer: str = "corrected",
    derivative: str = "model",
) -> np.ndarray:
    """Autonomous error matrix at one membership vector, from (5)-(8) with blended matrices.

    This is the independent reference for the vertex representation: every matrix is
    blended first (``A(mu) = sum mu_i A_i``, ``K_P(mu)``, ``Phi(mu)``, ...) and the loop is
    then closed once, the D term's algebraic loop solved with the blended matrices.
    """
    check_inputs(ts, gains, observer, derivative)
    mu = np.asarray(mu, dtype=float)

    def bl(m: np.ndarray) -> np.ndarray:
        return np.einsum("i,i...->...", mu, m)

    A, B = bl(ts.A), bl(ts.B)
    C = gains.C
    KP, KI, KD, Kf = bl(gains.KP), bl(gains.KI), bl(gains.KD), bl(gains.Kf)
    N = bl(gains.N)
    F = bl(gains.G) if observer == "corrected" else B
    Phi = bl(gains.Phi)
    n, p = B.shape
    nI = gains.H_int.shape[0]
    size = 2 * n + nI + p
    # Linear map from zeta to each signal, built as explicit rows.
    Z = np.eye(size)
    e_t, x_I, e_s, e_f = Z[:n], Z[n : n + nI], Z[n + nI : 2 * n + nI], Z[2 * n + nI :]
    if derivative == "model":
        # v = K_P C e_t + K_I x_I + K_D C (A (e_t + e_s) - B v - B fhat) - K_f fhat,
        # fhat = -e_f in the autonomous part (f = 0).
        fhat = -e_f
        rhs = KP @ C @ e_t + KI @ x_I + KD @ C @ (A @ (e_t + e_s) - B @ fhat) - Kf @ fhat
        v = np.linalg.solve(np.eye(p) + KD @ C @ B, rhs)
        det = A @ e_t - B @ v
    else:
        # v = K_P C e_t + K_I x_I + K_D C e_t' - K_f fhat and e_t' = A e_t - B v (f = d = 0).
        fhat = -e_f
        Dn = np.eye(n) + B @ KD @ C
        det = np.linalg.solve(Dn, (A - B @ KP @ C) @ e_t - B @ KI @ x_I + B @ Kf @ fhat)
    dxi = gains.H_int @ C @ e_t
    des = N @ e_s + F @ e_f
    def_ = -gains.Gamma @ Phi @ C @ (des + gains.sigma * e_s)
    return np.vstack([det, dxi, des, def_])


def membership_grid(h: int, points: int = 11) -> np.ndarray:
    """Membership vectors covering the simplex: a uniform grid for h = 2, else vertices,
    edge midpoints and a deterministic Dirichlet sample."""
    if h == 2:
        t = np.linspace(0.0, 1.0, points)
        return np.stack([t, 1.0 - t], axis=1)
    eye = np.eye(h)
    mids = [(eye[a] + eye[b]) / 2 for a, b in itertools.combinations(range(h), 2)]
    rng = np.random.default_rng(0)
    return np.vstack([eye, *mids, rng.dirichlet(np.ones(h), size=4 * points)])


def vertex_sum(es: ErrorSystem, mu: np.ndarray) -> np.ndarray:
    """``sum_{ijk} mu_i mu_j mu_k A_ijk``."""
    mu = np.asarray(mu, dtype=float)
    w = mu[es.index[:, 0]] * mu[es.index[:, 1]] * mu[es.index[:, 2]]
    return np.einsum("v,vrc->rc", w, es.A)


def representation_residual(ts: TSModel, gains: Gains, es: ErrorSystem, points: int = 11) -> float:
    """Largest relative difference between the vertex sum and :func:`blended_matrix`."""
    worst = 0.0
    for mu in membership_grid(ts.n_vertices, points):
        ref = blended_matrix(ts, gains, mu, es.observer, es.derivative)
        diff = np.linalg.norm(vertex_sum(es, mu) - ref) / max(1.0, float(np.linalg.norm(ref)))
        worst = max(worst, float(diff))
    return worst
