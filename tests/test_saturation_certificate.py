"""The certificate under a voltage limit (``ftc certify --voltage-limit``), against
independent references: the saturated loop's own equations written out here and integrated
with scipy (the robot's (123), the reference model (5), the observer (7), the fault estimate
and the law (8) with the limiter, the drive's clip after the fault and back-calculation
anti-windup; nothing from ``ftc.synthesis``), and the LMI blocks re-assembled from the
exported numbers and checked with numpy eigenvalues."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ftc.cli import main
from ftc.control.gains import save_gains
from ftc.model.params import Params
from ftc.model.ts import build_ts_model
from ftc.synthesis.design import design_gains
from ftc.synthesis.saturation import saturated_loop, solve_region

V_LIM, REF, FAULT = 0.3, 0.1, 0.1


@pytest.fixture(scope="module")
def design():
    ts = build_ts_model(None, "full")
    return ts, design_gains(ts)


def back_calculation(g):
    """The default anti-windup rule of the law: K_I E_aw = 1 / T_t with T_t = 0.1 s."""
    return np.linalg.pinv(g.KI.mean(axis=0)) / 0.1


# ---- the saturated loop written out (independent of ftc.synthesis) -----------------------


def loop_rhs(ts, g, V, E_aw, f, u_of_t, n_traj, out_uf=None):
    """Right-hand side of the saturated loop for ``n_traj`` stacked trajectories.

    Per trajectory: plant x (123), reference x_r (5), observer z (7), fhat, x_I;
    ``E_aw`` (n_traj, nI, p). The limiter ``u_c = sat_V(u_f)`` feeds the observer and the
    fault estimate; the plant receives ``sat_V(u_c + f)``.
    """
    p = Params()
    C, T2 = g.C, g.T2
    lo, hi = ts.lo, ts.hi

    def rhs(t, s):
        S = s.reshape(n_traj, 14)
        x, xr, z, fh, xI = S[:, :4], S[:, 4:8], S[:, 8:12], S[:, 12:13], S[:, 13:14]
        th = x[:, 2]
        safe = np.where(np.abs(th) < 1e-12, 1.0, th)
        xi = np.clip(np.where(np.abs(th) < 1e-12, 1.0, np.sin(safe) / safe), lo, hi)
        mu = np.stack([(xi - lo) / (hi - lo), (hi - xi) / (hi - lo)], axis=1)

        def bl(M):
            return np.einsum("bi,i...->b...", mu, M)

        def mv(M, v):
            return np.einsum("bij,bj->bi", M, v)

        A, B, N, G, L, Phi = bl(ts.A), bl(ts.B), bl(g.N), bl(g.G), bl(g.L), bl(g.Phi)
        KP, KI, KD, Kf = bl(g.KP), bl(g.KI), bl(g.KD), bl(g.Kf)
        u = np.full((n_traj, 1), u_of_t(t))
        y = x @ C.T
        xhat = z + y @ T2.T
        ey = y - xhat @ C.T
        eyr = xr @ C.T - y
        xr_d = mv(A, xr) + mv(B, u)
        # (8) with the model-based derivative: e_yr' ~ C (x_r' - A xhat - B (u_f + fhat))
        d_est = (xr_d - mv(A, xhat) - mv(B, u + fh)) @ C.T
        Dl = np.eye(1)[None] + np.einsum("bpm,mn,bnq->bpq", KD, C, B)
        v = (mv(KP, eyr) + mv(KI, xI) + mv(KD, d_est) - mv(Kf, fh)) / Dl[:, :, 0]
        uf = u + v
        uc = np.clip(uf, -V, V)
        up = np.clip(uc + f, -V, V)
        if out_uf is not None:
            out_uf.append(np.abs(uf).max())
        tm, wm, tl, wl = x.T
        x_d = np.stack(
            [
                wm,
                (p.k * (tl - tm) - p.Bv * wm + p.Ktau * up[:, 0]) / p.Jm,
                wl,
                (p.k * (tm - tl) - p.m * p.g * p.h * np.sin(tl)) / p.Jl,
            ],
            axis=1,
        )
        z_d = mv(N, z) + mv(G, uc) + mv(L, y) + mv(G, fh)
        ey_d = x_d @ C.T - (z_d + (x_d @ C.T) @ T2.T) @ C.T
        fh_d = np.einsum("pq,bq->bp", g.Gamma, mv(Phi, ey_d + g.sigma * ey))
        xI_d = eyr @ g.H_int.T + np.einsum("bqp,bp->bq", E_aw, uc - uf)
        return np.concatenate([x_d, xr_d, z_d, fh_d, xI_d], axis=1).ravel()

    return rhs


def simulate(ts, g, V, E_aw, f, u_of_t, zeta0, T, t_eval, out_uf=None):
    """Integrate the loop from error states ``zeta0`` (x_r(0) = 0); the errors over time."""
    n = zeta0.shape[0]
    et, xI, es, ef = zeta0[:, :4], zeta0[:, 4:5], zeta0[:, 5:9], zeta0[:, 9:10]
    x = -et
    xhat = x - es
    s0 = np.concatenate([x, np.zeros((n, 4)), xhat - x @ g.T2.T, f - ef, xI], axis=1)
    E = np.broadcast_to(np.asarray(E_aw, dtype=float), (n, 1, 1))
    sol = solve_ivp(loop_rhs(ts, g, V, E, f, u_of_t, n, out_uf), (0.0, T), s0.ravel(),
                    t_eval=t_eval, method="LSODA", rtol=1e-8, atol=1e-10)  # fmt: skip
    assert sol.status == 0, sol.message
    S = sol.y.T.reshape(len(sol.t), n, 14)
    x, xr, z, fh, xI = S[..., :4], S[..., 4:8], S[..., 8:12], S[..., 12:13], S[..., 13:14]
    xhat = z + x @ g.T2.T
    return np.concatenate([xr - x, xI, x - xhat, f - fh], axis=-1)


def quad(P, Z):
    return np.einsum("...i,ij,...j->...", Z, P, Z)


# ---- tests --------------------------------------------------------------------------------


def test_boundary_points_stay_inside_and_converge(design):
    """Seeded points on the certified ellipsoid's boundary, with |u| <= r and the constant
    fault at the limit of the certificate: V = zeta^T P zeta never leaves 1, decays at
    least at the certified rate, and the limiter is really active."""
    ts, g = design
    E = back_calculation(g)
    loop = saturated_loop(ts, g, V_LIM, E)
    reg = solve_region(loop, REF, FAULT, alpha=0.1)
    assert reg is not None
    P, W = reg.P, reg.W
    rng = np.random.default_rng(7)
    d = rng.standard_normal((4, 10))
    # plus the directions where the command is largest: W K^T (and its negative)
    kdir = (W @ loop.K[0].T).T
    d = np.vstack([d, kdir, -kdir])
    d /= np.sqrt(quad(P, d))[:, None]
    T = 20.0
    t = np.linspace(0.0, T, 201)
    uf_max: list[float] = []
    Z = simulate(ts, g, V_LIM, E, FAULT, lambda s: REF * math.sin(1.5 * s), d, T, t, uf_max)
    Vt = quad(P, Z)
    assert np.allclose(Vt[0], 1.0)
    assert Vt.max() <= 1.0 + 1e-6  # invariant
    bound = np.exp(-2 * reg.decay_rate * t)[:, None]
    assert np.all(Vt <= bound * (1 + 1e-5) + 1e-9)  # V' <= -2 alpha V
    assert Vt[-1].max() < 5e-3  # converging
    assert max(uf_max) > 1.5 * V_LIM  # the limiter did clip: not a linear-loop check


def test_outside_the_region_the_loop_diverges(design):
    """Search outside the region: initial link-angle errors of 3 and 4.5 rad (the link past
    the top). Without anti-windup the loop winds up and the link spins away (3 rad); with
    the back-calculation gain it recovers from 3 rad, and from 4.5 rad it settles a turn
    away instead of converging. Both points lie far outside the certified ellipsoid."""
    ts, g = design
    E = back_calculation(g)
    reg = solve_region(saturated_loop(ts, g, V_LIM, E), 0.0, 0.0, alpha=0.1)
    reg0 = solve_region(saturated_loop(ts, g, V_LIM, np.zeros((1, 1))), 0.0, 0.0, alpha=0.1)
    assert reg is not None and reg0 is not None
    z = np.zeros((2, 10))
    z[:, [0, 2]] = [[-3.0, -3.0], [-4.5, -4.5]]  # x = -e_t: rotor and link at 3 / 4.5 rad
    assert quad(reg.P, z).min() > 10 and quad(reg0.P, z[:1]).min() > 10
    t = np.linspace(0.0, 30.0, 31)
    Z0 = simulate(ts, g, V_LIM, np.zeros((1, 1)), 0.0, lambda s: 0.0, z[:1], 30.0, t)
    assert np.abs(Z0[:, 0, 2]).max() > 10.0  # the link spun away: |theta_l| > 10 rad
    assert np.abs(Z0[:, 0, 4]).max() > 50.0  # the integral wound up
    Z1 = simulate(ts, g, V_LIM, E, 0.0, lambda s: 0.0, z, 30.0, t)
    assert np.abs(Z1[-1, 0]).max() < 1e-3  # 3 rad: recovered with anti-windup
    assert abs(Z1[-1, 1, 2]) > 3.0  # 4.5 rad: the link stays a turn away, not at 0


def reassemble_blocks(vert, reg, alpha):
    """The decay LMI's blocks at one vertex from the exported numbers alone."""
    A, B1, B2 = (np.array(vert[k]) for k in ("A", "B1", "B2"))
    W, Y, S = np.array(reg["W"]), np.array(reg["Y"]), np.array(reg["S"])
    s1, s2 = np.diag(S[0]), np.diag(S[1])
    m12, m13 = B1 @ s1 + Y[0].T, B2 @ s2 + Y[1].T
    return np.block(
        [[A @ W + W @ A.T + 2 * alpha * W, m12, m13], [m12.T, -2 * s1, -s1], [m13.T, -s1, -2 * s2]]
    )


@pytest.fixture(scope="module")
def cli_run(design, tmp_path_factory):
    _, g = design
    d = tmp_path_factory.mktemp("sat")
    gains = d / "gains.json"
    save_gains(g, gains)
    exp, out = d / "sat.json", d / "gains_aw.json"
    rc = main(["certify", str(gains), "--voltage-limit", str(V_LIM), "--reference", str(REF),
               "--export", str(exp), "--design-anti-windup", str(out)])  # fmt: skip
    return rc, json.loads(exp.read_text()), json.loads(out.read_text())


def test_cli_export_rechecked_in_numpy(cli_run):
    """Every exported region: P = W^-1 > 0, the decay LMI's eigenvalues < 0 at every vertex
    at the reported decay rate, the sector inclusion |(K_v - G_s) zeta| <= V - w_bar_s on
    the ellipsoid, and the fault step it claims inside it."""
    rc, exp, gains_aw = cli_run
    assert rc == 0 and exp["kind"] == "saturation" and exp["certificate"]["certified"]
    assert len(exp["vertices"]) == 8
    for name in ("asked", "max_fault", "max_reference"):
        reg = exp["regions"][name]
        W, P, Y = np.array(reg["W"]), np.array(reg["P"]), np.array(reg["Y"])
        assert np.allclose(P @ W, np.eye(10), atol=1e-6)
        assert np.linalg.eigvalsh(W).min() > 0
        for vert in exp["vertices"]:
            M = reassemble_blocks(vert, reg, reg["decay_rate"])
            assert np.linalg.eigvalsh((M + M.T) / 2).max() < 0
            K, kf = np.array(vert["K"]), float(np.array(vert["k_f"]).ravel()[0])
            w1 = reg["reference"] + abs(kf) * reg["fault"]
            w2 = reg["reference"] + abs(1 + kf) * reg["fault"]
            for s, wbar in enumerate((w1, w2)):
                R = K @ W - Y[s]
                assert float((R @ P @ R.T)[0, 0]) <= (V_LIM - wbar) ** 2 * (1 + 1e-7)
        assert reg["fault"] ** 2 * P[9, 9] <= 1 + 1e-7
    # the designed gain is the one the exported B1 carries (x_I row = -E_aw)
    E = np.array(gains_aw["anti_windup"])
    assert E.shape == (1, 1)
    for vert in exp["vertices"]:
        assert np.isclose(np.array(vert["B1"])[4, 0], -E[0, 0])
    assert exp["certificate"]["max_fault"] > 0.05
    assert exp["certificate"]["max_reference"] > REF


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--voltage-limit", "-1"], "--voltage-limit"),
        (["--voltage-limit", "0"], "--voltage-limit"),
        (["--voltage-limit", "nan"], "--voltage-limit"),
        (["--voltage-limit", "inf"], "--voltage-limit"),
        (["--voltage-limit", "0.1", "--reference", "0.1"], "below --voltage-limit"),
        (["--voltage-limit", "0.3", "--fault", "-0.1"], "--fault"),
        (["--voltage-limit", "0.3", "--anti-windup", "x"], "--anti-windup"),
        (["--voltage-limit", "0.3", "--anti-windup", "1,2"], "--anti-windup"),
        (["--voltage-limit", "0.3", "--box", "all = 0.1"], "--box"),
        (["--voltage-limit", "0.3", "--derivative", "ideal"], "model-based"),
        (["--voltage-limit", "0.3", "--export", "x.json", "--design-anti-windup", "x.json"],
         "--export"),
    ],
)
def test_bad_voltage_limit_one_line(design, tmp_path, capsys, monkeypatch, argv, words):
    _, g = design
    gains = tmp_path / "g.json"
    save_gains(g, gains)
    monkeypatch.chdir(tmp_path)
    rc = main(["certify", str(gains), *argv])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and words in err and "Traceback" not in err


def test_voltage_limit_not_a_number(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["certify", "paper", "--voltage-limit", "abc"])
    assert exc.value.code == 2
    assert "--voltage-limit" in capsys.readouterr().err


def test_fault_not_certified_when_it_enters_the_error_system():
    """The paper's gains (K_f = 4.77, printed observer): the fault enters the error system
    linearly, so only f = 0 can be certified; asking for a fault is a one-line refusal."""
    from ftc import FTCError
    from ftc.control.gains import paper_gains
    from ftc.model.ts import printed_ts_model
    from ftc.synthesis.saturation import certify_saturation

    g = paper_gains()
    loop = saturated_loop(printed_ts_model("full"), g, 0.3, np.zeros((1, 1)), "printed")
    assert loop.fault_enters
    with pytest.raises(FTCError, match="f = 0 only"):
        certify_saturation(printed_ts_model("full"), g, 0.3, 0.1, 0.05, observer="printed")


def test_region_contains_agrees_with_p(design):
    ts, g = design
    reg = solve_region(saturated_loop(ts, g, V_LIM, back_calculation(g)), REF, 0.0)
    assert reg is not None
    z = np.zeros((3, 10))
    z[:, 2] = [0.5 * reg.beta, 0.999 * reg.beta, 1.01 * reg.beta]  # link-angle errors alone
    assert reg.contains(z).tolist() == [True, True, False]
    assert np.allclose(reg.level(z), z[:, 2] ** 2 * reg.P[2, 2])
