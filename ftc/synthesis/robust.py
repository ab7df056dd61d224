"""Robust certificate: the whole loop over a box of physical parameters.

The observer (7) and the PID-FTTC law (8) are built on the design model ``(A_m(mu), B_m)``;
the plant (123) has other parameters, ``(A_p(mu), B_p)``. Off the design model the error
system of :mod:`ftc.synthesis.error_system` is no longer autonomous: with ``x = x_r - e_t``,
``dA = A_p - A_m``, ``dB = B_p - B_m`` and ``u_f = u + v``,

.. math::

    e_t' &= A_p e_t - B_p v - B_p f - R d + (A_m - A_p) x_r + (B_m - B_p) u, \\\\
    e_s' &= T_1 x' - z' = N e_s + T_1 (A_p - A_m) x + T_1 (B_p - B_m) u_f + \\ldots

(using ``T1 A_m = N T1 + L C``, (28), (30)): the reference state ``x_r`` of (5) and the
reference input ``u`` enter, and ``e_t`` feeds ``e_s`` (the error matrix is no longer block
triangular). The whole loop ``(e_t, x_I, e_s, e_f, x_r)`` (plant, reference model (5),
observer (7), fault estimate, integral state) is a cascade: the reference model runs on its
own (``x_r' = A_m(mu) x_r + B_m u``, no feedback acts on it) and drives the error loop
``zeta = (e_t, x_I, e_s, e_f)``, whose exogenous inputs are ``w = (x_r, u, d, f, fdot)``.
The error loop is certified (decay rate, L2 gains); the reference model is the design model's
open loop, and with memberships that may change arbitrarily it has no common quadratic
Lyapunov function (its slow link mode, damping 0.024 1/s, changes frequency from 0.57 to
0.45 rad/s across the sector): that is a property of (5), independent of the gains and of
the box, and is reported, not hidden. The matrices come from the loop's equations composed
as linear maps (:func:`loop_blocks`), the same equations as the engine
(``ftc/sim/engine.py``).

Polytope. With the premise ``xi = sin(x3)/x3`` the plant's vertices are
``A_p,i = A0(r) + xi_i A_xi(r)`` and ``B_p = [0, r_3, 0, 0]^T``, affine in the five ratios
``r = (k/Jm, Bv/Jm, Ktau/Jm, k/Jl, m g h/Jl)`` (:data:`RATIO_NAMES`); every loop matrix is
affine in ``(A_p, B_p)`` (the controller and observer only see the plant through its
measured output), hence in ``r``. A box of physical parameters maps into the ratio box
``prod [min r_c, max r_c]`` over its corners ``c`` (each ratio is monotone in every
parameter), which contains it (``polytope="box"``, ``2^5`` points); or into the convex
hull of the images of the box's corners (``polytope="hull"``), which also contains it
because the ratios are multilinear in ``(k, Bv, Ktau, 1/Jm, 1/Jl, m, g, h)``. The LMIs at
the polytope's points times the membership vertices ``(i, j, k)`` certify every plant in the
polytope for every membership history.

LMIs (all Clarabel, every solution re-checked in numpy at every vertex):

* decay of the error loop: ``A_v^T P + P A_v + 2 alpha P <= -eps I``, ``I <= P <= kappa I``,
  ``alpha`` by bisection (:func:`ftc.synthesis.certificate.max_decay`);
* L2 gains (bounded real lemma) from each input of ``w`` to the link tracking error
  ``e_t:theta_l`` and to the fault-estimation error ``e_f``:
  ``[[He(P A_v) + C_z^T C_z, P B_v], [B_v^T P, -gamma^2 I]] < 0``, ``P > 0``, minimise
  ``gamma^2`` (:func:`l2_gain`). An input that does not enter at any vertex has gain 0: the fault
  ``f`` itself (matched, ``K_f = I`` and the corrected observer cancel it even off the
  design model), so only its rate ``fdot`` enters ``e_f``; ``x_r`` and ``u`` enter only
  through the model error and have gain 0 on the design plant;
* the L2 gains from each input to the remainder ``r_f = f_eq - fhat`` of the equivalent
  actuator-channel fault (``docs/scenarios.md``), whose output row and direct term change
  from vertex to vertex: the linear bounded-real form with per-vertex ``C_v, D_v``
  (:func:`l2_gain_output`).
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import cvxpy as cp
import numpy as np

from ftc import FTCError
from ftc.config.box import POLYTOPES, ParamBox, check_corners
from ftc.control.gains import Gains
from ftc.model.params import Params
from ftc.model.ts import TSModel
from ftc.synthesis import lmi, lmi_direct
from ftc.synthesis.certificate import KAPPA, DecayResult, bisect_rate, check_lyapunov, max_decay
from ftc.synthesis.error_system import phi_is_common, state_order

#: The five ratios the vertex matrices are affine in.
RATIO_NAMES = ("k/Jm", "Bv/Jm", "Ktau/Jm", "k/Jl", "mgh/Jl")

#: Exogenous inputs of the error loop: the reference state of (5), the reference input, the
#: disturbance, the fault and its rate.
INPUTS = ("xr", "u", "d", "f", "fdot")

#: Performance outputs of the L2 gains (state rows of the error loop).
OUTPUTS = ("e_t:theta_l", "e_f")

#: The remainder ``f_eq - fhat`` of the equivalent actuator-channel fault: an output with a
#: vertex-dependent row and direct terms from the inputs (:func:`l2_gain_output`).
REMAINDER = "r_f"


def ratios(p: Params) -> np.ndarray:
    """``(k/Jm, Bv/Jm, Ktau/Jm, k/Jl, m g h/Jl)`` of a plant (:data:`RATIO_NAMES`)."""
    return np.array([p.k / p.Jm, p.Bv / p.Jm, p.Ktau / p.Jm, p.k / p.Jl, p.mgh / p.Jl])


def plant_from_ratios(r: np.ndarray, xi: float) -> tuple[np.ndarray, np.ndarray]:
    """``A0(r) + xi A_xi(r)`` and ``B(r)`` of (123)-(124) at premise value ``xi``."""
    k_m, bv_m, kt_m, k_l, g_l = (float(v) for v in r)
    A = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-k_m, -bv_m, k_m, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [k_l, 0.0, -k_l - xi * g_l, 0.0],
        ]
    )
    return A, np.array([[0.0], [kt_m], [0.0], [0.0]])


@dataclass(frozen=True)
class RatioPolytope:
    """The polytope of ratios certified for a box of physical parameters.

    Attributes
    ----------
    kind
        ``"box"`` (the ratio box) or ``"hull"`` (hull of the corner images).
    points
        ``(P, 5)`` points whose convex hull is certified.
    lower, upper
        The ratio box (also for ``"hull"``: its bounding box).
    nominal
        Ratios of the box's centre plant.
    physical_corners
        ``(C, 5)`` ratios at the physical box's corners.
    log_volume_fraction
        Volume of the image of the physical box over that of the ratio box, in log
        coordinates (exact: the image of a log-box under ``log r = M log p`` is a zonotope);
        1 means the ratio box is exact, ``nan`` when no ratio varies.
    """

    kind: str
    points: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    nominal: np.ndarray
    physical_corners: np.ndarray
    log_volume_fraction: float
    box: ParamBox = field(repr=False)

    def to_json(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "ratio_names": list(RATIO_NAMES),
            "points": self.points.tolist(),
            "lower": self.lower.tolist(),
            "upper": self.upper.tolist(),
            "nominal": self.nominal.tolist(),
            "log_volume_fraction": self.log_volume_fraction,
            "box": self.box.to_json(),
        }


#: Exponents of ``log r = M log p`` over ``(Jm, Jl, h, m, k, Bv, Ktau, g)``.
_LOG_MAP = {
    "Jm": (-1, 0, -1, 0, 0),
    "Jl": (0, 0, 0, -1, -1),
    "h": (0, 0, 0, 0, 1),
    "m": (0, 0, 0, 0, 1),
    "k": (1, 0, 0, 1, 0),
    "Bv": (0, 1, 0, 0, 0),
    "Ktau": (0, 0, 1, 0, 0),
    "g": (0, 0, 0, 0, 1),
}


def log_volume_fraction(box: ParamBox, nominal: Params) -> float:
    """Volume of the log-image zonotope of the box over the log ratio box's volume."""
    gens = []
    for name, (lo, hi) in box.factors.items():
        if hi > lo and getattr(nominal, name) > 0:
            gens.append(np.array(_LOG_MAP[name], dtype=float) * np.log(hi / lo))
    if not gens:
        return float("nan")
    G = np.array(gens).T  # (5, g)
    widths = np.abs(G).sum(axis=1)
    dims = np.flatnonzero(widths > 0)
    G = G[dims]
    d = dims.size
    zono = sum(
        abs(np.linalg.det(G[:, list(S)])) for S in itertools.combinations(range(G.shape[1]), d)
    )
    return float(zono / np.prod(widths[dims]))


def ratio_polytope(box: ParamBox, nominal: Params, kind: str = "box") -> RatioPolytope:
    """The ratio polytope of a physical box (see the module docstring)."""
    if kind not in POLYTOPES:
        raise FTCError(f"polytope={kind!r}: expected one of {', '.join(POLYTOPES)}")
    corners = np.array([ratios(c) for c in check_corners(box, nominal)])
    lower, upper = corners.min(axis=0), corners.max(axis=0)
    if kind == "box":
        axes = [(lo,) if hi == lo else (lo, hi) for lo, hi in zip(lower, upper, strict=True)]
        points = np.array(list(itertools.product(*axes)))
    else:
        points = np.unique(corners, axis=0)
        var = np.flatnonzero(upper > lower)
        if var.size >= 2 and points.shape[0] > var.size + 1:
            from scipy.spatial import ConvexHull, QhullError

            scaled = (points[:, var] - lower[var]) / (upper[var] - lower[var])
            try:
                points = points[np.sort(ConvexHull(scaled).vertices)]
            except QhullError:  # degenerate hull: keep every corner image
                pass
    return RatioPolytope(
        kind=kind,
        points=points,
        lower=lower,
        upper=upper,
        nominal=ratios(nominal),
        physical_corners=corners,
        log_volume_fraction=log_volume_fraction(box, nominal),
        box=box,
    )


@dataclass(frozen=True)
class LoopRoles:
    """The matrices one vertex ``(corner, i, j, k)`` combines, each with its label.

    ``Ap, Bp`` the plant (label i at the corner), ``Am, Bm`` the design model (label i:
    the reference model (5) and the D term's estimate), ``KP, KI, KD, Kf`` the controller
    (label j), ``N, L, G, F`` the observer (label k), ``Phi`` (label k) with ``N_l, L_l,
    G_l, F_l`` the observer matrices inside the adaptation law (label ``l = k`` when Phi is
    vertex-independent, else ``i``).

    ``Ax`` is the coefficient of ``x`` in ``N z + L y`` (``z = T1 x - e_s``, (23)):
    ``N_k T1 + L_k C``, which (28), (30) make ``T1 A_m,k``. It is written
    ``T1 A_m,i + (N_k T1 + L_k C - T1 A_m,k)``: the same membership sum (a single blended
    factor may take any label), but the spurious mixed-vertex terms ``T1 (A_m,i - A_m,k) x``
    that cancel only in the sum (section 1 of ``docs/design.md``) are then zero vertex by
    vertex. ``Ax_l`` is the same with label ``l``.
    """

    Ap: np.ndarray
    Bp: np.ndarray
    Am: np.ndarray
    Bm: np.ndarray
    R: np.ndarray
    KP: np.ndarray
    KI: np.ndarray
    KD: np.ndarray
    Kf: np.ndarray
    N: np.ndarray
    L: np.ndarray
    G: np.ndarray
    F: np.ndarray
    Phi: np.ndarray
    N_l: np.ndarray
    L_l: np.ndarray
    G_l: np.ndarray
    F_l: np.ndarray
    Ax: np.ndarray
    Ax_l: np.ndarray


def loop_blocks(roles: LoopRoles, gains: Gains) -> dict[str, np.ndarray]:
    """Error-loop matrices of one vertex from (5), (7), (8) and the plant, as linear maps.

    State ``zeta = (e_t, x_I, e_s, e_f)``; the loop's other signals are columns too:
    ``x_r`` (4), ``u`` (p), ``d`` (q), ``f`` (p), ``fdot`` (p). Returns ``A`` (10 x 10) and
    ``Bxr``, ``Bu``, ``Bd``, ``Bf``, ``Bfdot``; and the remainder ``r_f = f_eq - fhat`` of
    the equivalent actuator-channel fault (``docs/scenarios.md``) as ``r_f = Cr zeta +
    sum_w Dr<w> w`` (``B_m^+ = B_m^T / (B_m^T B_m)``; rows 1-3 of ``A_m`` carry no
    membership, so ``B_m^+ A_m`` is the metric's vertex-1 ``D`` term).
    """
    r = roles
    C, T2, H, Gm, sigma = gains.C, gains.T2, gains.H_int, gains.Gamma, gains.sigma
    n, p = r.Bp.shape
    q = r.R.shape[1]
    nI = H.shape[0]
    nz = 2 * n + nI + p
    sizes = {"zeta": nz, "xr": n, "u": p, "d": q, "f": p, "fdot": p}
    total = sum(sizes.values())
    Z = np.eye(total)
    cols: dict[str, np.ndarray] = {}
    start = 0
    for key, size in sizes.items():
        cols[key] = Z[start : start + size]
        start += size
    zeta = cols["zeta"]
    e_t, x_I = zeta[:n], zeta[n : n + nI]
    e_s, e_f = zeta[n + nI : 2 * n + nI], zeta[2 * n + nI :]
    x_r, u, d, f, fdot = cols["xr"], cols["u"], cols["d"], cols["f"], cols["fdot"]
    x = x_r - e_t
    xhat = x - e_s
    fhat = f - e_f
    y = C @ x
    e_yr = C @ x_r - y
    # (8) with the model-based derivative C (x_r' - A_m xhat - B_m (u_f + fhat)), solved
    # for v = u_f - u as in the engine: (I + K_D C B_m) v = K_P e_yr + K_I x_I - K_f fhat
    # + K_D C (A_m (x_r - xhat) - B_m fhat)
    rhs = r.KP @ e_yr + r.KI @ x_I - r.Kf @ fhat + r.KD @ C @ (r.Am @ (x_r - xhat) - r.Bm @ fhat)
    v = np.linalg.solve(np.eye(p) + r.KD @ C @ r.Bm, rhs)
    u_f = u + v
    dx = r.Ap @ x + r.Bp @ (u_f + f) + r.R @ d
    dxr = r.Am @ x_r + r.Bm @ u
    # N z + L y = (N T1 + L C) x - N e_s, with the x coefficient relabelled (Ax)
    dz = r.Ax @ x - r.N @ e_s + r.G @ u_f + r.F @ fhat
    dz_l = r.Ax_l @ x - r.N_l @ e_s + r.G_l @ u_f + r.F_l @ fhat
    dxhat = dz + T2 @ C @ dx
    dxhat_l = dz_l + T2 @ C @ dx
    e_y = y - C @ xhat
    dfhat = Gm @ r.Phi @ (C @ dx - C @ dxhat_l + sigma * e_y)
    rows = np.vstack([dxr - dx, H @ e_yr, dx - dxhat, fdot - dfhat])
    # remainder of the equivalent actuator-channel fault (docs/scenarios.md):
    # f_eq - fhat = B_m^+ ((A_p - A_m) x + B_p u_act) - u_f - fhat, u_act = u_f + f
    Bm_pinv = np.linalg.pinv(r.Bm)
    rem = Bm_pinv @ ((r.Ap - r.Am) @ x + r.Bp @ (u_f + f)) - u_f - fhat
    out = {"A": rows[:, :nz], "Cr": rem[:, :nz]}
    start = nz
    for key in ("xr", "u", "d", "f", "fdot"):
        out["B" + key] = rows[:, start : start + sizes[key]]
        out["Dr" + key] = rem[:, start : start + sizes[key]]
        start += sizes[key]
    return out


def _roles(
    ts: TSModel, gains: Gains, r: np.ndarray, i: int, j: int, k: int, observer: str
) -> LoopRoles:
    xi = (ts.hi, ts.lo)[i] if ts.n_vertices == 2 else None
    if xi is None:
        raise FTCError("the robust certificate needs the two-rule model of section 4.1")
    Ap, Bp = plant_from_ratios(r, xi)
    F = gains.G if observer == "corrected" else ts.B
    l_ef = k if phi_is_common(gains) else i
    C, T1 = gains.C, gains.T1

    def ax(o: int) -> np.ndarray:
        return T1 @ ts.A[i] + (gains.N[o] @ T1 + gains.L[o] @ C - T1 @ ts.A[o])

    return LoopRoles(
        Ap=Ap,
        Bp=Bp,
        Am=ts.A[i],
        Bm=ts.B[i],
        R=ts.R[i],
        KP=gains.KP[j],
        KI=gains.KI[j],
        KD=gains.KD[j],
        Kf=gains.Kf[j],
        N=gains.N[k],
        L=gains.L[k],
        G=gains.G[k],
        F=F[k],
        Phi=gains.Phi[k],
        N_l=gains.N[l_ef],
        L_l=gains.L[l_ef],
        G_l=gains.G[l_ef],
        F_l=F[l_ef],
        Ax=ax(k),
        Ax_l=ax(l_ef),
    )


def blended_loop(
    ts: TSModel, gains: Gains, r: np.ndarray, mu: np.ndarray, observer: str = "corrected"
) -> dict[str, np.ndarray]:
    """The loop at ratios ``r`` and memberships ``mu`` with every matrix blended first
    (the reference for the vertex representation, as
    :func:`ftc.synthesis.error_system.blended_matrix` is for the nominal one)."""
    mu = np.asarray(mu, dtype=float)

    def bl(m: np.ndarray) -> np.ndarray:
        return np.einsum("i,i...->...", mu, m)

    xis = np.array([ts.hi, ts.lo])
    Ap, Bp = plant_from_ratios(r, float(mu @ xis))
    F = gains.G if observer == "corrected" else ts.B
    roles = LoopRoles(
        Ap=Ap,
        Bp=Bp,
        Am=bl(ts.A),
        Bm=bl(ts.B),
        R=bl(ts.R),
        KP=bl(gains.KP),
        KI=bl(gains.KI),
        KD=bl(gains.KD),
        Kf=bl(gains.Kf),
        N=bl(gains.N),
        L=bl(gains.L),
        G=bl(gains.G),
        F=bl(F),
        Phi=bl(gains.Phi),
        N_l=bl(gains.N),
        L_l=bl(gains.L),
        G_l=bl(gains.G),
        F_l=bl(F),
        Ax=bl(gains.N) @ gains.T1 + bl(gains.L) @ gains.C,
        Ax_l=bl(gains.N) @ gains.T1 + bl(gains.L) @ gains.C,
    )
    return loop_blocks(roles, gains)


@dataclass(frozen=True)
class RobustSystem:
    """Vertex matrices of the whole loop over a ratio polytope.

    Attributes
    ----------
    index
        ``(V, 4)``: polytope point, plant i, controller j, observer k (0-based).
    A, Bxr, Bu, Bd, Bf, Bfdot
        Error-loop matrices per vertex (``zeta = (e_t, x_I, e_s, e_f)``).
    Aref, Bref
        Reference model (5) per vertex (the design model's ``A_m,i``, ``B_m,i``).
    Cr, Dr
        The remainder of the equivalent fault per vertex (:func:`loop_blocks`).
    """

    state_order: tuple[str, ...]
    index: np.ndarray
    A: np.ndarray
    Bxr: np.ndarray
    Bu: np.ndarray
    Bd: np.ndarray
    Bf: np.ndarray
    Bfdot: np.ndarray
    Aref: np.ndarray
    Bref: np.ndarray
    polytope: RatioPolytope
    observer: str
    #: ``(V, p, nz)`` and ``{input: (V, p, n_w)}``: the remainder ``r_f = f_eq - fhat``
    #: (:data:`REMAINDER`) on ``zeta`` and its direct terms from the inputs.
    Cr: np.ndarray = field(default_factory=lambda: np.zeros((0, 1, 0)))
    Dr: dict[str, np.ndarray] = field(default_factory=dict)

    def output_rows(self) -> dict[str, np.ndarray]:
        """``C_z`` rows of the outputs on ``zeta`` (:data:`OUTPUTS`)."""
        nz = self.A.shape[1]
        rows = {}
        for name in OUTPUTS:
            c = np.zeros((1, nz))
            c[0, self.state_order.index(name if name != "e_f" else "e_f:0")] = 1.0
            rows[name] = c
        return rows


def build_robust_system(
    ts: TSModel, gains: Gains, polytope: RatioPolytope, observer: str = "corrected"
) -> RobustSystem:
    """Every vertex ``(point, i, j, k)`` of the whole loop over the polytope."""
    h = ts.n_vertices
    idx, blocks = [], []
    for c, r in enumerate(polytope.points):
        for i, j, k in itertools.product(range(h), repeat=3):
            idx.append((c, i, j, k))
            blocks.append(loop_blocks(_roles(ts, gains, r, i, j, k, observer), gains))
    n, p = ts.B.shape[1:]
    nI = gains.H_int.shape[0]
    index = np.array(idx, dtype=int)
    return RobustSystem(
        state_order=state_order(n, nI, p),
        index=index,
        **{key: np.stack([b[key] for b in blocks]) for key in ("A", "Bxr", "Bu", "Bd", "Bf")},
        Bfdot=np.stack([b["Bfdot"] for b in blocks]),
        Aref=ts.A[index[:, 1]],
        Bref=ts.B[index[:, 1]],
        polytope=polytope,
        observer=observer,
        Cr=np.stack([b["Cr"] for b in blocks]),
        Dr={w: np.stack([b["Dr" + w] for b in blocks]) for w in INPUTS},
    )


def representation_residual(
    ts: TSModel, gains: Gains, rs: RobustSystem, points: int = 5, seed: int = 0
) -> float:
    """Largest relative difference between the vertex sum (affine in the ratios, triple
    sum in the memberships) and :func:`blended_loop` at random ratios in the polytope's
    bounding box and a membership grid."""
    rng = np.random.default_rng(seed)
    P = rs.polytope.points
    lo, hi = P.min(axis=0), P.max(axis=0)
    h = ts.n_vertices
    worst = 0.0
    for _ in range(points):
        r = lo + rng.random(5) * (hi - lo)
        # barycentric-free check: the loop is affine in r, so compare at r directly
        for t in np.linspace(0.0, 1.0, points):
            mu = np.array([t, 1 - t])
            ref = blended_loop(ts, gains, r, mu, rs.observer)["A"]
            acc = np.zeros_like(ref)
            for i, j, k in itertools.product(range(h), repeat=3):
                w = mu[i] * mu[j] * mu[k]
                acc += w * loop_blocks(_roles(ts, gains, r, i, j, k, rs.observer), gains)["A"]
            diff = np.linalg.norm(acc - ref) / max(1.0, float(np.linalg.norm(ref)))
            worst = max(worst, float(diff))
    return worst


def near_unique(*mats: np.ndarray, rel: float = 1e-7) -> np.ndarray:
    """Indices of the vertices that differ by more than ``rel`` (relative to the largest
    entry) in any of ``mats`` from every earlier one: the LMIs are solved on these only,
    and every solution is re-checked at every vertex (vertex-dependent gains that agree to
    1e-8, such as the designed ``K_I,1`` and ``K_I,2``, then cost one set of LMIs, not
    two)."""
    flat = np.concatenate([m.reshape(m.shape[0], -1) for m in mats], axis=1)
    tol = rel * max(1.0, float(np.abs(flat).max()))
    kept: list[int] = []
    for v in range(flat.shape[0]):
        if not kept or np.abs(flat[kept] - flat[v]).max(axis=1).min() > tol:
            kept.append(v)
    return np.array(kept, dtype=int)


#: Vertices the active-set solves start with, and the most violated ones added per round.
ACTIVE_START = 8
ACTIVE_ADD = 16
#: The solver's bound is inflated by these (relative, and times the margin ``eps``) in
#: turn until the numpy re-check holds at every vertex: at most 1 %.
INFLATE = (0.0, 1e-6, 1e-4, 1e-3, 1e-2)


def lmi_worst(A: np.ndarray, P: np.ndarray, alpha: float) -> np.ndarray:
    """Per-vertex largest eigenvalue of ``A_v^T P + P A_v + 2 alpha P`` (numpy, batched)."""
    M = np.swapaxes(A, 1, 2) @ P + P @ A + 2 * alpha * P
    return np.linalg.eigvalsh((M + np.swapaxes(M, 1, 2)) / 2)[:, -1]


def _grow(active: np.ndarray, worst: np.ndarray, tol: float) -> np.ndarray | None:
    """``active`` plus the :data:`ACTIVE_ADD` most violated vertices (``worst >= -tol``)
    not in it; None when nothing new is violated (the solution holds everywhere)."""
    viol = np.flatnonzero(worst >= -tol)
    viol = viol[~np.isin(viol, active)]
    if viol.size == 0:
        return None
    add = viol[np.argsort(worst[viol])[::-1][:ACTIVE_ADD]]
    return np.sort(np.concatenate([active, add]))


def _start(A: np.ndarray, B: np.ndarray | None = None) -> np.ndarray:
    """The :data:`ACTIVE_START` vertices with the slowest frozen eigenvalues (with ``B``:
    half of them, the other half those with the largest input matrix)."""
    slow = np.argsort(np.linalg.eigvals(A).real.max(axis=1))[::-1]
    if B is None:
        return np.sort(slow[:ACTIVE_START])
    big = np.argsort(np.linalg.norm(B, axis=(1, 2)))[::-1]
    half = ACTIVE_START // 2
    return np.unique(np.concatenate([slow[:half], big[: ACTIVE_START - half]]))


def rate_of(A: np.ndarray, P: np.ndarray, margin: float) -> float:
    """Largest ``alpha`` with ``A_v^T P + P A_v + 2 alpha P <= -margin I`` at every vertex
    for a fixed ``P > 0``: the smallest eigenvalue of the pencil ``(-(He(P A_v) + margin
    I), 2 P)`` over the vertices (``scipy.linalg.eigh``), shrunk by 1e-9 relative."""
    from scipy.linalg import eigh

    He = np.swapaxes(A, 1, 2) @ P + P @ A
    He = (He + np.swapaxes(He, 1, 2)) / 2 + margin * np.eye(P.shape[0])
    rate = min(float(eigh(-h, 2 * P, eigvals_only=True)[0]) for h in He)
    return rate - 1e-9 * abs(rate)


def robust_decay(
    A: np.ndarray, kappa: float = KAPPA, rel_tol: float = 1e-3, at: float | None = None
) -> DecayResult:
    """Largest decay rate with a common ``P`` over every vertex, by constraint generation.

    The bisection of :func:`ftc.synthesis.certificate.max_decay`
    (:func:`ftc.synthesis.certificate.bisect_rate`, the same margins, ``I <= P <= kappa
    I``, assembled for Clarabel directly: :class:`ftc.synthesis.lmi_direct.LyapunovDecay`),
    but each point is solved on an active set of
    vertices: start with the slowest frozen ones, solve, re-check the solution in numpy at
    every near-unique vertex (:func:`near_unique`), add the most violated vertices and
    solve again until the solution holds at all of them. A point the active set finds
    infeasible is infeasible for all vertices (fewer constraints); a feasible point is
    certified by the re-check at all vertices, not by the active set; its rate is then
    raised to the one that ``P`` gives at every vertex (:func:`rate_of`, a generalised
    eigenvalue problem), which moves the bracket's lower end further. The final ``P`` is
    re-checked at every vertex (:func:`ftc.synthesis.certificate.check_lyapunov`); should
    that fail, :func:`ftc.synthesis.certificate.max_decay` runs on all vertices.

    With ``at`` (a screen, used by the robust design's retuning): one feasibility check at
    the rate ``at`` first; when it fails, no rate is returned (``decay_rate`` None, the
    loop is only known to be slower than ``at`` with this ``kappa``), else the bisection
    runs from the rate that check certified up.
    """
    t0 = time.perf_counter()
    A = np.asarray(A, dtype=float)
    Au = A[near_unique(A)]
    upper = -float(np.linalg.eigvals(Au).real.max())
    if upper <= 0:
        return DecayResult(None, None, upper, 0, time.perf_counter() - t0)
    eps = lmi.margin(*Au)
    lyap = lmi_direct.LyapunovDecay(Au, kappa, eps)
    solves = 0
    active = _start(Au)
    best: tuple[float, np.ndarray] | None = None

    def feasible(x: float) -> float | None:
        nonlocal solves, best, active
        while True:
            solves += 1
            Pv = lyap.solve(active, x)
            if Pv is None:
                return None
            worst = lmi_worst(Au, Pv, x)
            grown = _grow(active, worst, 0.5 * eps)
            if grown is None:
                # violated only inside the active set (an inaccurate iterate): not certified
                if worst.max() >= -0.5 * eps or lmi.min_eig_sym(Pv) <= 0:
                    return None
                # the rate this P gives at every vertex (at least x, often more)
                rate = max(x, rate_of(A, Pv, 0.75 * eps))
                if best is None or rate > best[0]:
                    best = (rate, Pv)
                return rate
            active = grown

    check = feasible
    if at is not None:
        if at >= upper or (got := feasible(at)) is None:
            return DecayResult(None, None, upper, solves, time.perf_counter() - t0)

        def check(x: float, got: float = got) -> float | None:  # below got: certified
            return got if x <= got else feasible(x)

    if not bisect_rate(check, upper, rel_tol):
        return DecayResult(None, None, upper, solves, time.perf_counter() - t0)
    assert best is not None
    ok, worst = check_lyapunov(A, best[1], best[0], tol=0.5 * eps)
    if not ok:
        return max_decay(A, kappa=kappa, rel_tol=rel_tol)
    return DecayResult(best[0], best[1], upper, solves, time.perf_counter() - t0, worst)


@dataclass(frozen=True)
class L2Gain:
    """A certified L2-gain bound (``gamma``; 0 when the input does not enter; None when no
    bound was found or it failed the re-check), its Lyapunov matrix and the solve time."""

    gamma: float | None
    P: np.ndarray | None
    states: str
    solve_time: float
    #: Vertices (indices into ``A``) of the last active set: a start for the next input.
    active: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))


def l2_gain(
    A: np.ndarray,
    B: np.ndarray,
    Cz: np.ndarray,
    kappa: float = KAPPA,
    start: np.ndarray | None = None,
) -> L2Gain:
    """Smallest certified ``gamma`` with a common ``P`` (bounded real lemma, every vertex).

    ``[[He(P A_v) + C_z^T C_z, P B_v], [B_v^T P, -gamma^2 I]] < 0``,
    ``eps I <= P <= kappa I`` (:func:`_solve_bounded_real`, two forms); the returned gamma
    passes the numpy re-check of that inequality at every vertex (the solver's value
    inflated by at most 1 % until it does). The LMI is solved for
    ``B / max|B|`` and the bound scaled back; ``P`` is that of the scaled problem. Solved by
    constraint generation as :func:`robust_decay`: on an active set of vertices, grown by
    the most violated ones until the re-check holds at every vertex; ``start`` (indices into
    ``A``, such as the :attr:`L2Gain.active` of another input) joins the first active set
    (the binding vertices of the inputs are much the same: fewer rounds).
    """
    t0 = time.perf_counter()
    states = "error loop"
    tol = 1e-12 * max(1.0, float(np.abs(A).max()))
    enters = np.abs(B).max(axis=(0, 1)) > tol
    if not enters.any():
        return L2Gain(0.0, None, states, 0.0)  # does not enter (up to rounding)
    # input components that enter at no vertex (zero up to rounding, such as the velocity
    # components of x_r, which no ratio multiplies) do not change the gain and would leave
    # the LMI degenerate (Clarabel fails on it): drop them
    B = B[:, :, enters]
    # scale the input so that its largest entry is 1 (a congruence with diag(I, s I):
    # gamma for B is s times gamma for B / s); large model-error columns (|dA x_r| ~ 50)
    # otherwise leave Clarabel badly conditioned
    s_b = float(np.abs(B).max())
    B = B / s_b
    sel = near_unique(A, B)
    Au, Bu = A[sel], B[sel]
    nw = B.shape[2]
    CtC = Cz.T @ Cz
    eps = lmi.margin(*Au)

    def worst_at(a: np.ndarray, b: np.ndarray, Pv: np.ndarray, g: float) -> np.ndarray:
        top = np.swapaxes(a, 1, 2) @ Pv + Pv @ a + CtC
        PB = Pv @ b
        M = np.block(
            [
                [top, PB],
                [np.swapaxes(PB, 1, 2), np.broadcast_to(-g * np.eye(nw), (a.shape[0], nw, nw))],
            ]
        )
        return np.linalg.eigvalsh((M + np.swapaxes(M, 1, 2)) / 2)[:, -1]

    def solve(form: str) -> Callable[[np.ndarray], tuple[np.ndarray, float] | None]:
        return lambda active: _solve_bounded_real(Au[active], Bu[active], Cz, kappa, form, eps=eps)

    every = np.arange(Au.shape[0])
    first = _first_active(Au, Bu, sel, start)
    # an active set first; where Clarabel fails on it (it does on some degenerate subsets)
    # or it stops growing, the whole vertex set in both forms, as without an active set
    found = _bounded_real_active(
        [(solve("squared"), first), (solve("squared"), every), (solve("linear"), every)],
        lambda Pv, g: bool(np.all(worst_at(A, B, Pv, g) < 0)),
        lambda Pv, g: worst_at(Au, Bu, Pv, g),
        eps,
    )
    if found is None:
        return L2Gain(None, None, states, time.perf_counter() - t0)
    Pv, g, active = found
    return L2Gain(float(np.sqrt(g)) * s_b, Pv, states, time.perf_counter() - t0, sel[active])


def _first_active(
    Au: np.ndarray, Bu: np.ndarray, sel: np.ndarray, start: np.ndarray | None
) -> np.ndarray:
    """The first active set of a bounded-real solve: :func:`_start`, with the vertices of
    ``start`` (indices into the full vertex set; ``sel`` maps the unique ones to it)."""
    first = _start(Au, Bu)
    if start is not None and start.size:
        first = np.union1d(first, np.flatnonzero(np.isin(sel, start)))
    return first


def _bounded_real_active(
    rounds: list[tuple[Callable[[np.ndarray], tuple[np.ndarray, float] | None], np.ndarray]],
    holds: Callable[[np.ndarray, float], bool],
    worst: Callable[[np.ndarray, float], np.ndarray],
    eps: float,
) -> tuple[np.ndarray, float, np.ndarray] | None:
    """The constraint generation of :func:`l2_gain` and :func:`l2_gain_output`.

    For each ``(solve, active)`` of ``rounds`` in turn: ``solve(active)`` gives ``(P, g)``
    on the active vertices (None: failed, next round); the bound ``g`` inflated by
    :data:`INFLATE` is returned with ``P`` and the active set as soon as ``holds(P, g)``
    (the numpy re-check at every vertex); otherwise the active set grows by the most
    violated of ``worst(P, g)`` (per unique vertex, :func:`_grow`) and is solved again,
    until nothing new is violated (next round). None when no round certifies.
    """
    for solve, active in rounds:
        while True:
            found = solve(active)
            if found is None:
                break
            Pv, gv = found
            for inflate in INFLATE:
                g = gv * (1 + inflate) + inflate * eps
                if holds(Pv, g):
                    return Pv, g, active
            # the active set's solution fails elsewhere: add the most violated vertices
            grown = _grow(active, worst(Pv, gv), 0.0)
            if grown is None:
                break
            active = grown
    return None


def output_block(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, P: np.ndarray, g: float
) -> np.ndarray:
    """Per-vertex largest eigenvalue of the linear bounded-real block of
    :func:`l2_gain_output` at ``(P, gamma = g)`` (numpy, batched)."""
    V, nw, nz = A.shape[0], B.shape[2], C.shape[1]
    PB = P @ B
    M = np.block(
        [
            [np.swapaxes(A, 1, 2) @ P + P @ A, PB, np.swapaxes(C, 1, 2)],
            [np.swapaxes(PB, 1, 2), np.broadcast_to(-g * np.eye(nw), (V, nw, nw)),
             np.swapaxes(D, 1, 2)],
            [C, D, np.broadcast_to(-g * np.eye(nz), (V, nz, nz))],
        ]
    )  # fmt: skip
    return np.linalg.eigvalsh((M + np.swapaxes(M, 1, 2)) / 2)[:, -1]


def l2_gain_output(
    A: np.ndarray,
    B: np.ndarray,
    C: np.ndarray,
    D: np.ndarray,
    kappa: float = KAPPA,
    start: np.ndarray | None = None,
) -> L2Gain:
    """Smallest certified L2 gain from ``w`` to ``z = C_v zeta + D_v w`` (output row and
    direct term per vertex), common ``P``: the bounded real lemma in its linear form,
    ``[[A_v^T P + P A_v, P B_v, C_v^T], [B_v^T P, -gamma I, D_v^T], [C_v, D_v, -gamma I]]
    < 0`` at every vertex, ``eps I <= P <= kappa I``
    (:func:`ftc.synthesis.lmi_direct.bounded_real_linear`; the squared form of
    :func:`l2_gain` needs ``C_z`` common to the vertices and no direct term). Solved on
    an active set of vertices grown by the most violated ones as :func:`l2_gain`, with
    ``(B, D)`` scaled by ``max |(B, D)|``; the returned gamma passes the numpy re-check of
    the block at every vertex (:func:`output_block`, inflated by at most 1 %), and the
    returned ``P`` is the block's for the unscaled ``(B, D)``, so that
    ``||z||_[0,T] <= gamma ||w||_[0,T] + sqrt(gamma zeta0^T P zeta0)`` (``docs/design.md``)."""
    t0 = time.perf_counter()
    states = "error loop, output with direct term"
    tol = 1e-12 * max(1.0, float(np.abs(A).max()))
    enters = np.maximum(np.abs(B).max(axis=(0, 1)), np.abs(D).max(axis=(0, 1))) > tol
    if not enters.any():
        return L2Gain(0.0, None, states, 0.0)
    B, D = B[:, :, enters], D[:, :, enters]
    s_b = float(max(np.abs(B).max(), np.abs(D).max()))
    B, D = B / s_b, D / s_b
    sel = near_unique(A, B, C, D)
    Au, Bu, Cu, Du = A[sel], B[sel], C[sel], D[sel]
    eps = lmi.margin(*Au)

    def solve(active: np.ndarray) -> tuple[np.ndarray, float] | None:
        return lmi_direct.bounded_real_linear(
            Au[active], Bu[active], Cu[active], Du[active], kappa, eps
        )

    first = _first_active(Au, Bu, sel, start)
    found = _bounded_real_active(
        [(solve, first), (solve, np.arange(Au.shape[0]))],
        lambda Pv, g: bool(np.all(output_block(A, B, C, D, Pv, g) < 0)) and lmi.min_eig_sym(Pv) > 0,
        lambda Pv, g: output_block(Au, Bu, Cu, Du, Pv, g),
        eps,
    )
    if found is None:
        return L2Gain(None, None, states, time.perf_counter() - t0)
    Pv, g, active = found
    # P / s_b is the block's P for the unscaled (B, D) at gamma = g s_b
    # (congruence with diag(I, s_b I, s_b I), times 1 / s_b)
    return L2Gain(g * s_b, Pv / s_b, states, time.perf_counter() - t0, sel[active])


def l2_gain_fixed_p(A: np.ndarray, B: np.ndarray, Cz: np.ndarray, P0: np.ndarray) -> float | None:
    """L2-gain bound with the Lyapunov matrix fixed up to scale, ``P = t P0`` (no SDP).

    With ``P`` fixed the bounded-real inequality of :func:`l2_gain` at vertex ``v`` holds
    iff ``Q_v = -(t He(P0 A_v) + C_z^T C_z) > 0`` and ``gamma^2 > t^2 lambda_max(B_v^T P0
    Q_v^-1 P0 B_v)`` (Schur complement): a generalised eigenvalue problem per vertex,
    solved with numpy. The feasible set in ``(t, gamma^2)`` is convex (an LMI), so the
    smallest bound over ``t`` is found by a scalar search on ``log t``; the result passes
    the same numpy re-check of the whole block at every vertex (inflated by at most 1 %),
    else None. Sound for any ``P0``; with the decay certificate's ``P`` it costs a fraction
    of a second and on the +-20 % hull is 1.3-2.5 times the SDP bound (``docs/design.md``,
    "Speed").
    """
    from scipy.optimize import minimize_scalar

    tol = 1e-12 * max(1.0, float(np.abs(A).max()))
    enters = np.abs(B).max(axis=(0, 1)) > tol
    if not enters.any():
        return 0.0
    B = B[:, :, enters]
    CtC = Cz.T @ Cz
    H = np.swapaxes(A, 1, 2) @ P0 + P0 @ A
    H = (H + np.swapaxes(H, 1, 2)) / 2
    PB = P0 @ B

    def g2(logt: float) -> float:
        t = float(np.exp(logt))
        Q = -(t * H + CtC)
        if np.linalg.eigvalsh(Q)[:, 0].min() <= 0:
            return np.inf
        M = t * t * np.swapaxes(PB, 1, 2) @ np.linalg.solve(Q, PB)
        return float(np.linalg.eigvalsh((M + np.swapaxes(M, 1, 2)) / 2)[:, -1].max())

    grid = np.linspace(-30.0, 30.0, 121)
    vals = np.array([g2(x) for x in grid])
    if not np.isfinite(vals).any():
        return None
    i = int(np.argmin(vals))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    best = minimize_scalar(g2, bounds=(lo, hi), method="bounded", options={"xatol": 1e-6})
    logt, g = (best.x, best.fun) if best.fun <= vals[i] else (grid[i], vals[i])
    t = float(np.exp(logt))
    nw = B.shape[2]
    for inflate in INFLATE[1:]:
        gi = g * (1 + inflate)
        M = np.block(
            [
                [t * H + CtC, t * PB],
                [
                    t * np.swapaxes(PB, 1, 2),
                    np.broadcast_to(-gi * np.eye(nw), (A.shape[0], nw, nw)),
                ],
            ]
        )
        if np.linalg.eigvalsh((M + np.swapaxes(M, 1, 2)) / 2)[:, -1].max() < 0:
            return float(np.sqrt(gi))
    return None


def _solve_bounded_real(
    A: np.ndarray,
    B: np.ndarray,
    Cz: np.ndarray,
    kappa: float,
    form: str,
    eps: float | None = None,
) -> tuple[np.ndarray, float] | None:
    """One bounded-real LMI solve; returns ``(P, gamma^2)`` in the squared form (None: no
    solution). ``"squared"``: ``[[He(P A) + C^T C + eps I, P B], [B^T P, -g I]] <= 0``,
    minimise ``g = gamma^2``, assembled for Clarabel directly
    (:func:`ftc.synthesis.lmi_direct.bounded_real`). ``"linear"`` (cvxpy, the fallback when
    Clarabel fails on the first):
    ``[[He(P A), P B, C^T], [B^T P, -gamma I, 0], [C, 0, -gamma I]] <= -eps I``, minimise
    ``gamma``; its Schur complement times gamma is the squared form with ``gamma P``."""
    N, nw, nz = A.shape[1], B.shape[2], Cz.shape[0]
    eps = lmi.margin(*A) if eps is None else eps
    if form == "squared":
        return lmi_direct.bounded_real(A, B, Cz, kappa, eps)
    P = cp.Variable((N, N), symmetric=True)
    g = cp.Variable(nonneg=True)
    cons = [P >> eps * np.eye(N), P << kappa * np.eye(N)]
    for a, b in zip(A, B, strict=True):
        M = lmi.bmat_sym(
            [
                [a.T @ P + P @ a, P @ b, Cz.T],
                [None, -g * np.eye(nw), np.zeros((nw, nz))],
                [None, None, -g * np.eye(nz)],
            ]
        )
        cons.append(M << -eps * np.eye(N + nw + nz))
    info = lmi.try_solve(cp.Problem(cp.Minimize(g), cons))
    if info.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or P.value is None:
        return None
    Pv = (P.value + P.value.T) / 2
    gv = float(lmi.solved(g))
    if lmi.min_eig_sym(Pv) <= 0:
        return None
    return gv * Pv, gv * gv


@dataclass(frozen=True)
class RobustCertificate:
    """Result of :func:`certify_box`, plain data.

    Attributes
    ----------
    certified
        True when the error loop's decay rate (common P over every vertex, re-checked in
        numpy) is at least ``min_decay`` and the vertex representation is exact. The L2
        bounds are reported beside it (None where Clarabel found no re-checked bound).
    decay_rate
        Certified decay rate of the error loop ``(e_t, x_I, e_s, e_f)`` [1/s].
    reference_decay
        Certified decay rate of the reference model (5) alone under arbitrary memberships
        (None: no common quadratic Lyapunov function; see the module docstring).
    reference_slowest
        Largest real part of the reference model's vertex eigenvalues (frozen memberships).
    frozen_bound
        ``-max Re eig(A_v)`` over the vertices: no common P can beat it.
    gains_l2
        ``{output: {input: gamma}}``.
    """

    certified: bool
    decay_rate: float | None
    reference_decay: float | None
    reference_slowest: float
    frozen_bound: float
    slowest_vertex: tuple[int, int, int, int]
    gains_l2: dict[str, dict[str, float | None]]
    P: np.ndarray | None
    representation_residual: float
    reason: str
    kappa: float
    min_decay: float
    solve_time: float
    system: RobustSystem = field(repr=False)
    l2: dict[str, dict[str, L2Gain]] = field(repr=False, default_factory=dict)

    @property
    def polytope(self) -> RatioPolytope:
        return self.system.polytope

    def table(self) -> str:
        """Human-readable report."""
        pt = self.polytope
        rs = self.system
        lines = [
            f"box: {pt.box.label()}" + (f" ({pt.box.description})" if pt.box.description else ""),
            f"polytope: {pt.kind} of the ratios {', '.join(RATIO_NAMES)}: {pt.points.shape[0]} "
            f"points x {len(set(map(tuple, rs.index[:, 1:])))} membership vertices (i,j,k) "
            f"= {rs.index.shape[0]} vertices",
            f"{'ratio':>8} {'nominal':>10} {'lower':>10} {'upper':>10}",
        ]
        for name, nom, lo, hi in zip(RATIO_NAMES, pt.nominal, pt.lower, pt.upper, strict=True):
            lines.append(f"{name:>8} {nom:10.4g} {lo:10.4g} {hi:10.4g}")
        frac = pt.log_volume_fraction
        lines.append(
            f"image of the physical box / ratio box (log volume): {frac:.3g}"
            + (" (the image has fewer dimensions than the varying ratios)" if frac == 0 else "")
        )

        def rate(x: float | None) -> str:
            return "none" if x is None else f"{x:.4f} 1/s"

        c, i, j, k = self.slowest_vertex
        lines += [
            "",
            f"decay rate, error loop (e_t,x_I,e_s,e_f): {rate(self.decay_rate)}",
            f"frozen-vertex bound on it              : {self.frozen_bound:.4f} 1/s "
            f"(point {c}, vertex ({i + 1},{j + 1},{k + 1}); ratios / nominal: "
            + ", ".join(f"{v:.3g}" for v in pt.points[c] / pt.nominal)
            + ")",
            "reference model (5), open loop, not certified by the gains: slowest frozen "
            f"eigenvalue {self.reference_slowest:+.4f} 1/s, common quadratic Lyapunov "
            "function under arbitrary memberships: "
            + ("none" if self.reference_decay is None else f"rate {self.reference_decay:.4f}"),
            f"representation residual                : {self.representation_residual:.2e}",
            "",
            "L2-gain bounds of the error loop (rows: outputs, columns: inputs):",
            f"{'output':>12} " + " ".join(f"{w:>10}" for w in INPUTS),
        ]
        fixed = False
        for out, row in self.gains_l2.items():
            cells = []
            for w, g in row.items():
                res = self.l2.get(out, {}).get(w)
                mark = "*" if res is not None and "fixed P" in res.states else ""
                fixed = fixed or bool(mark)
                cells.append("no bound" if g is None else f"{g:.4g}{mark}")
            lines.append(f"{out:>12} " + " ".join(f"{c:>10}" for c in cells))
        if fixed:
            lines.append("* fixed-P bound (the decay certificate's P scaled; the SDP found none)")
        lines += [
            f"kappa={self.kappa:g} time={self.solve_time:.2f} s",
            ("verdict: certified: " if self.certified else "verdict: not certified: ")
            + self.reason,
        ]
        return "\n".join(lines)

    def summary(self) -> dict[str, object]:
        """JSON-friendly summary."""
        return {
            "certified": self.certified,
            "decay_rate": self.decay_rate,
            "reference_decay": self.reference_decay,
            "reference_slowest": self.reference_slowest,
            "frozen_bound": self.frozen_bound,
            "l2_gains": self.gains_l2,
            "polytope": self.polytope.kind,
            "points": int(self.polytope.points.shape[0]),
            "vertices": int(self.system.index.shape[0]),
            "log_volume_fraction": self.polytope.log_volume_fraction,
            "representation_residual": self.representation_residual,
            "kappa": self.kappa,
            "reason": self.reason,
        }


def certify_box(
    ts_model: TSModel,
    gains: Gains,
    box: ParamBox,
    nominal: Params,
    polytope: str = "box",
    observer: str = "corrected",
    kappa: float = KAPPA,
    min_decay: float = 0.0,
    l2: bool = True,
    screen: bool = False,
) -> RobustCertificate:
    """Certify gains over a box of plants (see the module docstring).

    Parameters
    ----------
    ts_model
        The design model the observer and controller are built on.
    gains
        Observer (7) and controller (8) gains.
    box, nominal
        Relative box of physical parameters around the plant ``nominal``.
    polytope
        ``"box"`` (ratio box) or ``"hull"`` (hull of the corner images).
    observer
        ``"corrected"`` or ``"printed"`` (7); the derivative is the model-based one.
    kappa
        Bound on the condition number of the decay certificate's P.
    min_decay
        Error-loop decay rate [1/s] required for the verdict.
    l2
        Also compute the L2-gain bounds (they are the whole-loop stability certificate).
    screen
        Check the decay LMI at ``min_decay`` first (one feasibility problem) and bisect
        only when it holds (:func:`robust_decay`'s ``at``); a rejected loop then has no
        rate (``decay_rate`` None, reason "< target").
    """
    t0 = time.perf_counter()
    pt = ratio_polytope(box, nominal, polytope)
    rs = build_robust_system(ts_model, gains, pt, observer)
    resid = representation_residual(ts_model, gains, rs)
    eig_max = np.array([np.linalg.eigvals(a).real.max() for a in rs.A])
    worst = int(np.argmax(eig_max))
    frozen = -float(eig_max[worst])
    screened = screen and min_decay > 0
    dec = robust_decay(rs.A, kappa=kappa, at=min_decay if screened else None)
    ref = max_decay(ts_model.A, kappa=kappa)
    c, i, j, k = (int(x) for x in rs.index[worst])
    if frozen <= 0:
        reason = (
            f"the frozen loop at polytope point {c}, vertex ({i + 1},{j + 1},{k + 1}) has an "
            f"eigenvalue {-frozen:+.3e} >= 0: no common Lyapunov matrix exists"
        )
    elif dec.decay_rate is None and screened:
        reason = (
            f"certified decay rate < target {min_decay:g} 1/s (the decay LMI at the target "
            f"rate with condition number <= {kappa:g} is infeasible; not bisected)"
        )
    elif dec.decay_rate is None:
        reason = (
            "every vertex is stable but no common quadratic Lyapunov matrix with condition "
            f"number <= {kappa:g} was found for the error loop"
        )
    elif dec.decay_rate < min_decay:
        reason = (
            f"certified decay rate {dec.decay_rate:.4f} 1/s is below the required {min_decay:g} 1/s"
        )
    elif resid > 1e-9:
        reason = f"the vertex representation is not exact for these gains (residual {resid:.1e})"
    else:
        reason = (
            f"common P over {rs.index.shape[0]} vertices, decay rate {dec.decay_rate:.4f} 1/s, "
            "re-checked in numpy"
        )
    certified = (
        frozen > 0 and dec.decay_rate is not None and dec.decay_rate >= min_decay and resid <= 1e-9
    )
    cert = RobustCertificate(
        certified=bool(certified),
        decay_rate=dec.decay_rate,
        reference_decay=ref.decay_rate,
        reference_slowest=float(max(np.linalg.eigvals(a).real.max() for a in ts_model.A)),
        frozen_bound=frozen,
        slowest_vertex=(c, i, j, k),
        gains_l2={},
        P=dec.P,
        representation_residual=resid,
        reason=reason,
        kappa=kappa,
        min_decay=min_decay,
        solve_time=time.perf_counter() - t0,
        system=rs,
    )
    return add_l2(cert) if l2 and dec.decay_rate is not None else cert


def add_l2(cert: RobustCertificate, remainder: bool = True) -> RobustCertificate:
    """``cert`` with the L2-gain bounds of :func:`l2_gain` from every input of
    :data:`INPUTS` to every output of :data:`OUTPUTS` and to the remainder :data:`REMAINDER`
    of the equivalent fault (:func:`l2_gain_output`) (the robust design adds them to the
    certificate of its search instead of certifying the decay again). Where the SDP finds
    no re-checked bound, the fixed-P bound of :func:`l2_gain_fixed_p` with the decay
    certificate's ``P`` is reported (``states`` says so; more conservative, still sound).
    ``remainder=False`` leaves out the :data:`REMAINDER` row (the robust design does: about
    half of the L2 time on the +-20 % hull; ``ftc certify --box`` on its gains adds it)."""
    t0 = time.perf_counter()
    rs = cert.system
    gl2: dict[str, dict[str, float | None]] = {}
    l2res: dict[str, dict[str, L2Gain]] = {}
    for out, cz in rs.output_rows().items():
        gl2[out], l2res[out] = {}, {}
        start = np.zeros(0, dtype=int)
        for w in INPUTS:
            t0_w = time.perf_counter()
            res = l2_gain(rs.A, getattr(rs, "B" + w), cz, cert.kappa, start)
            if res.gamma is None and cert.P is not None:  # the decay's P, scaled (sound)
                g = l2_gain_fixed_p(rs.A, getattr(rs, "B" + w), cz, cert.P)
                dt = time.perf_counter() - t0_w
                res = replace(res, gamma=g, states="error loop, fixed P", solve_time=dt)
            gl2[out][w], l2res[out][w] = res.gamma, res
            start = np.union1d(start, res.active)
    if remainder and rs.Cr.shape[0] == rs.A.shape[0]:  # the equivalent fault's remainder
        gl2[REMAINDER], l2res[REMAINDER] = {}, {}
        start = np.zeros(0, dtype=int)  # chained over the inputs, as for the other outputs
        for w in INPUTS:
            res = l2_gain_output(rs.A, getattr(rs, "B" + w), rs.Cr, rs.Dr[w], cert.kappa, start)
            gl2[REMAINDER][w], l2res[REMAINDER][w] = res.gamma, res
            start = np.union1d(start, res.active)
    infeasible = [f"{o}<-{w}" for o, row in gl2.items() for w, g in row.items() if g is None]
    reason = cert.reason
    if cert.certified and infeasible:
        reason += f"; no L2 bound found for {', '.join(infeasible)} (solver)"
    return replace(
        cert,
        gains_l2=gl2,
        l2=l2res,
        reason=reason,
        solve_time=cert.solve_time + time.perf_counter() - t0,
    )


def export_payload(cert: RobustCertificate) -> dict[str, object]:
    """``--export`` JSON of a robust certificate: polytope, every vertex's matrices, P."""
    rs = cert.system
    return {
        "kind": "robust",
        "state_order": list(rs.state_order),
        "index_base": 0,
        "index_meaning": ["polytope point", "plant i", "controller j", "observer k"],
        "inputs": list(INPUTS),
        "outputs": [*OUTPUTS, REMAINDER],
        "remainder": f"{REMAINDER} = f_eq - fhat = Cr zeta + sum_w Dr<w> w",
        "observer": rs.observer,
        "derivative": "model",
        "polytope": cert.polytope.to_json(),
        "vertices": [
            {
                "index": [int(v) for v in rs.index[n]],
                "A": rs.A[n].tolist(),
                "Bxr": rs.Bxr[n].tolist(),
                "Bu": rs.Bu[n].tolist(),
                "Bd": rs.Bd[n].tolist(),
                "Bf": rs.Bf[n].tolist(),
                "Bfdot": rs.Bfdot[n].tolist(),
                "Cr": rs.Cr[n].tolist(),
                **{"Dr" + w: rs.Dr[w][n].tolist() for w in INPUTS},
                "Aref": rs.Aref[n].tolist(),
                "Bref": rs.Bref[n].tolist(),
            }
            for n in range(rs.index.shape[0])
        ],
        "decay_rate": cert.decay_rate,
        "P": None if cert.P is None else cert.P.tolist(),
        "l2_P": {
            o: {w: (None if g.P is None else g.P.tolist()) for w, g in row.items()}
            for o, row in cert.l2.items()
        },
        "certificate": cert.summary(),
    }
