"""The certificate's bound on the remainder ``r_f = f_eq - fhat`` of the equivalent
actuator-channel fault.

References: the linear bounded-real LMI against the same LMI written in cvxpy, its numpy
re-check, and the H-infinity norm of ``C (j w I - A)^-1 B + D`` by a frequency sweep (no
LMI) at the vertices and at seeded convex combinations of them (frozen systems); the
remainder's output row against the metric's definition (``f_eq = f`` on the design plant;
with only Ktau off, ``D = 0`` and ``b`` of :func:`ftc.suite.batch.fault_map`, and
``u_act`` recovered from the plant row ``B_p u_act = x' - A_p x - R d`` of the loop);
the box certificate's bound against frozen loops inside the box.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest

from ftc.config.box import load_box
from ftc.model.params import Params
from ftc.model.ts import build_ts_model
from ftc.synthesis.design import design_gains
from ftc.synthesis.lmi_direct import bounded_real_linear
from ftc.synthesis.robust import (
    INPUTS,
    REMAINDER,
    blended_loop,
    certify_box,
    l2_gain_output,
    output_block,
    plant_from_ratios,
    ratios,
)


def _hinf(A, B, C, D) -> float:
    w = np.concatenate([[0.0], np.logspace(-3, 3, 3000)])
    G = C @ np.linalg.solve(1j * w[:, None, None] * np.eye(A.shape[0]) - A, B) + D
    return float(np.linalg.svd(G, compute_uv=False).max())


def _vertices(seed: int, V: int = 4, n: int = 4, nw: int = 2):
    rng = np.random.default_rng(seed)
    A0 = rng.normal(size=(n, n))
    A0 -= (np.linalg.eigvals(A0).real.max() + 1.0) * np.eye(n)
    A = A0 + 0.2 * rng.normal(size=(V, n, n))
    B = rng.normal(size=(V, n, nw))
    C = rng.normal(size=(1, n)) + 0.3 * rng.normal(size=(V, 1, n))
    D = rng.normal(size=(V, 1, nw))
    return A, B, C, D


def test_linear_bounded_real_matches_cvxpy_and_bounds_hinf():
    A, B, C, D = _vertices(7)
    n, nw, nz = A.shape[1], B.shape[2], C.shape[1]
    eps, kappa = 1e-6, 1e6
    found = bounded_real_linear(A, B, C, D, kappa, eps)
    assert found is not None
    P_d, g_d = found
    P = cp.Variable((n, n), symmetric=True)
    g = cp.Variable(nonneg=True)
    cons = [P >> eps * np.eye(n), P << kappa * np.eye(n)]
    for a, b, c, d in zip(A, B, C, D, strict=True):
        M = cp.bmat(
            [
                [a.T @ P + P @ a, P @ b, c.T],
                [b.T @ P, -g * np.eye(nw), d.T],
                [c, d, -g * np.eye(nz)],
            ]
        )
        cons.append((M + M.T) / 2 << -eps * np.eye(n + nw + nz))
    cp.Problem(cp.Minimize(g), cons).solve(solver=cp.CLARABEL)
    assert abs(g_d - g.value) <= 1e-4 * max(1.0, g.value)
    # the active-set wrapper: its gamma passes the numpy re-check at every vertex and is
    # not below the H-infinity norm of any vertex or seeded convex combination
    res = l2_gain_output(A, B, C, D, kappa)
    assert res.gamma is not None and res.P is not None
    assert np.all(output_block(A, B, C, D, res.P, res.gamma) < 0)
    rng = np.random.default_rng(11)
    for _ in range(20):
        lam = rng.dirichlet(np.ones(A.shape[0]))
        mats = [np.einsum("v,v...->...", lam, M) for M in (A, B, C, D)]
        assert _hinf(*mats) <= res.gamma
    assert res.gamma <= 1.01 * g_d + 1e-6


def test_remainder_row_is_the_metric_definition():
    """Design plant: ``r_f = e_f`` exactly; Ktau at 80 %: ``r_f = (b - 1) u_act + e_f``
    with ``b = 0.8`` and ``u_act`` from the plant row of the loop."""
    from ftc.suite.batch import fault_map

    ts = build_ts_model(Params(), "full")
    g = design_gains(ts, params=Params())
    i_f = 2 * 4 + g.H_int.shape[0]  # zeta = (e_t, x_I, e_s, e_f)
    mu = np.array([0.7, 0.3])
    nom = blended_loop(ts, g, ratios(Params()), mu)
    ef = np.zeros(nom["A"].shape[1])
    ef[i_f] = 1.0
    np.testing.assert_allclose(nom["Cr"][0], ef, atol=1e-9)
    for w in INPUTS:
        np.testing.assert_allclose(nom["Dr" + w], 0.0, atol=1e-9)
    plant = Params().scaled({"Ktau": 0.8})
    r = ratios(plant)
    lp = blended_loop(ts, g, r, mu)

    class _S:  # what fault_map reads of a scenario
        params, outputs = plant, "full"

    (D,), (b,) = fault_map([_S()], [ts])
    assert np.abs(D).max() < 1e-12 and abs(b - 0.8) < 1e-12
    n = 4
    Ap, Bp = plant_from_ratios(r, float(mu @ np.array([ts.hi, ts.lo])))
    Am, Bm, R = (np.einsum("i,i...->...", mu, M) for M in (ts.A, ts.B, ts.R))
    Et = np.zeros((n, lp["A"].shape[1]))
    Et[:, :n] = np.eye(n)
    pinv = np.linalg.pinv(Bp)
    # B_p u_act = x' - A_p x - R d, x = x_r - e_t, x' = A_m x_r + B_m u - e_t'
    u_act = {"zeta": pinv @ (Ap @ Et - lp["A"][:n])}
    u_act["xr"] = pinv @ (Am - lp["Bxr"][:n] - Ap)
    u_act["u"] = pinv @ (Bm - lp["Bu"][:n])
    u_act["d"] = pinv @ (-lp["Bd"][:n] - R)
    u_act["f"] = pinv @ (-lp["Bf"][:n])
    u_act["fdot"] = pinv @ (-lp["Bfdot"][:n])
    np.testing.assert_allclose(lp["Cr"], (b - 1) * u_act["zeta"] + ef[None], atol=1e-9)
    for w in INPUTS:
        np.testing.assert_allclose(lp["Dr" + w], (b - 1) * u_act[w], atol=1e-9)


@pytest.mark.parametrize("outputs", ["full"])
def test_box_remainder_bound_holds_at_frozen_points(outputs):
    """A small box: the certificate's r_f bounds are not below the H-infinity norm of the
    frozen loop (plant and memberships fixed) at seeded points inside the box."""
    ts = build_ts_model(Params(), outputs)
    g = design_gains(ts, params=Params())
    box = load_box("k = 0.1, Ktau = 0.1")
    cert = certify_box(ts, g, box, Params(), polytope="box")
    row = cert.gains_l2[REMAINDER]
    assert set(row) == set(INPUTS)
    rng = np.random.default_rng(4)
    for _ in range(6):
        fac = {k: rng.uniform(*box.factors[k]) for k in box.factors}
        mu1 = rng.uniform()
        loop = blended_loop(ts, g, ratios(Params().scaled(fac)), np.array([mu1, 1 - mu1]))
        for w in INPUTS:
            gam = row[w]
            assert gam is not None
            hinf = _hinf(loop["A"], loop["B" + w], loop["Cr"], loop["Dr" + w])
            assert hinf <= gam * (1 + 1e-9) + 1e-12, (w, hinf, gam)


def test_output_bound_with_initial_condition_holds_on_a_simulated_run():
    """``||z||_[0,T] <= gamma ||w||_[0,T] + sqrt(gamma zeta0^T P zeta0)`` for a frozen
    convex combination of the vertices, simulated with scipy's ODE solver."""
    from scipy.integrate import solve_ivp

    A, B, C, D = _vertices(9)
    res = l2_gain_output(A, B, C, D)
    assert res.gamma is not None and res.P is not None
    lam = np.random.default_rng(2).dirichlet(np.ones(A.shape[0]))
    a, b, c, d = (np.einsum("v,v...->...", lam, M) for M in (A, B, C, D))
    z0 = np.array([1.0, -0.5, 0.3, 0.2])

    def w(t):
        return np.array([np.sin(1.3 * t), np.sign(np.sin(0.4 * t))])

    def rhs(t, s):
        return np.r_[a @ s[:-2] + b @ w(t), (c @ s[:-2] + d @ w(t)) ** 2, w(t) @ w(t)]

    T = 12.0
    sol = solve_ivp(rhs, (0, T), np.r_[z0, 0.0, 0.0], rtol=1e-9, atol=1e-11, max_step=0.01)
    z2, w2 = np.sqrt(sol.y[-2, -1]), np.sqrt(sol.y[-1, -1])
    bound = res.gamma * w2 + np.sqrt(res.gamma * z0 @ res.P @ z0)
    assert z2 <= bound
    # and the bound is not vacuous here: within a factor 20 of the measured norm
    assert bound < 20 * z2
