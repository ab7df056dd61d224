"""The control period (zero-order hold) and the input and measurement delays of the engine.

References: an independent re-implementation of the sampled loop written here with numpy
and ``mujoco.mj_step`` on one ``MjData`` (memberships from sin(x)/x, the observer (7) in
its ``[x_r; z; q]`` form advanced by a hand-written RK4 of its vector field, law (8) with
the D term's loop solved by hand or its filtered difference, from the certified design's
matrices); the run without delay for the exact shift of an open-loop input; the recorded
command for the closed-loop shift (each of these on both engine paths, the numpy loop
and the compiled kernel: the ``engine`` fixture); scipy (``expm``, DOP853) for the exact
step; the CLI for the refusals.
"""

from __future__ import annotations

import functools
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from ftc.config.scenario import parse_scenario
from ftc.control.gains import Gains
from ftc.model.params import Params
from ftc.model.plant import PlantSettings, load_model
from ftc.model.ts import build_ts_model
from ftc.suite.batch import run_scenarios
from ftc.suite.gains import resolve_gains

STATE = ("theta_m", "omega_m", "theta_l", "omega_l")
BIAS = 0.05  # V, an additive actuator fault from t = 0.3 s


def scenario(controller: dict, duration: float = 1.2, fault: bool = True, **kw):
    data = {
        "name": "t",
        "duration": duration,
        "dt": 1e-3,
        "seed": 2,
        "disturbance": {"std": 0.0},
        "metrics": {"window_start": 0.5},
        "controller": {"gains": "design", **controller},
        **kw,
    }
    if fault:
        data["fault"] = [{"type": "bias", "value": BIAS, "start": 0.3}]
    return parse_scenario(data)


@pytest.fixture(params=["numpy", "kernel"])
def engine(request, monkeypatch):
    """Run the test on each engine path (``FTC_ENGINE``): the numpy loop and the compiled
    kernel (ftc/sim/kernel.py), each against the same independent references."""
    if request.param == "kernel":
        from ftc.sim.kernel import available

        if not available():
            pytest.skip("numba is not installed")
    monkeypatch.setenv("FTC_ENGINE", request.param)
    return request.param


@functools.cache
def design() -> Gains:
    """The certified design (``ftc design``) for Table 1, made once for the module."""
    return resolve_gains([scenario({})])[0]


def run(s):
    (r,) = run_scenarios([s], [design()], record=True)
    assert np.isnan(r.diverged_at)
    return r.recorded_trajectory()


def reference_loop(
    steps: int, N: int, d_y: int, d_u: int, dt: float = 1e-3, filtered: float | None = None
) -> dict:
    """The sampled loop with the design's gains, written out independently of the engine.

    Physics steps of ``dt`` by ``mujoco.mj_step``; at every N-th step the controller reads
    the measurement of ``d_y`` steps before (x(0) before there is one), computes law (8)
    and advances its states by one RK4 step of size ``N dt``; the actuator receives each
    command ``d_u`` steps later (0 V before) plus the bias fault. ``filtered``: the D term
    on the backward-Euler filtered difference of e_yr at the period, this time constant.
    """
    g, ts = design(), build_ts_model(Params(), "full")
    A, Bm, C = ts.A, ts.B, g.C
    lo = 2 / np.pi
    Ts = N * dt
    model = load_model(None, PlantSettings("RK4", dt))
    data = mujoco.MjData(model)
    t_in = np.arange(steps) * dt
    u_nom = parse_scenario({"name": "u"}).input.evaluate(t_in)  # the default input u(t)
    xr, z, q, xI = np.zeros(4), np.zeros(4), np.zeros(1), np.zeros(g.H_int.shape[0])
    gphi_prev = eyr_prev = None
    w_filt = np.zeros(4)
    ys, cmds, out = [], [], {"x": [], "u_c": [], "fhat": [], "u_act": []}
    for k in range(steps):
        x = np.array([data.qpos[0], data.qvel[0], data.qpos[1], data.qvel[1]])
        ys.append(C @ x)
        y = ys[max(k - d_y, 0)]
        if k % N == 0:
            xi = np.sinc(y[2] / np.pi)
            mu1 = np.clip((xi - lo) / (1 - lo), 0, 1)
            mu = (mu1, 1 - mu1)

            def bl(M, mu=mu):
                return mu[0] * M[0] + mu[1] * M[1]

            Ab, Bb, Nb, Lb, Gb = bl(A), bl(Bm), bl(g.N), bl(g.L), bl(g.G)
            GPhi = g.Gamma @ bl(g.Phi)
            xhat = z + g.T2 @ y
            ey = y - C @ xhat
            fhat = q + (gphi_prev @ ey if gphi_prev is not None else 0.0)
            eyr = C @ xr - y
            u = u_nom[k]
            xr_dot = Ab @ xr + Bb[:, 0] * u
            KP, KI, KD, Kf = bl(g.KP), bl(g.KI), bl(g.KD), bl(g.Kf)
            # (8) with e_yr' = C (x_r' - A xhat - B (u_f + fhat)) and u_f = u + v
            rhs = C @ (xr_dot - Ab @ xhat - Bb @ (fhat + u))
            if filtered is None:
                v = (KP @ eyr + KI @ xI - Kf @ fhat + KD @ rhs) / (1 + (KD @ C @ Bb)[0, 0])
            else:
                if eyr_prev is not None:
                    w_filt = (filtered * w_filt + eyr - eyr_prev) / (filtered + Ts)
                v = KP @ eyr + KI @ xI - Kf @ fhat + KD @ w_filt
                eyr_prev = eyr
            u_c = float(u + v[0])
            q = fhat - GPhi @ ey

            def f(s, y=y, u=u, u_c=u_c, Ab=Ab, Bb=Bb, Nb=Nb, Lb=Lb, Gb=Gb, GPhi=GPhi):
                xr_, z_, q_ = s[:4], s[4:8], s[8:]
                e = y - C @ (z_ + g.T2 @ y)
                fh = q_ + GPhi @ e
                return np.concatenate([
                    Ab @ xr_ + Bb[:, 0] * u,
                    Nb @ z_ + Gb[:, 0] * u_c + Lb @ y + Gb @ fh,
                    g.sigma * (GPhi @ e),
                ])  # fmt: skip

            s = np.concatenate([xr, z, q])
            k1 = f(s)
            k2 = f(s + Ts / 2 * k1)
            k3 = f(s + Ts / 2 * k2)
            k4 = f(s + Ts * k3)
            s = s + Ts / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            xI = xI + Ts * (g.H_int @ eyr)
            held_u_c, held_fhat = u_c, float(fhat[0])
            xr, z, q, gphi_prev = s[:4], s[4:8], s[8:], GPhi
        cmds.append(held_u_c)
        received = cmds[k - d_u] if k >= d_u else 0.0
        u_act = received + (BIAS if k * dt >= 0.3 - 1e-12 else 0.0)
        out["x"].append(x)
        out["u_c"].append(held_u_c)
        out["fhat"].append(held_fhat)
        out["u_act"].append(u_act)
        data.ctrl[0] = u_act
        mujoco.mj_step(model, data)
    return {k: np.array(v) for k, v in out.items()}


@pytest.mark.parametrize(
    ("period", "my", "mu"), [(0.004, 0.0, 0.0), (0.005, 1.0, 0.4), (0.002, 0.5, 2.0)]
)
@pytest.mark.usefixtures("engine")
def test_sampled_loop_equals_independent_reimplementation(period, my, mu):
    """ZOH at N dt with delays: plant states, held command and fault estimate agree with
    the loop written out here, to rounding."""
    s = scenario({"period": period, "measurement_delay": my, "input_delay": mu})
    N = int(round(period / 1e-3))
    traj = run(s)
    ref = reference_loop(s.steps, N, int(round(my * N)), int(round(mu * N)))
    x = np.stack([traj[c] for c in STATE], axis=1)
    assert np.max(np.abs(ref["x"])) > 0.05  # the plant moved
    assert np.allclose(x, ref["x"], rtol=0, atol=1e-9)
    assert np.allclose(traj["u_c"], ref["u_c"], rtol=0, atol=1e-9)
    assert np.allclose(traj["u_act"], ref["u_act"], rtol=0, atol=1e-9)
    assert np.allclose(traj["fhat"], ref["fhat"], rtol=0, atol=1e-9)
    assert np.max(np.abs(ref["fhat"])) > 0.01  # the fault estimate is exercised
    # the recorded command is piecewise constant over the period and changes at instants
    k = np.arange(s.steps)
    assert np.array_equal(traj["u_c"], traj["u_c"][k - k % N])
    assert np.count_nonzero(np.diff(traj["u_c"][::N])) > 0.9 * (s.steps // N - 1)


@pytest.mark.usefixtures("engine")
def test_input_delay_shifts_open_loop_input_exactly():
    """Controller off: the input does not depend on the state, so a delay of k periods is
    the input of the undelayed run k periods later, bit for bit (0 V before)."""
    base = scenario({"enabled": False, "period": 0.002}, fault=False)
    plain = run(base)["u_act"]
    for delay in (3, 0.5):  # 6 and 1 physics steps
        d = int(round(delay * 2))
        shifted = run(scenario({"enabled": False, "period": 0.002, "input_delay": delay},
                               fault=False))["u_act"]  # fmt: skip
        assert np.array_equal(shifted[d:], plain[:-d])
        assert np.all(shifted[:d] == 0.0)
    # and at a period of N dt the open-loop input is u(t_k) held: the 1 ms run's sample
    every = run(scenario({"enabled": False}, fault=False))["u_act"]
    k = np.arange(every.size)
    assert np.array_equal(plain, every[k - k % 2])


@pytest.mark.usefixtures("engine")
def test_closed_loop_command_reaches_actuator_after_the_delay():
    """Controller on: the command computed at t_k is applied from t_k + d on."""
    traj = run(scenario({"period": 0.004, "input_delay": 2}, fault=False))
    d = 8
    assert np.array_equal(traj["u_act"][d:], traj["u_c"][:-d])
    assert np.all(traj["u_act"][:d] == 0.0)
    assert np.max(np.abs(traj["u_c"])) > 0.01


@pytest.mark.usefixtures("engine")
def test_period_equal_to_dt_is_the_default_loop():
    """``period = dt`` is the loop without a period, bit for bit."""
    a = run(scenario({}, duration=0.6))
    b = run(scenario({"period": 0.001, "input_delay": 0, "measurement_delay": 0}, duration=0.6))
    assert all(np.array_equal(a[c], b[c], equal_nan=True) for c in a)


def test_exact_discretisation_close_to_rk4_at_a_short_period():
    """At 2 ms (h |lambda| = 0.2 for the design's fastest software mode) RK4 and the
    matrix exponential of the same held-input dynamics agree closely."""
    a = run(scenario({"period": 0.002}, duration=0.6))
    b = run(scenario({"period": 0.002, "discretisation": "exact"}, duration=0.6))
    assert np.max(np.abs(a["theta_l"] - b["theta_l"])) < 1e-3 * np.max(np.abs(a["theta_l"]))


@pytest.mark.parametrize(
    ("controller", "needle"),
    [
        ("period = 0.0015", "controller.period=0.0015 is not an integer multiple of dt=0.001"),
        ("input_delay = -1", "controller.input_delay=-1 must be >= 0"),
        ("period = 0.004\nmeasurement_delay = 0.3", "controller.measurement_delay=0.3"),
        ('discretisation = "zoh"', "controller.discretisation"),
        ("period = 5.0", "longer than the run"),
    ],
)
def test_cli_refuses_bad_timing_keys(tmp_path, controller, needle):
    p = tmp_path / "s.toml"
    p.write_text(f'name = "x"\nduration = 1.0\n[metrics]\nwindow_start = 0.5\n'
                 f"[controller]\n{controller}\n")  # fmt: skip
    out = tmp_path / "o"
    proc = subprocess.run(
        [sys.executable, "-m", "ftc.cli", "validate", str(p), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    err = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(err) == 1, proc.stderr
    assert needle in err[0] and "Traceback" not in proc.stderr
    assert not out.exists()


def test_gains_designed_for_another_period_warn():
    """Gains carrying a design period warn when run at another one, not at their own."""
    from dataclasses import replace

    from ftc.control.gains import paper_gains
    from ftc.suite.batch import period_warning

    at_10ms = replace(paper_gains(), period=0.01)
    msg = period_warning(scenario({"period": 0.005}), at_10ms)
    assert msg is not None and "0.01 s" in msg and "0.005 s" in msg
    assert period_warning(scenario({"period": 0.01}), at_10ms) is None
    assert period_warning(scenario({}), paper_gains()) is None


def test_exact_step_matches_scipy():
    """``expm_affine`` against scipy's ODE solver on x' = M x + c, and ``expm_batched``
    against ``scipy.linalg.expm``, for stable and fast matrices alike."""
    from scipy.integrate import solve_ivp
    from scipy.linalg import expm

    from ftc.control.laws import expm_affine, expm_batched

    rng = np.random.default_rng(5)
    M = rng.normal(size=(3, 6, 6)) * np.array([1.0, 30.0, 300.0])[:, None, None]
    M -= np.eye(6) * (np.abs(np.linalg.eigvals(M)).max(axis=1) + 1.0)[:, None, None]
    c, x = rng.normal(size=(3, 6)), rng.normal(size=(3, 6))
    got = expm_affine(M, c, x, 0.01)
    for b in range(3):
        ref = solve_ivp(lambda _t, v, b=b: M[b] @ v + c[b], (0, 0.01), x[b], method="DOP853",
                        rtol=1e-12, atol=1e-12).y[:, -1]  # fmt: skip
        assert np.allclose(got[b], ref, rtol=1e-9, atol=1e-10)
        assert np.allclose(expm_batched(M * 0.01)[b], expm(M[b] * 0.01), rtol=1e-12, atol=1e-14)


@pytest.mark.usefixtures("engine")
def test_filtered_derivative_at_a_period_is_the_backward_euler_filter():
    """``derivative = "filtered"`` at 5 ms: the filtered difference at the period, as the
    loop written out here computes it."""
    s = scenario({"period": 0.005, "derivative": "filtered", "derivative_tau": 0.02})
    traj = run(s)
    ref = reference_loop(s.steps, 5, 0, 0, filtered=0.02)
    x = np.stack([traj[c] for c in STATE], axis=1)
    assert np.allclose(x, ref["x"], rtol=0, atol=1e-9)
    assert np.allclose(traj["u_c"], ref["u_c"], rtol=0, atol=1e-9)
