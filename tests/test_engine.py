"""The batched closed-loop engine on the MuJoCo plant.

References: equation (123) (+ R d of (6)) integrated by scipy; the paper's fault formula;
the steady state of the printed observer's error equation (26) (fhat -> f/2 with T1 = I/2);
the actuator models' definitions. Every random draw is seeded by the scenario seed.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ftc import FTCError
from ftc.config.scenario import parse_scenario
from ftc.control.gains import paper_gains, save_gains
from ftc.model.params import Params
from ftc.sim.actuator import FaultSpec, fault_arrays
from ftc.sim.trajectory import STATE
from ftc.suite.batch import run_scenarios
from ftc.suite.gains import resolve_gains

P = Params()
R = np.array([0.02, 0.01, 0.02, 0.0])


def eq6(x: np.ndarray, u: float, d: float) -> np.ndarray:
    """(123) plus R d(t) of (6), written out independently of ftc."""
    th_m, w_m, th_l, w_l = x
    return (
        np.array(
            [
                w_m,
                P.k / P.Jm * (th_l - th_m) - P.Bv / P.Jm * w_m + P.Ktau / P.Jm * u,
                w_l,
                -P.k / P.Jl * (th_l - th_m) - P.m * P.g * P.h / P.Jl * math.sin(th_l),
            ]
        )
        + R * d
    )


def scipy_reference(u_act: np.ndarray, d: np.ndarray, dt: float) -> np.ndarray:
    """Integrate (6) with u and d held over each step; rows are states at k*dt."""
    x = np.zeros(4)
    out = [x]
    for k in range(u_act.shape[0] - 1):
        sol = solve_ivp(
            lambda _t, s, k=k: eq6(s, u_act[k], d[k]),
            (0, dt),
            x,
            method="DOP853",
            rtol=1e-12,
            atol=1e-13,
        )
        x = sol.y[:, -1]
        out.append(x)
    return np.array(out)


def scenario(**kw):
    base = {
        "name": "t",
        "duration": 4.0,
        "dt": 1e-3,
        "seed": 3,
        "metrics": {"window_start": 1.0},
        "controller": {"gains": "paper"},
    }
    for key, val in kw.items():
        if isinstance(val, dict) and isinstance(base.get(key), dict):
            base[key] = {**base[key], **val}
        else:
            base[key] = val
    return parse_scenario(base)


def traj_of(s):
    (r,) = run_scenarios([s], resolve_gains([s]))
    return r


def states(traj):
    return np.stack([traj[c] for c in STATE], axis=1)


def test_open_loop_with_fault_matches_scipy():
    r = traj_of(
        scenario(
            controller={"enabled": False},
            disturbance={"type": "none"},
            fault=[{"type": "step", "start": 1.0, "end": 3.0, "value": 0.05}],
        )
    )
    tr = r.trajectory
    assert np.array_equal(tr["u_f"], tr["u"])  # controller off: u_f = u exactly
    ref = scipy_reference(tr["u_act"], tr["d"], 1e-3)
    assert np.max(np.abs(states(tr) - ref)) < 1e-8
    on = (tr["t"] >= 1.0) & (tr["t"] < 3.0)
    assert np.allclose(tr["f"][on], 0.05, atol=1e-15) and np.all(tr["f"][~on] == 0.0)


def test_disturbance_realisation_matches_equation_6():
    """Velocity rows as torques, position rows as split increments: O(dt |R d|) from (6)."""
    r = traj_of(scenario(controller={"enabled": False}, duration=2.0))
    tr = r.trajectory
    assert np.std(tr["d"]) > 0.5  # the disturbance is really there
    ref = scipy_reference(tr["u_act"], tr["d"], 1e-3)
    err = np.max(np.abs(states(tr) - ref))
    assert err < 5e-5, err
    # and it is not negligible: without d the states differ by much more than that
    ref0 = scipy_reference(tr["u_act"], np.zeros_like(tr["d"]), 1e-3)
    assert np.max(np.abs(ref - ref0)) > 20 * err


def test_paper_fault_signal():
    """The fault of section 4.2, evaluated on the engine's time grid, against its formula."""
    t = np.arange(50000) * 1e-3
    act = fault_arrays([[FaultSpec("paper")]], t, np.array([np.inf]))
    f = act.add[0]
    for tq, expect in (
        (5.0, 0.0),
        (10.0, 1e-2 * (-0.05 * 10 + 1.5)),
        (15.0, 1e-2 * (-0.05 * 15 + 1.5)),
        (25.0, 0.0),
        (35.0, 1e-2 * (2 + math.sin(3.5))),
        (47.0, 0.0),
    ):
        k = int(round(tq / 1e-3))
        assert f[k] == pytest.approx(expect, abs=1e-15)
    assert np.all(act.gain == 1.0) and not act.stuck.any()
    assert np.max(f) == pytest.approx(1e-2 * (2 + math.sin(3.0)))  # the peak, 2.1e-2


def test_same_seed_same_result_bit_for_bit():
    a = traj_of(scenario(fault=[{"type": "paper"}], duration=12.0)).trajectory
    b = traj_of(scenario(fault=[{"type": "paper"}], duration=12.0)).trajectory
    c = traj_of(scenario(fault=[{"type": "paper"}], duration=12.0, seed=4)).trajectory
    for k in a:
        assert np.array_equal(a[k], b[k], equal_nan=True), k
    assert not np.array_equal(a["d"], c["d"])


def test_disturbance_held_over_its_period():
    tr = traj_of(
        scenario(disturbance={"period": 0.01}, duration=1.0, metrics={"window_start": 0.5})
    ).trajectory
    d = tr["d"]
    blocks = d.reshape(-1, 10)
    assert np.all(blocks == blocks[:, :1])
    assert len(np.unique(blocks[:, 0])) == blocks.shape[0]


@pytest.mark.parametrize("observer, ratio", [("printed", 0.5), ("corrected", 1.0)])
def test_observer_fault_estimate_steady_state(observer, ratio):
    """(26) at steady state with T1 = I/2: fhat -> f/2 for B_i fhat, f for T1 B_i fhat."""
    tr = traj_of(
        scenario(
            controller={"enabled": False, "observer": observer},
            disturbance={"type": "none"},
            duration=15.0,
            fault=[{"type": "step", "start": 1.0, "value": 0.02}],
        )
    ).trajectory
    assert tr["fhat"][-1] == pytest.approx(ratio * 0.02, rel=0.02)


def test_loss_of_effectiveness_and_stuck():
    tr = traj_of(
        scenario(
            fault=[
                {"type": "loss", "start": 1.0, "end": 2.0, "rho": 0.3},
                {"type": "stuck", "start": 3.0, "end": 3.5, "value": -0.2},
            ],
            controller={"enabled": False},
        )
    ).trajectory
    t, uf, ua = tr["t"], tr["u_f"], tr["u_act"]
    loss = (t >= 1.0) & (t < 2.0)
    stuck = (t >= 3.0) & (t < 3.5)
    free = ~loss & ~stuck
    assert np.all(ua[loss] == 0.7 * uf[loss])
    assert np.all(ua[stuck] == -0.2)
    assert np.all(ua[free] == uf[free])
    assert np.allclose(tr["f"], ua - uf, rtol=0, atol=1e-15)


def test_saturation_clips_the_actuator():
    tr = traj_of(
        scenario(actuator={"voltage_limit": 0.08}, controller={"enabled": False})
    ).trajectory
    assert np.max(np.abs(tr["u"])) > 0.09  # the nominal input exceeds the limit
    assert np.max(np.abs(tr["u_act"])) == pytest.approx(0.08)
    assert np.all(tr["u_act"] == np.clip(tr["u_f"], -0.08, 0.08))


def test_windup_behind_a_stuck_saturated_actuator_is_caught_as_divergence():
    """A stuck actuator is an unbounded 'fault' to the observer: fhat and u_f wind up
    (the paper's law, ``anti_windup = "none"``; tests/test_antiwindup.py has the other)."""
    r = traj_of(
        scenario(
            fault=[{"type": "stuck", "start": 1.0, "value": -0.2}],
            actuator={"voltage_limit": 0.5},
            controller={"anti_windup": "none"},
            duration=20.0,
        )
    )
    assert r.metrics["diverged"] == 1.0 and 1.0 < r.diverged_at < 20.0


def test_stuck_at_onset_command():
    tr = traj_of(
        scenario(fault=[{"type": "stuck", "start": 2.0, "end": 3.0}], controller={"enabled": False})
    ).trajectory
    k = int(round(2.0 / 1e-3))
    on = (tr["t"] >= 2.0) & (tr["t"] < 3.0)
    assert np.all(tr["u_act"][on] == tr["u_f"][k])


def test_ftc_with_paper_gains_beats_no_ftc():
    common = dict(fault=[{"type": "step", "start": 1.0, "value": 0.05}], duration=10.0)
    off = traj_of(scenario(controller={"enabled": False}, **common)).metrics
    on = traj_of(scenario(controller={"observer": "corrected"}, **common)).metrics
    assert on["track_rms.theta_l"] < 0.5 * off["track_rms.theta_l"]


def test_divergent_run_is_stopped_and_others_go_on(tmp_path):
    g = paper_gains()
    bad = type(g)(
        **{
            **{k: getattr(g, k) for k in g.__dataclass_fields__},
            "KP": -40.0 * np.abs(g.KP),
            "name": "unstable",
        }
    )
    path = tmp_path / "bad.json"
    save_gains(bad, path)
    s_bad = scenario(name="bad", controller={"gains": str(path)}, duration=20.0)
    s_ok = scenario(name="ok", duration=20.0)
    r_bad, r_ok = run_scenarios([s_bad, s_ok], resolve_gains([s_bad, s_ok]))
    assert not math.isnan(r_bad.diverged_at) and r_bad.metrics["diverged"] == 1.0
    assert 0 < r_bad.diverged_at < 20.0
    k = int(round(r_bad.diverged_at / 1e-3))
    assert np.all(np.isnan(r_bad.trajectory["theta_l"][k:]))
    assert math.isnan(r_ok.diverged_at) and math.isfinite(r_ok.metrics["track_rms.theta_l"])


def test_assumption_4_violation_is_reported(tmp_path):
    g = paper_gains()
    # K_D C B = -1 at every vertex: I + K_D C B is singular
    kd = np.zeros_like(g.KD)
    kd[:, 0, 1] = -1.0 / 21.62162162162162
    bad = type(g)(
        **{**{k: getattr(g, k) for k in g.__dataclass_fields__}, "KD": kd, "settings": {}}
    )
    path = tmp_path / "a4.json"
    save_gains(bad, path)
    s = scenario(controller={"gains": str(path)})
    with pytest.raises(FTCError, match="Assumption 4"):
        run_scenarios([s], resolve_gains([s]))


def test_filtered_and_ideal_derivatives_run_and_track():
    common = dict(fault=[{"type": "step", "start": 1.0, "value": 0.05}], duration=8.0)
    base = traj_of(scenario(controller={"observer": "corrected"}, **common)).metrics
    for variant in ("filtered", "ideal"):
        m = traj_of(
            scenario(controller={"observer": "corrected", "derivative": variant}, **common)
        ).metrics
        assert math.isnan(m["diverged_at"])
        assert m["track_rms.theta_l"] < 3 * base["track_rms.theta_l"] + 1e-3


def test_out_of_sector_time_counted():
    tr_m = traj_of(
        scenario(
            controller={"enabled": False},
            disturbance={"type": "none"},
            input={"type": "step", "amplitude": 4.0},
            duration=6.0,
        )
    )
    tr = tr_m.trajectory
    expect = np.sum(np.abs(tr["theta_l"]) > math.pi / 2) * 1e-3
    assert expect > 0.1
    assert tr_m.metrics["time_out_of_sector"] == pytest.approx(expect)
    assert np.all(tr["mu_1"] >= 0) and np.all(tr["mu_1"] <= 1)


def test_decimated_recording_is_the_full_one_subsampled():
    full = traj_of(scenario(fault=[{"type": "paper"}], duration=3.0))
    dec = traj_of(scenario(fault=[{"type": "paper"}], duration=3.0, record_every=10))
    for k in full.trajectory:
        assert np.array_equal(dec.trajectory[k], full.trajectory[k][::10], equal_nan=True), k
    # metrics are always accumulated at every step
    assert dec.metrics.keys() == full.metrics.keys()
    assert all(np.array_equal(dec.metrics[k], full.metrics[k], equal_nan=True) for k in dec.metrics)


def test_growth_metric_measures_a_known_exponential():
    """A linearly growing fault gives a tracking error growing like t without FTC; the
    growth metric is the ratio of the RMS over the last and first fifths of the window."""
    r = traj_of(
        scenario(
            controller={"enabled": False},
            disturbance={"type": "none"},
            input={"type": "zero"},
            duration=10.0,
            metrics={"window_start": 0.0},
            fault=[{"type": "step", "value": 0.01}],
        )
    )
    tr = r.trajectory
    e = tr["ref_theta_l"] - tr["theta_l"]
    first, last = e[:2000], e[-2000:]
    expect = np.sqrt(np.mean(last**2) / np.mean(first**2))
    assert r.metrics["track_growth.theta_l"] == pytest.approx(expect, rel=1e-9)
    assert r.metrics["track_growth_rate.theta_l"] == pytest.approx(math.log(expect) / 8.0)


def test_metric_names_are_the_metrics_a_run_reports() -> None:
    """The names the file checks accept are exactly the keys a real run reports."""
    from ftc.model.ts import output_matrix
    from ftc.sim.metrics import metric_names

    for outputs in ("full", "partial"):
        s = scenario(outputs=outputs, duration=1.5, controller={"gains": "design"})
        (r,) = run_scenarios([s], resolve_gains([s]))
        assert tuple(r.metrics) == metric_names(output_matrix(outputs))


def test_equivalent_fault_of_a_torque_constant_error_is_a_loss_of_effectiveness() -> None:
    """A plant whose Ktau is 80 % of the design's receives 0.8 u_act of the torque the
    design model expects: the equivalent actuator-channel fault is 0.8 u_act - u_f (here,
    with no injected fault, -0.2 u_f), written out from (123) and checked on the run's own
    recorded signals; on the design plant itself it is the injected fault."""
    s = scenario(
        duration=3.0, plant_scale={"Ktau": 0.8}, controller={"gains": "design"},
        metrics={"window_start": 1.0},
    )  # fmt: skip
    (r,) = run_scenarios([s], resolve_gains([s]), record=True)
    tr = r.recorded_trajectory()
    f_eq = 0.8 * tr["u_act"] - tr["u_f"]  # Ktau_p / Ktau_d = 0.8, every other entry equal
    np.testing.assert_allclose(f_eq, -0.2 * tr["u_f"], atol=1e-15)
    win = tr["t"] >= 1.0
    rms = float(np.sqrt(np.mean((f_eq - tr["fhat"])[win] ** 2)))
    assert r.metrics["fault_eq_est_rms"] == pytest.approx(rms, rel=1e-9)
    assert r.metrics["fault_eq_max"] == pytest.approx(float(np.abs(f_eq).max()), rel=1e-12)
    assert r.metrics["fault_max"] == 0.0  # nothing injected: "fhat = f" cannot be the test
    # the observer estimates the equivalent fault, not the (zero) injected one
    assert r.metrics["fault_eq_est_rms"] < 0.2 * r.metrics["fault_est_rms"]

    nominal = scenario(duration=3.0, controller={"gains": "design"},
                       fault=[{"type": "step", "value": 0.02, "start": 1.5}])  # fmt: skip
    (q,) = run_scenarios([nominal], resolve_gains([nominal]))
    for a, b in (("fault_eq_est_rms", "fault_est_rms"), ("fault_eq_max", "fault_max")):
        assert q.metrics[a] == q.metrics[b]
