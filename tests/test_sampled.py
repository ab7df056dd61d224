"""The sampled-data loop at a control period: its one-period map against a loop simulated
independently (scipy's ODE solver for the plant under the held input, a hand-written RK4
for the software, basis vector by basis vector), its certificate against the maps'
eigenvalues and a numpy re-check of the LMI, and the continuous limit."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ftc import FTCError
from ftc.cli import main
from ftc.config.scenario import load_scenario
from ftc.control.gains import gains_from_json, load_gains, period_note, save_gains
from ftc.control.laws import rk4_affine
from ftc.model.ts import build_ts_model
from ftc.suite.batch import run_scenarios
from ftc.synthesis.certificate import max_decay
from ftc.synthesis.design import design_gains
from ftc.synthesis.error_system import blended_matrix
from ftc.synthesis.sampled import (
    Timing,
    build_sampled_loop,
    membership_points,
    period_map,
    rk4_matrices,
)
from ftc.synthesis.sampled_certificate import certify_sampled, residual_gain


@pytest.fixture(scope="module")
def design():
    ts = build_ts_model()
    return ts, design_gains(ts)


@pytest.fixture(scope="module")
def design_partial():
    ts = build_ts_model(outputs="partial")
    return ts, design_gains(ts)


def rk4_step(f, x, h):
    """Classical RK4, written out (the reference for the software's step)."""
    k1 = f(x)
    k2 = f(x + h / 2 * k1)
    k3 = f(x + h / 2 * k2)
    k4 = f(x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def simulated_map(ts, g, mu, Ts, dt, d_u, d_y):
    """One control period of the loop, simulated: raw state (x, x_r, z, q, x_I, past
    commands, past measurements), memberships frozen at ``mu``, u = f = d = 0. The plant
    is integrated by solve_ivp with the command held over each stretch; the software by
    one RK4 step of its own right-hand side. Returns the matrix whose column j is the
    state after one period from basis vector j."""
    A = np.einsum("i,ijk->jk", mu, ts.A)
    B = np.einsum("i,ijk->jk", mu, ts.B)
    keys = ("KP", "KI", "KD", "Kf", "N", "L", "G", "Phi")
    bl = {k: np.einsum("i,i...->...", mu, getattr(g, k)) for k in keys}
    C, T2 = g.C, g.T2
    GPhi = g.Gamma @ bl["Phi"]
    N_steps = round(Ts / dt)
    Du, ru = divmod(round(d_u * N_steps), N_steps)
    Dy, ry = divmod(round(d_y * N_steps), N_steps)
    lu, lw = Du + (ru > 0), Dy + (ry > 0)
    n, m = 4, C.shape[0]
    size = 3 * n + 2 + lu + m * lw

    def plant(t, xx, u_held):
        return A @ xx + B @ u_held

    def step(s):
        x, xr, z, q, xI = s[:4], s[4:8], s[8:12], s[12:13], s[13:14]
        ub = list(s[14 : 14 + lu])
        wb = [s[14 + lu + m * i : 14 + lu + m * (i + 1)] for i in range(lw)]
        # the measurement the controller reads
        if ry:
            y = wb[Dy]
        else:
            y = C @ x if Dy == 0 else wb[Dy - 1]
        xhat = z + T2 @ y
        ey = y - C @ xhat
        fhat = q + GPhi @ ey
        eyr = C @ xr - y
        # law (8), model-based derivative e_yr' = C(xr' - A xhat - B(u + fhat)) - C B v
        KD = bl["KD"]
        rhs = C @ (A @ xr - A @ xhat - B @ fhat)
        law = bl["KP"] @ eyr + bl["KI"] @ xI - bl["Kf"] @ fhat + KD @ rhs
        v = np.linalg.solve(np.eye(1) + KD @ C @ B, law)
        cmds = [v] + [np.array([c]) for c in ub]  # u_c[k], u_c[k-1], ...
        # plant: physics step by physics step, the command that has arrived held
        xs, sample = x.copy(), None
        for st in range(N_steps):
            u_st = cmds[Du + 1] if st < ru else cmds[Du]
            sol = solve_ivp(
                plant, (0, dt), xs, args=(u_st,), rtol=1e-12, atol=1e-14, method="DOP853"
            )
            xs = sol.y[:, -1]
            if ry and st + 1 == N_steps - ry:
                sample = C @ xs

        # software: z' = N z + G u_c + L y + G fhat(z, q), q' = sigma Gamma Phi e_y(z)
        def soft(w):
            xr_, z_, q_ = w[:4], w[4:8], w[8:9]
            ey_ = y - C @ (z_ + T2 @ y)
            fh = q_ + GPhi @ ey_
            dz = bl["N"] @ z_ + bl["G"] @ v + bl["L"] @ y + bl["G"] @ fh
            return np.concatenate([A @ xr_, dz, g.sigma * GPhi @ ey_])

        w = rk4_step(soft, np.concatenate([xr, z, q]), Ts)
        new = [xs, w, xI + Ts * g.H_int @ eyr]
        if lu:
            new.append(np.concatenate([v, ub[:-1]]) if lu > 1 else v)
        if lw:
            newest = sample if ry else C @ x
            new.append(np.concatenate([newest, *wb[:-1]]))
        return np.concatenate(new)

    return np.stack([step(e) for e in np.eye(size)], axis=1)


@pytest.mark.parametrize(
    "Ts, d_u, d_y",
    [(0.01, 0.0, 0.0), (0.005, 1.0, 0.0), (0.01, 0.0, 1.0), (0.01, 1.3, 0.5)],
)
def test_map_against_simulated_loop(design, Ts, d_u, d_y):
    ts, g = design
    loop = build_sampled_loop(ts, g, Timing(Ts, 1e-3, d_u, d_y), points=1)
    mu = np.array([0.0, 1.0])
    M = simulated_map(ts, g, mu, Ts, 1e-3, d_u, d_y)
    xr = np.arange(4, 8)
    rest = np.setdiff1d(np.arange(M.shape[0]), xr)
    # the reference model runs open loop: nothing else feeds x_r
    assert np.abs(M[np.ix_(xr, rest)]).max() < 1e-12
    loop_eig = np.linalg.eigvals(M[np.ix_(rest, rest)])
    mine = np.linalg.eigvals(loop.A[1])
    assert loop.A.shape[1] == rest.size
    # spectral radius of the error loop, and every eigenvalue matched
    assert abs(np.abs(loop_eig).max() - np.abs(mine).max()) < 1e-9
    used = np.zeros(loop_eig.size, dtype=bool)
    for lam in mine:
        d = np.where(used, np.inf, np.abs(loop_eig - lam))
        k = int(np.argmin(d))
        assert d[k] < 1e-5, (lam, loop_eig)
        used[k] = True
    # and the reference block is its RK4 map
    assert np.allclose(M[np.ix_(xr, xr)], loop.A_ref[1], atol=1e-12)


def test_map_against_simulated_loop_partial_outputs(design_partial):
    """C = [I3 0]: the D term on theta_l (its model derivative is the estimate of omega_l),
    three measured outputs buffered for a fractional measurement delay."""
    ts, g = design_partial
    loop = build_sampled_loop(ts, g, Timing(0.01, 1e-3, 0.0, 0.5), points=1)
    M = simulated_map(ts, g, np.array([1.0, 0.0]), 0.01, 1e-3, 0.0, 0.5)
    rest = np.setdiff1d(np.arange(M.shape[0]), np.arange(4, 8))
    ref = np.abs(np.linalg.eigvals(M[np.ix_(rest, rest)])).max()
    assert abs(ref - np.abs(np.linalg.eigvals(loop.A[0])).max()) < 1e-9


def test_one_millisecond_is_slower_than_the_continuous_certificate(design):
    """The engine's default period (1 ms): the independently simulated loop decays at
    about 0.493 1/s at its slowest frozen vertex, not at the continuous certificate's 0.549
    (the fault channel's 100 1/s against the held measurement: docs/sampled.md)."""
    ts, g = design
    rates = []
    for mu in np.eye(2):
        M = simulated_map(ts, g, mu, 1e-3, 1e-3, 0.0, 0.0)
        rest = np.setdiff1d(np.arange(M.shape[0]), np.arange(4, 8))
        rates.append(-np.log(np.abs(np.linalg.eigvals(M[np.ix_(rest, rest)])).max()) / 1e-3)
    assert 0.49 < min(rates) < 0.50
    cert = certify_sampled(ts, g, Timing(1e-3))
    assert cert.decay_rate is not None and cert.decay_rate <= min(rates)
    assert cert.decay_rate > 0.99 * min(rates)


SCENARIO = """
name = "sampled_residual"
duration = 4.0
dt = 0.001
seed = 1

[controller]
enabled = true
gains = "design"
observer = "corrected"
derivative = "model"

[disturbance]
type = "none"

[metrics]
window_start = 1.0
"""


def test_reference_input_residual_against_mujoco(design, tmp_path):
    """The map's input path: with no fault and no disturbance the continuous loop tracks
    exactly (x_r cancels); what is left is the discretisation's. The one-period map at the
    vertex (theta_l stays below 0.05 rad: memberships within 1e-3 of it), iterated from
    rest with the default input 0.1 sin(1.5 t), gives the link tracking error the engine
    measures on the MuJoCo plant (the suite's engine, :func:`ftc.suite.batch.run_scenarios`)."""
    ts, g = design
    (tmp_path / "s.toml").write_text(SCENARIO)
    metrics = run_scenarios([load_scenario(tmp_path / "s.toml")], [g], record=False)[0].metrics
    pm = period_map(ts, g, np.array([1.0, 0.0]), Timing(1e-3))
    S = np.zeros(pm.raw.shape[0])
    w = np.zeros(pm.raw_w.shape[1])
    err = []
    for k in range(4000):
        w[0] = 0.1 * np.sin(1.5 * k * 1e-3)
        err.append(S[6] - S[2])  # theta_l of x_r minus theta_l of x
        S = pm.raw @ S + pm.raw_w @ w
    e = np.array(err[1000:])
    assert metrics["track_rms.theta_l"] > 1e-5  # nonzero: a discretisation effect
    assert np.sqrt(np.mean(e**2)) == pytest.approx(metrics["track_rms.theta_l"], rel=0.02)
    assert np.abs(e).max() == pytest.approx(metrics["track_max.theta_l"], rel=0.02)


def test_residual_gain_vanishes_with_the_period(design):
    """The reference input's residual in the tracking error is a discretisation effect: it
    is zero in the continuous loop and shrinks linearly with the period."""
    ts, g = design
    gain = {Ts: residual_gain(build_sampled_loop(ts, g, Timing(Ts, dt=Ts), points=1)).max()
            for Ts in (1e-3, 1e-4)}  # fmt: skip
    assert 0 < gain[1e-4] < gain[1e-3] / 5


def test_exact_software_option(design):
    """``software="exact"``: the reference model's block is the matrix exponential, and at
    1 ms the loop differs from RK4's by less than 1e-5 1/s in its spectral bound."""
    from scipy.linalg import expm

    ts, g = design
    ex = build_sampled_loop(ts, g, Timing(0.01, software="exact"), points=1)
    assert np.allclose(ex.A_ref[0], expm(ts.A[0] * 0.01), rtol=1e-12, atol=1e-14)
    rates = [
        -np.log(build_sampled_loop(ts, g, Timing(1e-3, software=sw), points=1)
                .spectral_radius().max()) / 1e-3
        for sw in ("rk4", "exact")
    ]  # fmt: skip
    assert abs(rates[0] - rates[1]) < 1e-5
    with pytest.raises(FTCError, match="software"):
        Timing(0.01, software="euler")


def test_rk4_matrices_are_the_engines_step():
    rng = np.random.default_rng(3)
    M, c, x = rng.normal(size=(6, 6)), rng.normal(size=6), rng.normal(size=6)
    Phi, Psi = rk4_matrices(M, 0.03)
    ref = rk4_affine(M[None], c[None], x[None], 0.03)[0]
    assert np.allclose(Phi @ x + Psi @ c, ref, rtol=1e-13, atol=1e-13)


def test_certificate_against_eigenvalues_and_numpy(design):
    ts, g = design
    Ts = 0.005
    cert = certify_sampled(ts, g, Timing(Ts))
    assert cert.certified and cert.rho is not None and cert.P is not None
    sr = np.array([np.abs(np.linalg.eigvals(a)).max() for a in cert.loop.A])
    assert np.allclose(sr, cert.spectral_radius)
    assert cert.rho >= sr.max()
    assert abs(cert.decay_rate + np.log(cert.rho) / Ts) < 1e-12
    # numpy re-check of the LMI at every map, written out
    P = cert.P
    assert np.allclose(P, P.T) and np.linalg.eigvalsh(P)[0] >= 1 - 1e-6
    for a in cert.loop.A:
        assert np.linalg.eigvalsh(a.T @ P @ a - cert.rho**2 * P)[-1] < 0
    # the certified rate is within the bisection's tolerance of the spectral bound here
    assert cert.decay_rate <= cert.rate_bound
    assert cert.decay_rate > 0.99 * cert.rate_bound


def test_continuous_limit(design):
    ts, g = design
    mus = membership_points(2, 11)
    cont = max_decay(np.stack([blended_matrix(ts, g, mu) for mu in mus])).decay_rate
    rates = {}
    for Ts in (1e-3, 1e-4):
        rates[Ts] = certify_sampled(ts, g, Timing(Ts, dt=Ts)).decay_rate
        loop = build_sampled_loop(ts, g, Timing(Ts, dt=Ts), points=1)
        D = (loop.A[0] - np.eye(10)) / Ts
        Ac = blended_matrix(ts, g, np.array([1.0, 0.0]))
        assert np.abs(D - Ac).max() < 2e4 * Ts  # first order in Ts
    err = {k: abs(r - cont) for k, r in rates.items()}
    assert err[1e-4] < 0.02 * cont
    assert err[1e-4] < err[1e-3] / 5  # converges linearly as Ts -> 0


def test_delay_location_does_not_move_the_loop(design):
    """One period of delay in the input or in the measurement: the same loop polynomial
    (a delay anywhere in a single loop), so the same nonzero eigenvalues."""
    ts, g = design
    a = build_sampled_loop(ts, g, Timing(0.01, input_delay=1), points=1).A[0]
    b = build_sampled_loop(ts, g, Timing(0.01, measurement_delay=1), points=1).A[0]
    ea, eb = np.linalg.eigvals(a), np.linalg.eigvals(b)
    ea, eb = ea[np.abs(ea) > 1e-8], eb[np.abs(eb) > 1e-8]
    assert ea.size == eb.size
    assert np.allclose(np.sort_complex(ea), np.sort_complex(eb), atol=1e-7)


@pytest.mark.parametrize(
    "kw, text",
    [
        (dict(period=0.0015), "whole number of physics steps"),
        (dict(period=-0.01), "positive"),
        (dict(period=0.01, input_delay=0.25), "not a whole number"),
        (dict(period=0.01, measurement_delay=-1), ">= 0"),
    ],
)
def test_timing_refuses(kw, text):
    with pytest.raises(FTCError, match=text):
        Timing(**kw)


def test_gains_period_field(design, tmp_path):
    ts, g = design
    data = g.to_json()
    assert "period" not in data and gains_from_json(data).period is None
    data["period"] = 0.01
    assert gains_from_json(data).period == 0.01
    gp = gains_from_json(data)
    assert period_note(gp, 0.01) is None and period_note(g, 0.02) is None
    assert "designed for a control period of 0.01 s" in period_note(gp, 0.02)
    for bad in ("0.01", -1, True, 1e3):
        data["period"] = bad
        with pytest.raises(FTCError, match="period"):
            gains_from_json(data)


def test_cli(design, tmp_path, capsys):
    ts, g = design
    cont = tmp_path / "cont.json"
    save_gains(g, cont)
    for args, text in [
        (["--period", "0.0105"], "whole number of physics steps"),
        (["--input-delay", "1"], "need --period"),
        (["--period", "0.01", "--input-delay", "0.25"], "not a whole number"),
        (["--period", "0.01", "--box", "all = 0.2"], "cannot be combined"),
    ]:
        assert main(["certify", str(cont), *args]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and text in err
    # the continuous design at 10 ms with a delay of one period: unstable, exit 3
    assert main(["certify", str(cont), "--period", "0.01", "--input-delay", "1"]) == 3
    assert "UNSTABLE" in capsys.readouterr().out
    # a design for 10 ms (one fault bandwidth, to keep the test short) certifies there
    out = tmp_path / "p10.json"
    code = main(["design", "--period", "0.01", "--fault-bandwidth", "35", "--out", str(out)])
    assert code == 0
    gp = load_gains(out)
    assert gp.period == 0.01
    assert json.loads(out.read_text())["provenance"]["sampled_certificate"]["certified"]
    export = tmp_path / "cert.json"
    assert main(["certify", str(out), "--period", "0.01", "--export", str(export)]) == 0
    payload = json.loads(export.read_text())
    rate_design = payload["decay_rate"]
    assert rate_design >= 0.5
    # re-check the exported P against the exported maps with numpy alone
    P = np.array(payload["P"])
    rho = np.exp(-rate_design * 0.01)
    for mp in payload["maps"]:
        a = np.array(mp["A"])
        assert np.linalg.eigvalsh(a.T @ P @ a - rho**2 * P)[-1] < 0
    # better than the continuous design implemented at the same period
    rate_cont = certify_sampled(ts, g, Timing(0.01)).decay_rate
    assert rate_cont is not None and rate_design > 5 * rate_cont
    capsys.readouterr()
    assert main(["design", "--period", "0.01", "--kd", "0,0,0,0"]) == 2
    assert "does not apply" in capsys.readouterr().err
