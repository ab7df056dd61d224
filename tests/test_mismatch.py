"""Model-mismatch statistics against trajectories of the real MuJoCo plant (no engine)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ftc import FTCError
from ftc.mismatch import (
    BATCH_THRESHOLD,
    mismatch_stats,
    plant_trajectory,
    sector_summary,
    shadow_simulation,
)
from ftc.params import Params
from ftc.trajectory import COLUMNS, STATE
from ftc.ts import PAPER_R, build_ts_model, printed_ts_model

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
    """The generated kernels equal a direct RK4 of TSModel.vector_field, clipping included."""
    rng = np.random.default_rng(3)
    T = 400
    x0 = np.array([0.0, 0.0, 2.5, 0.0])  # far outside |theta_l| <= pi/2
    u = rng.standard_normal((T, 1))
    g = 0.01 * rng.standard_normal((T, 2))
    inc = 1e-5 * rng.standard_normal((T, 2))
    X = shadow_simulation(Params(), x0, u, g, inc, DT)
    model = build_ts_model(Params())
    x = x0.copy()
    ref = [x]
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
    assert np.abs(X - np.array(ref)).max() < 1e-12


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
