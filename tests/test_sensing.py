"""Sensor faults, conditional triggers and detection metrics against independent references.

References: the true states of the same scenario run without the sensor fault (the plant
must not see a sensor fault), the fault formulas applied by hand to the recorded true
states, a plain-Python state machine of the trigger semantics run over a reference
trajectory, numpy's own evaluation of the conditions, and the detection definitions
recomputed from the recorded trajectory (residual ``y_meas - xhat`` over the scales).
"""

from __future__ import annotations

import math
import pickle
from typing import Any

import numpy as np
import pytest

from ftc import FTCError
from ftc.config.scenario import parse_scenario
from ftc.sim.condition import parse_condition
from ftc.sim.detection import default_scales
from ftc.sim.trajectory import MEASURED, STATE
from ftc.suite.batch import run_scenarios, sensing
from ftc.suite.gains import resolve_gains

DT = 1e-3
BASE: dict[str, Any] = {
    "duration": 3.0,
    "dt": DT,
    "seed": 3,
    "controller": {"gains": "design"},
    "disturbance": {"type": "gaussian", "std": 1.0, "period": 0.01},
    "metrics": {"window_start": 0.0},
}
ONSET = 1.0
K_ON = int(round(ONSET / DT))


def scenario(name: str, **kw: Any) -> Any:
    data = {**BASE, "name": name, **kw}
    return parse_scenario(data, where="")


def run(*scenarios: Any) -> dict[str, Any]:
    out = run_scenarios(list(scenarios), resolve_gains(list(scenarios)))
    return {r.scenario.name: r for r in out}


SENSOR_CASES = {
    "bias": {"type": "bias", "channel": "theta_l", "value": 0.01},
    "drift": {"type": "drift", "channel": "theta_m", "slope": 0.02, "offset": 0.001},
    "scale": {"type": "scale", "channel": "omega_m", "gain": 0.5},
    "stuck": {"type": "stuck", "channel": "omega_l", "value": 0.3},
    "hold": {"type": "dropout", "channel": "theta_l", "mode": "hold"},
    "nan": {"type": "dropout", "channel": "theta_l", "mode": "nan", "end": 1.5},
    "noise": {"type": "noise", "channel": "theta_l", "std": 0.01, "end": 2.0},
}


@pytest.mark.parametrize("enabled", [False, True], ids=["controller-off", "controller-on"])
def test_sensor_fault_changes_the_measurement_not_the_plant(enabled: bool) -> None:
    ctrl = {"gains": "design", "enabled": enabled}
    ref = scenario("ref", controller=ctrl)
    cases = [
        scenario(k, controller=ctrl, sensor_fault=[{**f, "start": ONSET}])
        for k, f in SENSOR_CASES.items()
    ]
    res = run(ref, *cases)
    true = res["ref"].recorded_trajectory()
    t = true["t"]
    for name, f in SENSOR_CASES.items():
        tr = res[name].recorded_trajectory()
        # the plant: bit for bit the run without the sensor fault, for the whole run with
        # the controller off, up to the onset step (its state) with it on
        upto = len(t) if not enabled else K_ON + 1
        for s in STATE:
            assert np.array_equal(tr[s][:upto], true[s][:upto]), (name, s)
            assert np.array_equal(tr[f"y_{s}"][:K_ON], true[s][:K_ON]), (name, s)
        if enabled:
            assert not np.array_equal(tr["theta_l"], true["theta_l"]), name
        ch, y = f["channel"], tr[f"y_{f['channel']}"]
        x = tr[ch]
        on = (t >= ONSET) & (t < f.get("end", math.inf))
        expected = {
            "bias": x + 0.01,
            "drift": x + 0.001 + 0.02 * (t - ONSET),
            "scale": 0.5 * x,
            "stuck": np.full_like(x, 0.3),
            "hold": np.full_like(x, x[K_ON - 1]),
            "nan": np.full_like(x, np.nan),
        }
        if name == "noise":
            burst = (y - x)[on]
            assert 0.009 < burst.std() < 0.011 and abs(burst.mean()) < 0.002
        else:
            np.testing.assert_allclose(y[on], expected[name][on], rtol=0, atol=1e-12)
        after = ~on & (t >= ONSET)  # the windows that end: the sensor reads true again
        assert np.array_equal(y[after], x[after]), name


def test_nan_dropout_is_held_by_the_controller() -> None:
    """A NaN sample never reaches the observer: the run stays finite and its estimate of the
    dropped channel is the one of a silent hold (the same held value)."""
    hold = scenario("hold", sensor_fault=[{**SENSOR_CASES["hold"], "start": ONSET, "end": 1.5}])
    nan = scenario("nan", sensor_fault=[{**SENSOR_CASES["nan"], "start": ONSET}])
    res = run(hold, nan)
    a, b = res["hold"].recorded_trajectory(), res["nan"].recorded_trajectory()
    assert np.isnan(b["y_theta_l"][K_ON:1500]).all() and np.isfinite(b["est_theta_l"]).all()
    for s in STATE:
        assert np.array_equal(a[s], b[s]) and np.array_equal(a[f"est_{s}"], b[f"est_{s}"])
    assert res["nan"].metrics["diverged"] == 0


def test_noise_burst_is_seeded_per_scenario() -> None:
    f = {**SENSOR_CASES["noise"], "start": ONSET}
    alone = run(scenario("n", sensor_fault=[f]))["n"].recorded_trajectory()
    batched = run(scenario("m", seed=9), scenario("n", sensor_fault=[f]))["n"]
    assert np.array_equal(alone["y_theta_l"], batched.recorded_trajectory()["y_theta_l"])


# --------------------------------------------------------------------------------------
# Triggers
# --------------------------------------------------------------------------------------


def test_conditions_evaluate_like_numpy() -> None:
    rng = np.random.default_rng(0)
    env = {s: rng.standard_normal(50) for s in STATE} | {"t": np.float64(2.5)}
    cases = {
        "abs(theta_l) > 0.1 and t >= 2": (np.abs(env["theta_l"]) > 0.1) & (2.5 >= 2),
        "not (omega_m < -0.5 or max(theta_m, theta_l) >= 1)": ~(
            (env["omega_m"] < -0.5) | (np.maximum(env["theta_m"], env["theta_l"]) >= 1)
        ),
        "-1 < sin(theta_m) * 2 ** 2 <= cos(pi * omega_l)": (-1 < np.sin(env["theta_m"]) * 4)
        & (np.sin(env["theta_m"]) * 4 <= np.cos(np.pi * env["omega_l"])),
        "sqrt(abs(theta_l)) + min(1, 2, omega_l) != exp(0)": (
            np.sqrt(np.abs(env["theta_l"])) + np.minimum(1, np.minimum(2, env["omega_l"])) != 1
        ),
    }
    for text, expected in cases.items():
        assert np.array_equal(np.asarray(parse_condition(text)(env), dtype=bool), expected), text
    # a scenario with a trigger survives pickling (campaign workers get scenarios so)
    sc = scenario("p", fault=[{"type": "bias", "value": 0.1, "when": "abs(theta_l) > 0.1"}])
    back = pickle.loads(pickle.dumps(sc)).faults[0].trigger.when
    assert np.array_equal(back(env), np.abs(env["theta_l"]) > 0.1)


@pytest.mark.parametrize(
    ("text", "token"),
    [
        ("__import__('os') > 0", "__import__"),
        ("theta_l.real > 0", "theta_l.real"),
        ("(lambda: 1)() > 0", "lambda"),
        ("theta_l[0] > 0", "theta_l[0]"),
        ("os > 1", "'os'"),
        ("open('x') > 0", "open"),
        ("abs(theta_l)", "not a comparison"),
        ("theta_l > 'a'", "'a'"),
        ("theta_l > 0; 1", "not a condition"),
        ("abs(x=theta_l) > 0", "keyword"),
        ("(" * 200 + "1" + ")" * 200 + " > 0", "longer than"),
        ("t in [1]", "operator"),
        ("t is t", "operator"),
        ("[t for t in ()] > 0", "ListComp"),
    ],
)
def test_conditions_refuse_code(text: str, token: str) -> None:
    with pytest.raises(FTCError, match=None) as err:
        parse_condition(text)
    assert token in str(err.value) and "\n" not in str(err.value)


def trigger_mask(cond_on: np.ndarray, cond_off: np.ndarray | None, every: bool) -> np.ndarray:
    """The documented semantics of when / until / repeat, step by step, in plain Python."""
    active, done, out = False, False, []
    for k in range(cond_on.shape[0]):
        if active:
            if cond_off is not None and cond_off[k]:
                active, done = False, not every
            elif cond_off is None and every and not cond_on[k]:
                active = False
        elif not done and cond_on[k]:
            active = True
        out.append(active)
    return np.array(out)


def test_triggered_faults_start_and_end_as_documented() -> None:
    """With the controller off a sensor fault leaves the plant alone, so the conditions hold
    where they hold on the reference run; an actuator fault starts at the first step its
    condition holds on the reference (the plant equals it up to that step)."""
    off = {"gains": "design", "enabled": False}
    when, until = "theta_l > 0.02", "theta_l < -0.01"
    specs = {
        "once": {"when": when},
        "once_until": {"when": when, "until": until},
        "every_until": {"when": when, "until": until, "repeat": "every"},
        "every_level": {"when": when, "repeat": "every"},
    }
    drift = {"type": "drift", "channel": "theta_m", "slope": 1.0}
    cases = [
        scenario(k, controller=off, sensor_fault=[{**drift, **v}]) for k, v in specs.items()
    ]
    act = scenario("act", controller=off, fault=[{"type": "bias", "value": 0.2, "when": when}])
    res = run(scenario("ref", controller=off), act, *cases)
    ref = res["ref"].recorded_trajectory()
    t, th = ref["t"], ref["theta_l"]
    k0 = int(np.argmax(th > 0.02))
    assert 0 < k0 < len(t) - 1
    for name, v in specs.items():
        tr = res[name].recorded_trajectory()
        off_at = th < -0.01 if "until" in v else None
        mask = trigger_mask(th > 0.02, off_at, v.get("repeat") == "every")
        seen = tr["y_theta_m"] != tr["theta_m"]
        rises = np.diff(np.r_[False, mask].astype(int)) == 1
        seen[rises] = True  # the drift is 0 at its onset
        assert np.array_equal(seen, mask), name
        # the ramp restarts at each activation: y - x = t - t_on
        starts = np.flatnonzero(np.diff(np.r_[False, mask].astype(int)) == 1)
        for s0 in starts:
            run_end = s0 + int(np.argmin(mask[s0:])) if not mask[s0:].all() else len(t)
            np.testing.assert_allclose((tr["y_theta_m"] - tr["theta_m"])[s0:run_end],
                                       t[s0:run_end] - t[s0], atol=1e-12)  # fmt: skip
    a = res["act"].recorded_trajectory()
    f = a["u_act"] - a["u_c"]
    assert np.all(f[:k0] == 0) and np.allclose(f[k0:], 0.2, atol=1e-12)
    for s in STATE:
        assert np.array_equal(a[s][: k0 + 1], ref[s][: k0 + 1])
    (t_ev, level, text), *_ = res["act"].events  # the run's event: when it fired
    assert (t_ev, level) == (t[k0], "WARN") and "when theta_l > 0.02" in text


# --------------------------------------------------------------------------------------
# Detection
# --------------------------------------------------------------------------------------


def first_alarm(r: np.ndarray, thr: float, P: int, k_from: int) -> int:
    """The first step from ``k_from`` starting a run of ``P`` crossings of any channel."""
    over = r > thr
    for k in range(k_from, over.shape[0] - P + 1):
        for c in range(over.shape[1]):
            if over[k : k + P, c].all() and (k == k_from or not over[k - 1, c]):
                return k
    return -1


def test_detection_delay_of_a_known_bias() -> None:
    """The online metrics equal the definitions recomputed from the recorded trajectory."""
    det = {"threshold": 5.0, "persist": 0.01}
    s_b = scenario("bias", detection=det,
                   sensor_fault=[{"type": "bias", "channel": "theta_l", "value": 0.01,
                                  "start": ONSET}])  # fmt: skip
    a_b = scenario("act", detection=det, fault=[{"type": "bias", "value": 0.05, "start": ONSET}])
    free = scenario("free", detection=det)
    res = run(s_b, a_b, free)
    s_y, s_f = default_scales(list(STATE), 1.0, ())
    scale = np.array([s_f, *s_y])
    for name in ("bias", "act", "free"):
        tr, m = res[name].recorded_trajectory(), res[name].metrics
        ey = np.stack([tr.get(f"y_{s}", tr[s]) - tr[f"est_{s}"] for s in STATE], axis=1)
        r = np.abs(np.concatenate([tr["fhat"][:, None], ey], axis=1)) / scale
        P = 10
        if name == "free":
            assert m["detection.false_alarms"] == 0 and m["detection.false_alarm_rate"] == 0
            assert math.isnan(m["detection.delay"]) and math.isnan(m["detection.isolation"])
            assert first_alarm(r, 5.0, P, 0) == -1
            continue
        k = first_alarm(r, 5.0, P, K_ON)
        assert k >= K_ON
        assert m["detection.onset"] == pytest.approx(ONSET, abs=1e-12)
        assert m["detection.delay"] == pytest.approx((k - K_ON) * DT, abs=1e-9)
        assert m["detection.alarm_at"] == pytest.approx((k + P - 1) * DT, abs=1e-9)
        assert m["detection.false_alarms"] == (first_alarm(r[:K_ON], 5.0, P, 0) >= 0)
    assert res["bias"].metrics["detection.delay"] == 0.0  # the bias enters e_y at once
    assert res["act"].metrics["detection.isolation"] == 0  # the actuator
    assert res["bias"].metrics["detection.isolated_kind"] == 1  # a sensor
    # the misattribution: the whole fault estimate under a sensor fault
    fh = res["bias"].recorded_trajectory()["fhat"][K_ON:]
    assert res["bias"].metrics["sensor_fault.fhat_max"] == pytest.approx(np.abs(fh).max())


def test_no_option_no_work() -> None:
    """Without a sensor fault, trigger or [detection] the engine gets no sensing object,
    and the trajectory holds no measured columns (they would repeat the true state)."""
    s = scenario("plain", fault=[{"type": "bias", "value": 0.05, "start": ONSET}])
    assert sensing([s], np.eye(4), DT) is None
    r = run(s)["plain"]
    assert math.isnan(r.metrics["detection.delay"])
    assert not set(MEASURED) & set(r.recorded_trajectory())


def test_fhat_misattributes_a_sensor_bias_as_the_motor_equation_says() -> None:
    """The finding of docs/sensing.md: a constant sensor bias ends up in the fault estimate
    as the voltage that explains it through the motor's equation,
    ``Ktau fhat = k (b_theta_m - b_theta_l) + Bv b_omega_m`` (Table 1's k, Bv, Ktau), and a
    bias on omega_l (not in the motor's row) leaves it at zero."""
    from ftc.model.params import Params

    p = Params()
    b = 0.01
    cases = {"theta_m": p.k * b, "theta_l": -p.k * b, "omega_m": p.Bv * b, "omega_l": 0.0}
    runs = run(*(
        scenario(ch, duration=6.0, sensor_fault=[{"type": "bias", "channel": ch, "value": b,
                                                  "start": ONSET}])
        for ch in cases
    ))  # fmt: skip
    for ch, torque in cases.items():
        tr = runs[ch].recorded_trajectory()
        late = tr["fhat"][tr["t"] >= 4.0].mean()  # settled, averaged over the disturbance
        assert late == pytest.approx(torque / p.Ktau, abs=2e-4), ch


def test_calibrated_scales_at_a_period_with_a_measurement_delay() -> None:
    """At a 5 ms period reading the measurement one period late the default scales are the
    residuals' RMS over the first half of the fault-free stretch (docs/sensing.md,
    "Scales"), recomputed here from the recorded trajectory: the residual the controller
    saw (the measurement of ``d_y`` earlier at the last control instant, minus the held
    estimate). The fault-free run has no false alarm at the default threshold, where the
    1 ms constants alarm; a 0.01 rad bias is raised within ``d_y + persist + Ts``."""
    Ts, N, d_y, persist, onset = 0.005, 5, 5, 0.02, 4.0
    ctrl = {"gains": "design", "period": Ts, "measurement_delay": 1}
    free = scenario("free", duration=6.0, controller=ctrl, detection={})
    bias = scenario("bias", duration=6.0, controller=ctrl,
                    sensor_fault=[{"type": "bias", "channel": "theta_l", "value": 0.01,
                                   "start": onset}])  # fmt: skip
    assert free.detection.calibrate == (0.0, 3.0) and bias.detection.calibrate == (0.0, 2.0)
    res = run(free, bias)
    s_y, s_f = default_scales(list(STATE), 1.0, ())
    fixed = np.array([s_f, *s_y])
    P = int(round(persist / DT))
    for name, (t0, t1) in (("free", (0.0, 3.0)), ("bias", (0.0, 2.0))):
        tr, m = res[name].recorded_trajectory(), res[name].metrics
        t = tr["t"]
        k = np.arange(len(t))
        seen = np.maximum(k - k % N - d_y, 0)  # the sample the last control instant read
        ey = np.stack([tr.get(f"y_{s}", tr[s])[seen] - tr[f"est_{s}"] for s in STATE], axis=1)
        res_abs = np.abs(np.concatenate([tr["fhat"][:, None], ey], axis=1))
        win = (t >= t0) & (t < t1)
        scale = np.sqrt((res_abs[win] ** 2).mean(axis=0))
        r = res_abs / scale
        k1 = int(np.argmax(t >= t1))
        if name == "free":
            assert m["detection.false_alarms"] == 0 and m["detection.false_alarm_rate"] == 0
            assert first_alarm(r, 5.0, P, k1) == -1
            # the paper loop's constants alarm on the same fault-free residuals
            assert first_alarm(res_abs / fixed, 5.0, P, k1) >= 0
            continue
        k_on = int(round(onset / DT))
        assert m["detection.false_alarms"] == 0 == (first_alarm(r[:k_on], 5.0, P, k1) >= 0)
        k = first_alarm(r, 5.0, P, k_on)
        assert m["detection.delay"] == pytest.approx((k - k_on) * DT, abs=1e-9)
        assert m["detection.alarm_at"] - onset <= d_y * DT + persist + Ts + 1e-9
        assert m["detection.isolated_kind"] == 1
