"""The MuJoCo plant against equation (123).

References, none of them the code under test: equation (123) written out again below,
integrated by scipy's DOP853; MuJoCo's own ``qacc`` (for the linearisation and the
parameter swaps); MuJoCo's own ``mj_step`` (for the batch stepper).
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ftc import FTCError
from ftc.model.params import Params
from ftc.model.plant import (
    DEFAULT_MJCF,
    X_FROM_FULLPHYSICS,
    BatchPlant,
    PlantSettings,
    fullphysics_from_x,
    get_x,
    load_model,
    set_x,
    warnings_raised,
)
from ftc.model.ts import build_ts_model

DT = 1e-3


def eq123(p: Params, x: np.ndarray, u: float) -> np.ndarray:
    """Equation (123) for one state, written independently of ftc.model.ts."""
    th_m, w_m, th_l, w_l = x
    return np.array(
        [
            w_m,
            p.k / p.Jm * (th_l - th_m) - p.Bv / p.Jm * w_m + p.Ktau / p.Jm * u,
            w_l,
            -p.k / p.Jl * (th_l - th_m) - p.m * p.g * p.h / p.Jl * math.sin(th_l),
        ]
    )


def u_of_step(i: int) -> float:
    """u = 0.1 sin(1.5 t), held at its value at the start of step i."""
    return 0.1 * math.sin(1.5 * i * DT)


@pytest.fixture(scope="module")
def scipy_reference() -> np.ndarray:
    """(123) from rest under the held input, 10 s, one DOP853 solve per 1 ms step."""
    p = Params()
    n = round(10.0 / DT)
    out = np.empty((n + 1, 4))
    x = np.zeros(4)
    out[0] = x
    for i in range(n):
        u = u_of_step(i)
        sol = solve_ivp(
            lambda _t, y, u=u: eq123(p, y, u),
            (0.0, DT),
            x,
            method="DOP853",
            rtol=1e-12,
            atol=1e-13,
            first_step=DT,
        )
        assert sol.success
        x = sol.y[:, -1]
        out[i + 1] = x
    return out


def mujoco_run(settings: PlantSettings, nstep: int) -> np.ndarray:
    model = load_model(Params(), settings)
    data = mujoco.MjData(model)
    out = np.empty((nstep + 1, 4))
    out[0] = get_x(data)
    for i in range(nstep):
        data.ctrl[0] = u_of_step(i)
        mujoco.mj_step(model, data)
        out[i + 1] = get_x(data)
    assert warnings_raised(data) == {}
    return out


def test_rk4_plant_matches_eq123_under_sinusoidal_input(scipy_reference: np.ndarray) -> None:
    ref = scipy_reference
    got = mujoco_run(PlantSettings(), len(ref) - 1)
    err = np.abs(got - ref).max()
    print(f"max |x_mujoco - x_scipy| over 10 s (RK4, 1 ms) = {err:.3g}")
    assert err <= 1e-8
    # The run is not trivially small: the link swings by about 0.15 rad.
    assert np.abs(ref[:, 2]).max() > 0.1


def test_euler_plant_is_visibly_first_order(scipy_reference: np.ndarray) -> None:
    """A negative control: the comparison above can tell integrators apart."""
    got = mujoco_run(PlantSettings(integrator="Euler"), len(scipy_reference) - 1)
    assert np.abs(got - scipy_reference).max() > 1e-6


def qacc_of(model: mujoco.MjModel, data: mujoco.MjData, x: np.ndarray, u: float) -> np.ndarray:
    mujoco.mj_resetData(model, data)
    data.qpos[:] = (x[0], x[2])
    data.qvel[:] = (x[1], x[3])
    data.ctrl[0] = u
    mujoco.mj_forward(model, data)
    return data.qacc.copy()


def test_mujoco_linearisation_at_rest_is_vertex_1() -> None:
    p = Params()
    model = load_model(p)
    data = mujoco.MjData(model)
    eps = 1e-6

    def xdot(x: np.ndarray, u: float) -> np.ndarray:
        qacc = qacc_of(model, data, x, u)
        return np.array([x[1], qacc[0], x[3], qacc[1]])

    A = np.column_stack([(xdot(eps * e, 0.0) - xdot(-eps * e, 0.0)) / (2 * eps) for e in np.eye(4)])
    B = ((xdot(np.zeros(4), eps) - xdot(np.zeros(4), -eps)) / (2 * eps)).reshape(4, 1)
    ts = build_ts_model(p)
    err_a = np.abs(A - ts.A[0]).max()
    err_b = np.abs(B - ts.B[0]).max()
    print(f"MuJoCo linearisation vs A_1: {err_a:.3g}, vs B_1: {err_b:.3g}")
    assert err_a <= 1e-9 and err_b <= 1e-9
    assert ts.xi(np.zeros(4)) == 1.0  # vertex 1 is the one at rest
    # And against the Jacobian of (123) at rest, by hand.
    J = np.array(
        [
            [0, 1, 0, 0],
            [-p.k / p.Jm, -p.Bv / p.Jm, p.k / p.Jm, 0],
            [0, 0, 0, 1],
            [p.k / p.Jl, 0, -(p.k + p.m * p.g * p.h) / p.Jl, 0],
        ]
    )
    assert np.abs(A - J).max() <= 1e-9


@pytest.mark.parametrize(
    "factors",
    [{}, {"m": 1.2}, {"k": 0.5}, {"m": 1.2, "k": 0.5, "Jm": 1.5, "Bv": 3.0, "h": 2.0}],
    ids=["table1", "m+20%", "k/2", "several"],
)
def test_parameter_swap_changes_dynamics_as_eq123_predicts(factors: dict[str, float]) -> None:
    p = Params().scaled(factors)
    model = load_model(p)
    base = load_model(Params())
    data, base_data = mujoco.MjData(model), mujoco.MjData(base)
    rng = np.random.default_rng(2024)
    worst, moved = 0.0, 0.0
    for _ in range(200):
        x = rng.uniform(-3.0, 3.0, size=4)  # well outside the T-S sector too
        u = float(rng.uniform(-10.0, 10.0))
        qacc = qacc_of(model, data, x, u)
        ref = eq123(p, x, u)[[1, 3]]
        worst = max(worst, np.abs(qacc - ref).max())
        moved = max(moved, np.abs(qacc - qacc_of(base, base_data, x, u)).max())
    assert worst <= 1e-9, worst
    if factors:
        assert moved > 1e-3  # the swap really changed the plant


def test_mass_matrix_and_inertial_carry_jl_minus_mh2() -> None:
    p = Params().scaled({"m": 1.2, "h": 3.0})
    model = load_model(p)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    M = np.zeros((2, 2))
    mujoco.mj_fullM(model, data, M)
    np.testing.assert_allclose(M, np.diag([p.Jm, p.Jl]), rtol=1e-14, atol=1e-18)
    link = model.body("link").id
    assert model.body_inertia[link, 1] == pytest.approx(p.Jl - p.m * p.h**2, rel=1e-14)


def test_unwanted_physics_is_off() -> None:
    model = load_model()
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert model.opt.timestep == DT
    assert not model.jnt_limited.any()
    assert not model.dof_armature.any() and not model.dof_frictionloss.any()
    assert list(model.dof_damping) == [Params().Bv, 0.0]
    assert not model.jnt_stiffness.any()
    assert not model.actuator_ctrllimited.any() and not model.actuator_forcelimited.any()
    assert not model.tendon_damping.any() and not model.tendon_frictionloss.any()
    assert not model.tendon_lengthspring.any()
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    # Even with the contact flag back on, no geom pair can collide.
    assert not model.geom_contype.any() and not model.geom_conaffinity.any()


def test_random_bounded_control_raises_no_warning_and_no_contact() -> None:
    rng = np.random.default_rng(31337)
    model = load_model()
    model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)  # stricter
    data = mujoco.MjData(model)
    u = rng.uniform(-10.0, 10.0, size=300)  # volts, each held for 10 ms: 3 s
    max_ncon = 0
    for i in range(3000):
        data.ctrl[0] = u[i // 10]
        mujoco.mj_step(model, data)
        max_ncon = max(max_ncon, data.ncon)
    assert warnings_raised(data) == {}
    assert max_ncon == 0
    assert np.isfinite(get_x(data)).all() and np.abs(get_x(data)).max() > 0.1


def test_warning_detector_sees_a_real_warning(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A negative control for the test above: a NaN state does raise a MuJoCo warning."""
    monkeypatch.chdir(tmp_path)  # MuJoCo appends the warning to ./MUJOCO_LOG.TXT
    model = load_model()
    data = mujoco.MjData(model)
    data.qpos[0] = np.nan
    mujoco.mj_step(model, data)
    assert "mjWARN_BADQPOS" in warnings_raised(data)


def test_state_mapping() -> None:
    model = load_model()
    data = mujoco.MjData(model)
    x = np.array([0.1, 0.2, 0.3, 0.4])
    set_x(data, x)
    assert list(data.qpos) == [0.1, 0.3] and list(data.qvel) == [0.2, 0.4]
    assert np.array_equal(get_x(data), x)
    assert model.joint("theta_m").qposadr[0] == 0 and model.joint("theta_l").qposadr[0] == 1
    s = fullphysics_from_x(x[None], t=2.5)
    assert s.shape == (1, 5) and list(s[0]) == [2.5, 0.1, 0.3, 0.2, 0.4]
    full = np.empty(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    data.time = 2.5
    mujoco.mj_getState(model, data, full, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    assert np.array_equal(full, s[0])
    assert np.array_equal(full[X_FROM_FULLPHYSICS], x)


@pytest.mark.parametrize("method", ["batch", "rollout"])
@pytest.mark.parametrize("nthread", [1, 2])
def test_batch_plant_equals_mj_step_per_scenario(nthread: int, method: str) -> None:
    rng = np.random.default_rng(5)
    params = [Params(), Params().scaled({"m": 1.2}), Params().scaled({"k": 0.5})]
    models = [load_model(p) for p in params]
    x0 = rng.uniform(-0.5, 0.5, size=(3, 4))
    ctrl = rng.uniform(-1, 1, size=(20, 3))
    qfrc = rng.uniform(-1e-3, 1e-3, size=(20, 3, 2))
    plant = BatchPlant(models, nthread=nthread, method=method)
    assert (plant.mode == "rollout") == (method == "rollout")
    state = fullphysics_from_x(x0)
    for k in range(20):
        state = plant.step(state, ctrl[k], qfrc[k] if k < 10 else None)
    for j, model in enumerate(models):
        data = mujoco.MjData(model)
        set_x(data, x0[j])
        for k in range(20):
            data.ctrl[0] = ctrl[k, j]
            data.qfrc_applied[:] = qfrc[k, j] if k < 10 else 0.0  # None means no force
            mujoco.mj_step(model, data)
        np.testing.assert_allclose(state[j, X_FROM_FULLPHYSICS], get_x(data), rtol=0, atol=1e-15)
        assert state[j, 0] == pytest.approx(data.time, abs=1e-15)


def test_settings_are_applied_and_validated() -> None:
    model = load_model(settings=PlantSettings(integrator="implicitfast", timestep=5e-4))
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert model.opt.timestep == 5e-4
    with pytest.raises(FTCError, match="integrator"):
        PlantSettings(integrator="RK45")
    for bad in (0.0, -1e-3, float("nan"), "1e-3"):
        with pytest.raises(FTCError, match="timestep"):
            PlantSettings(timestep=bad)  # type: ignore[arg-type]


def test_bad_mjcf_files(tmp_path: Path) -> None:
    with pytest.raises(FTCError, match="MJCF file not found"):
        load_model(mjcf=tmp_path / "missing.xml")
    broken = tmp_path / "broken.xml"
    broken.write_text("<mujoco><worldbody><body")
    with pytest.raises(FTCError, match="invalid MJCF") as err:
        load_model(mjcf=broken)
    assert "\n" not in str(err.value)
    no_spring = tmp_path / "no_spring.xml"
    text = DEFAULT_MJCF.read_text()
    start, end = text.index("<tendon>"), text.index("</tendon>") + len("</tendon>")
    no_spring.write_text(text[:start] + text[end:])
    with pytest.raises(FTCError, match="'spring'"):
        load_model(mjcf=no_spring)
