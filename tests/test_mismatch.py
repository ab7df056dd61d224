"""Model-mismatch statistics against trajectories of the real MuJoCo plant (no engine)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ftc import FTCError
from ftc.model.params import Params
from ftc.model.ts import PAPER_R, Premise, TSModel, build_ts_model, printed_ts_model
from ftc.sim.mismatch import (
    BATCH_THRESHOLD,
    Kernels,
    mismatch_stats,
    one_step_predictions,
    plant_trajectory,
    sector_summary,
    shadow_simulation,
)
from ftc.sim.trajectory import COLUMNS, STATE

DT = 1e-3


def inputs(T: int, seed: int, amp: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """A seeded actuator input (sine plus noise) and a disturbance held over 10 steps."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) * DT
    u = amp * np.sin(1.5 * t) + 0.2 * rng.standard_normal(T)
    d = np.repeat(rng.standard_normal(-(-T // 10)), 10)[:T]
    return u, d


@pytest.fixture(scope="module")
def nominal_run() -> dict[str, np.ndarray]:
    u, d = inputs(4000, seed=1)
    return plant_trajectory(u, d, x0=np.array([0.1, 0.0, 0.2, 0.0]), dt=DT)


def rk4_reference(model, x0, u, g, inc, T):
    """Classical RK4 of the T-S vector field, written out here: the velocity rows get the
    disturbance accelerations ``g``, the position rows the post-step increments ``inc``."""
    x, ref = x0.copy(), [x0]
    for k in range(T - 1):
        a = np.zeros(4)
        a[[1, 3]] = g[k]

        def f(y, k=k, a=a):
            return model.vector_field(y, u[k]) + a

        k1 = f(x)
        k2 = f(x + DT / 2 * k1)
        k3 = f(x + DT / 2 * k2)
        k4 = f(x + DT * k3)
        x = x + DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        x[[0, 2]] += inc[k]
        ref.append(x)
    return np.array(ref)


def test_plant_trajectory_has_every_column(nominal_run):
    assert set(nominal_run) == set(COLUMNS)
    assert all(v.shape == (4000,) for v in nominal_run.values())
    assert np.abs(nominal_run["theta_l"]).max() < np.pi / 2  # stays in the sector


def test_nominal_mismatch_is_at_integrator_accuracy(nominal_run):
    series, summary = mismatch_stats(nominal_run, Params(), DT, PAPER_R)
    m = summary["model"]
    for s in STATE:
        assert m["shadow"]["max"][s] < 1e-10, (s, m["shadow"]["max"][s])
        assert m["residual"]["max"][s] < 1e-10, (s, m["residual"]["max"][s])
        assert series[f"shadow/{s}"][0] == 0.0 and series[f"residual/{s}"][0] == 0.0
    assert summary["design"] is None and not any(k.startswith("design/") for k in series)
    assert summary["sector"]["time_out_s"] == 0.0 and summary["sector"]["n_exits"] == 0
    # the disturbance matters: without it in the shadow model the mismatch is visible
    no_d = dict(nominal_run, d=np.zeros(4000))
    _, s2 = mismatch_stats(no_d, Params(), DT, PAPER_R)
    assert s2["model"]["shadow"]["max"]["theta_l"] > 1e-6
    json.dumps(summary, allow_nan=False)


@pytest.mark.parametrize("param", ["m", "k"])
def test_mismatch_grows_monotonically_with_parameter_deviation(param):
    u, d = inputs(3000, seed=2)
    shadow, resid = [], []
    for factor in (1.0, 1.05, 1.10, 1.20):
        plant = Params().scaled({param: factor})
        traj = plant_trajectory(u, d, params=plant, x0=np.array([0.1, 0.0, 0.2, 0.0]))
        _, summary = mismatch_stats(traj, plant, DT, PAPER_R, design_params=Params())
        # against its own parameters the T-S model still matches the plant
        assert max(summary["model"]["shadow"]["max"].values()) < 1e-10
        des = summary["design"]
        if factor == 1.0:
            assert des is None
            shadow.append(0.0)
            resid.append(0.0)
            continue
        shadow.append(des["shadow"]["rms"]["theta_l"])
        resid.append(des["residual"]["max"]["omega_l"])
    assert np.all(np.diff(shadow) > 0), shadow
    assert np.all(np.diff(resid) > 0), resid
    assert shadow[1] > 1e-4  # 5 % is far above the integrator's accuracy


def test_design_model_may_be_a_ts_model(nominal_run):
    """The printed (rounded) model of the paper's gains as the design model."""
    _, summary = mismatch_stats(nominal_run, Params(), DT, PAPER_R, printed_ts_model())
    des = summary["design"]
    assert des["params"] is None
    assert 1e-6 < des["residual"]["max"]["omega_m"] < 1e-2  # 3-digit rounding of A, B
    assert max(summary["model"]["shadow"]["max"].values()) < 1e-10


def test_shadow_matches_plain_numpy_rk4_out_of_sector():
    """The kernels equal a direct RK4 of TSModel.vector_field, clipping included."""
    rng = np.random.default_rng(3)
    T = 400
    x0 = np.array([0.0, 0.0, 2.5, 0.0])  # far outside |theta_l| <= pi/2
    u = rng.standard_normal((T, 1))
    g = 0.01 * rng.standard_normal((T, 2))
    inc = 1e-5 * rng.standard_normal((T, 2))
    X = shadow_simulation(Params(), x0, u, g, inc, DT)
    model = build_ts_model(Params())
    assert np.abs(X - rk4_reference(model, x0, u, g, inc, T)).max() < 1e-12


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal bit for bit up to the NaN payload: values, NaN positions and signed zeros."""
    a, b = np.asarray(a), np.asarray(b)
    return bool(
        np.array_equal(a, b, equal_nan=True) and np.array_equal(np.signbit(a), np.signbit(b))
    )


def kernel_inputs(T: int, seed: int, p: int = 1) -> tuple[np.ndarray, ...]:
    """Start state out of the sector, inputs, accelerations, increments (T steps)."""
    rng = np.random.default_rng(seed)
    x0 = np.array([0.0, 0.3, 2.5, -1.0])
    return (x0, 5 * rng.standard_normal((T, p)), 0.01 * rng.standard_normal((T, 2)),
            1e-5 * rng.standard_normal((T, 2)))  # fmt: skip


@pytest.mark.parametrize(
    "model",
    [build_ts_model(), printed_ts_model(), build_ts_model(Params().scaled({"m": 1.3, "Bv": 0.5}))],
    ids=["table1", "printed", "swapped"],
)
def test_flexible_joint_code_equals_the_general_rows(model):
    """The written-out flexible-joint rows and loop give the bits of the general term lists,
    on the scalar, batch and vectorised paths, through the sector's edge and a blow-up."""
    fast, general = Kernels(model), Kernels(model, specialise=False)
    assert fast.flexible_joint is not None and general.flexible_joint is None
    x0, u, g, inc = kernel_inputs(3000, seed=5)
    u[2500] = 1e308  # overflows: the run stops there
    cols = np.concatenate([u, g, inc], axis=-1)[:-1].T.tolist()
    start = tuple(x0.tolist())  # Python floats, as shadow_simulation passes them
    got, want = fast.shadow_scalar(start, cols, DT), general.shadow_scalar(start, cols, DT)
    assert got[1] == want[1] == 2500
    assert same_bits(np.array(got[0]), np.array(want[0]))
    states = np.array(got[0])
    # the compiled kernel: the same bits, then NaN from the overflowing step on
    compiled = fast.shadow_compiled(x0[None], np.array(cols).T[None], DT)[0]
    assert same_bits(compiled[:2501], states) and np.isnan(compiled[2501:]).all()
    args = (states, u[:2501], g[:2501], inc[:2501], DT)
    with np.errstate(all="ignore"):  # the step with u = 1e308 overflows
        assert same_bits(fast.step_array(*args), general.step_array(*args))
    B, T = BATCH_THRESHOLD, 90  # run 27 meets the overflow at its step 70
    ugi = np.concatenate([u, g, inc], axis=-1)[: B * T].reshape(B, T, 5)
    cols_b = list(ugi[:, :-1].transpose(2, 1, 0))
    outs = [[np.zeros((T, B)) for _ in range(4)] for _ in range(2)]
    for ker, out in zip((fast, general), outs, strict=True):
        with np.errstate(all="ignore"):
            ker.shadow_batch(list(states[:B].T), cols_b, DT, out)
    assert all(same_bits(a, b) for a, b in zip(*outs, strict=True))
    assert not np.isfinite(outs[0][1][-1, 27])


def test_other_structures_use_the_general_rows():
    """A model of another sparsity, with two inputs and another premise, runs on the general
    term lists: scalar and batch paths agree bit for bit and match a direct RK4."""
    rng = np.random.default_rng(6)
    A = 0.3 * rng.standard_normal((2, 4, 4))
    A[:, 0] = [0.0, 1.0, 0.0, 0.0]  # a bare variable
    A[:, 2] = 0.0  # an empty row
    A[0, 3, 3], A[1, 3, 3] = 0.0, 0.7  # a (mu*da) coefficient
    B = rng.standard_normal((2, 4, 2))
    B[:, [0, 2]] = 0.0
    B[1, 1] = B[0, 1]  # constant coefficients
    base = build_ts_model()
    premise = Premise(fn=np.cos, index=1, sector=(-1.2, 1.2), name="cos(x2)")
    model = TSModel(A, B, base.R, base.C, 0.3, 1.1, A0=A[1], A_xi=A[0] - A[1], premise=premise)
    ker = Kernels(model)
    assert ker.flexible_joint is None
    assert [t.form for t in ker.rows[0].terms] == ["one"] and ker.rows[2].terms == ()
    T = 400
    x0, u, g, inc = kernel_inputs(T, seed=7, p=2)
    X = shadow_simulation(model, x0, u, g, inc, DT)
    nb = BATCH_THRESHOLD
    ub, gb, ib = (np.tile(a, (nb, 1, 1)) for a in (u, g, inc))
    batch = shadow_simulation(model, np.tile(x0, (nb, 1)), ub, gb, ib, DT)
    assert all(same_bits(b, X) for b in batch)
    assert same_bits(one_step_predictions(model, X, u, g, inc, DT)[:-1], X[1:])
    assert np.abs(X - rk4_reference(model, x0, u, g, inc, T)).max() < 1e-12


def test_blend_weight_of_floats_and_arrays():
    """TSModel.blend_weight: the same bits for a float and an array, clipped to [0, 1], and
    mu_1 of memberships_from_xi to the last bit or one unit in it."""
    ts = build_ts_model()
    xi = np.concatenate([np.linspace(ts.lo - 0.1, ts.hi + 0.1, 2001), [np.nan]])
    arr = ts.blend_weight(xi)
    floats = np.array([ts.blend_weight(v) for v in xi.tolist()])
    assert same_bits(arr, floats)
    assert np.nanmin(arr) == 0.0 and np.nanmax(arr) == 1.0 and np.isnan(arr[-1])
    mu1 = ts.memberships_from_xi(xi)[:, 0]
    assert np.all(np.abs(arr - mu1)[:-1] <= np.spacing(1.0))


def test_batch_equals_single_runs():
    T, B = 300, BATCH_THRESHOLD  # large enough for the numpy batch kernel
    rng = np.random.default_rng(4)
    x0 = rng.uniform(-1, 1, (B, 4)) * [0.5, 0.5, 2.0, 0.5]
    u = rng.standard_normal((B, T, 1))
    g = 0.01 * rng.standard_normal((B, T, 2))
    inc = 1e-5 * rng.standard_normal((B, T, 2))
    batch = shadow_simulation(Params(), x0, u, g, inc, DT)
    single = np.stack(
        [shadow_simulation(Params(), x0[b], u[b], g[b], inc[b], DT) for b in range(B)]
    )
    assert batch.shape == (B, T, 4)
    assert np.abs(batch - single).max() < 1e-12


def test_batch_trajectory_table():
    runs = [plant_trajectory(*inputs(500, seed=s), x0=np.array([0.0, 0.0, 0.1 * s, 0.0]))
            for s in range(3)]  # fmt: skip
    batch = {k: np.stack([r[k] for r in runs]) for k in runs[0]}
    series, summaries = mismatch_stats(batch, Params(), DT, PAPER_R, Params().scaled({"m": 1.1}))
    assert isinstance(summaries, list) and len(summaries) == 3
    assert series["design/shadow/theta_l"].shape == (3, 500)
    for r, s in zip(runs, summaries, strict=True):
        _, one = mismatch_stats(r, Params(), DT, PAPER_R, Params().scaled({"m": 1.1}))
        assert one["design"]["shadow"]["rms"] == pytest.approx(s["design"]["shadow"]["rms"])


def test_leaving_the_sector():
    """Out of the sector the clipped model departs from the plant; inside it does not."""
    T = 3000
    traj = plant_trajectory(np.zeros(T), None, x0=np.array([2.4, 0.0, 2.4, 0.0]))
    ins = traj["in_sector"]
    assert 0 < ins.sum() < T  # the link swings through the sector and out again
    _, summary = mismatch_stats(traj, Params(), DT, PAPER_R)
    assert summary["sector"]["time_out_s"] == pytest.approx((T - ins.sum()) * DT)
    assert summary["sector"]["first_exit_t"] == 0.0
    assert summary["sector"]["n_exits"] >= 1
    assert summary["model"]["residual"]["max"]["omega_l"] > 1e-6
    assert max(summary["model"]["residual_in_sector"]["max"].values()) < 1e-10


def test_sector_summary_counts():
    s = sector_summary(np.array([1, 1, 0, 0, 1, 0, 1]), 0.5)
    assert s == {"time_out_s": 1.5, "fraction_out": 3 / 7, "first_exit_t": 1.0, "n_exits": 2}
    s = sector_summary(np.array([0, 1, np.nan, np.nan]), 1.0)
    assert s == {"time_out_s": 1.0, "fraction_out": 0.5, "first_exit_t": 0.0, "n_exits": 1}


def test_nonfinite_rows_after_divergence(nominal_run):
    traj = {k: v.copy() for k, v in nominal_run.items()}
    for k in traj:
        if k != "t":
            traj[k][3000:] = np.nan
    series, summary = mismatch_stats(traj, Params(), DT, PAPER_R)
    assert summary["model"]["shadow"]["rows"] == 3000
    assert summary["model"]["shadow"]["max"]["theta_l"] < 1e-10
    assert summary["sector"]["time_out_s"] == 0.0  # NaN rows are not "out of sector"
    assert np.isnan(series["residual/theta_l"][3000:]).all()
    json.dumps(summary, allow_nan=False)


def test_user_errors(nominal_run):
    with pytest.raises(FTCError, match="u_act"):
        mismatch_stats({s: nominal_run[s] for s in STATE}, Params(), DT, PAPER_R)
    with pytest.raises(FTCError, match="R must be"):
        mismatch_stats(nominal_run, Params(), DT, np.ones((3, 1)))
    with pytest.raises(FTCError, match="dt"):
        mismatch_stats(nominal_run, Params(), 0.0, PAPER_R)
