"""The limit-aware law: saturated command, back-calculation anti-windup, stuck detector.

References: today's law run without a limit (the paper's unlimited loop, bit for bit); an
independent scipy integration of the integral-state equation
``x_I' = H_int e_yr + E_aw (u_c - u_f)`` over the recorded signals; the scenario's own
stuck onset and value; the authority condition ``|u - K_f fhat| > V`` recomputed in numpy
from the recorded columns. Every random draw is seeded by the scenario seed.
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from test_engine import scenario  # a 4 s scenario on the paper's gains, keys merged

from ftc import FTCError
from ftc.config.campaign import parse_campaign
from ftc.config.scenario import parse_scenario
from ftc.control.antiwindup import DETECTION_DELAY
from ftc.control.gains import gains_from_json, paper_gains, save_gains
from ftc.sim.engine import run_batch
from ftc.sim.trajectory import STATE
from ftc.suite.batch import prepare, run_scenarios
from ftc.suite.gains import resolve_gains


def run(scenarios, record=True):
    return run_scenarios(scenarios, resolve_gains(scenarios), record=record)


def test_equals_the_unlimited_law_when_the_limit_is_never_reached():
    """A 10 V limit that the loop never reaches: the anti-windup loop (in the same batch as
    the unlimited one, so batching is exercised) equals today's law without a limit."""
    common = dict(fault=[{"type": "step", "start": 1.0, "value": 0.05}])
    free = scenario(name="free", **common)
    limited = scenario(name="limited", actuator={"voltage_limit": 10.0}, **common)
    assert free.anti_windup == "none" and limited.anti_windup == "back_calculation"
    a, b = run([free, limited])
    assert np.nanmax(np.abs(b.trajectory["u_f"])) < 1.0  # far from the limit
    for col in a.trajectory:
        np.testing.assert_array_equal(a.trajectory[col], b.trajectory[col], err_msg=col)
    np.testing.assert_array_equal(b.trajectory["u_c"], b.trajectory["u_f"])
    assert b.metrics["saturated_time"] == 0.0 and b.metrics["stuck_detected"] == 0.0
    same = [k for k in a.metrics if not k.startswith(("saturated", "authority", "stuck"))]
    np.testing.assert_array_equal([a.metrics[k] for k in same], [b.metrics[k] for k in same])


def test_back_calculation_matches_scipy(tmp_path: Path):
    """With K_P = K_D = K_f = 0 and K_I = 1 the law is u_f = u + x_I, so the recorded
    u_f - u is the integral state; it must equal an independent solve_ivp integration of
    x_I' = H_int e_yr + E_aw (u_c - u_f) with the recorded e_yr, u_c, u_f held over each
    step (the engine's zero-order hold) and E_aw from the gains file."""
    g = paper_gains()
    zero = np.zeros_like
    E = 7.0
    g = dataclasses.replace(
        g, KP=zero(g.KP), KD=zero(g.KD), Kf=zero(g.Kf), H_int=20 * g.H_int,
        anti_windup=np.array([[E]]), name="pi_only",
    )  # fmt: skip
    path = tmp_path / "pi.json"
    save_gains(g, path)
    s = scenario(
        duration=3.0,
        controller={"gains": str(path)},
        actuator={"voltage_limit": 0.06},
        disturbance={"type": "none"},
        input={"amplitude": 0.1},
    )
    (r,) = run([s])
    tr = r.trajectory
    assert r.metrics["saturated_time"] > 0.5  # the back-calculation term acts
    xI = tr["u_f"] - tr["u"]
    eyr = np.stack([tr[f"ref_{k}"] - tr[k] for k in STATE], axis=1)
    drive = eyr @ g.H_int[0] + E * (tr["u_c"] - tr["u_f"])
    dt = s.dt

    ref = [0.0]
    for k in range(drive.size - 1):  # held over each step, as the engine holds its inputs
        sol = solve_ivp(lambda _t, _x, k=k: [drive[k]], (0.0, dt), [ref[-1]],
                        method="DOP853", rtol=1e-12, atol=1e-14)  # fmt: skip
        ref.append(float(sol.y[0, -1]))
    np.testing.assert_allclose(xI, ref, rtol=0, atol=1e-12)
    # the back-calculation term is a sizeable part of the integral's drive, and keeps the
    # integral's share of the command near the limit (|u_f - u_c| stays small)
    assert np.abs(E * (tr["u_c"] - tr["u_f"])).max() > np.abs(eyr @ g.H_int[0]).max()
    assert np.abs(tr["u_f"] - tr["u_c"]).max() < 0.05


@pytest.fixture(scope="module")
def stuck_runs():
    """60 s with the actuator stuck at -0.2 V from 5 s under a 0.5 V limit: the limit-aware
    law and the paper's law in one batch; and a healthy run with a fault within authority.
    The certified design's gains (K_f = I), for which the detection delay is documented."""
    common = dict(duration=60.0, actuator={"voltage_limit": 0.5}, controller={"gains": "design"})
    stuck = [{"type": "stuck", "start": 5.0, "value": -0.2}]
    scen = [
        scenario(name="aw", fault=stuck, **common),
        scenario(
            name="none",
            fault=stuck,
            **{**common, "controller": {"gains": "design", "anti_windup": "none"}},
        ),
        scenario(name="healthy", fault=[{"type": "step", "start": 5.0, "value": 0.1}], **common),
    ]
    gains = resolve_gains(scen)
    inp, _, _ = prepare(scen, gains)
    return scen, gains, run_batch(inp, record=True, record_every=10)


def test_stuck_actuator_keeps_every_internal_state_bounded(stuck_runs):
    _, _, out = stuck_runs
    assert np.isnan(out.diverged_at[0])
    # every internal state of the controller (x_r, z, q, x_I, filter, fhat, xhat) over 60 s
    assert np.all(np.isfinite(out.internal_max[0])) and out.internal_max[0].max() < 10.0
    assert out.metrics[0]["command_max"] < 5.0 and out.metrics[0]["fault_est_max"] < 2.0
    assert abs(out.trajectory["u_f"][0]).max() < 5.0
    # the paper's law winds up behind the same stuck actuator and is stopped
    assert out.diverged_at[1] > 5.0 and "u_f" in out.diverged_cause[1]


def test_stuck_detector_within_its_documented_delay(stuck_runs):
    _, _, out = stuck_runs
    m = out.metrics[0]
    assert m["stuck_detected"] == 1.0
    assert 5.0 < m["stuck_detected_at"] <= 5.0 + DETECTION_DELAY
    assert m["stuck_value"] == pytest.approx(-0.2, abs=0.02)
    ev = [e for e in out.events[0] if "stuck" in e[2]]
    assert len(ev) == 1 and ev[0][0] == m["stuck_detected_at"]
    assert ev[0][2].startswith(f"actuator stuck at {m['stuck_value']:.3g} V from ")
    # no false alarm on a healthy actuator with a fault the law can compensate
    assert out.metrics[2]["stuck_detected"] == 0.0 and np.isnan(out.diverged_at[2])


def test_authority_event_matches_the_recorded_condition(stuck_runs):
    """``authority_exceeded_time`` is the time with |u - K_f fhat| > V, K_f blended by the
    recorded memberships, recomputed from the trajectory."""
    scen, gains, out = stuck_runs
    tr = {k: v[0] for k, v in out.trajectory.items()}
    kf = gains[0].Kf[:, 0, 0]
    need = tr["u"] - (tr["mu_1"] * kf[0] + tr["mu_2"] * kf[1]) * tr["fhat"]
    exceeded = np.abs(need) > 0.5
    every = 10  # the trajectory holds every 10th step
    assert out.metrics[0]["authority_exceeded_time"] == pytest.approx(
        exceeded.sum() * every * scen[0].dt, rel=0.05
    )
    first = tr["t"][np.argmax(exceeded)]
    assert abs(out.metrics[0]["authority_exceeded_at"] - first) <= every * scen[0].dt
    assert any(e[2].startswith("fault exceeds actuator authority") for e in out.events[0])


@pytest.mark.parametrize(
    ("mapping", "message"),
    [
        ({"controller": {"anti_windup": "clamp"}},
         "controller.anti_windup='clamp': expected one of back_calculation, none"),
        ({"controller": {"anti_windup": 1}}, "controller.anti_windup=1: expected one of"),
        ({"controller": {"anti_windup": "back_calculation"}},
         "controller.anti_windup='back_calculation' needs the limit it works against"),
        ({"fault": [{"type": "paper", "scale": "x"}]}, "fault[0].scale"),
    ],
)  # fmt: skip
def test_bad_scenario_options_are_one_line_errors(mapping, message):
    with pytest.raises(FTCError) as exc:
        parse_scenario({"name": "bad", **mapping})
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_bad_gains_and_campaign_values_are_one_line_errors(tmp_path: Path):
    data = paper_gains().to_json()
    for bad, msg in (([[1.0, 2.0]], "'anti_windup' has size 2 on axis 1 (p)"),
                     ([[math.inf]], "'anti_windup' contains a non-finite value"),
                     ([["a"]], "key 'anti_windup' is not a numeric array")):  # fmt: skip
        with pytest.raises(FTCError) as exc:
            gains_from_json({**data, "anti_windup": bad}, "g.json")
        assert msg in str(exc.value) and "\n" not in str(exc.value)
    camp = {"base": {"duration": 2.0, "metrics": {"window_start": 0.5}}, "samples": 1,
            "fault_family": [{"name": "lim", "voltage_limit": -1.0, "fault": []}]}  # fmt: skip
    with pytest.raises(FTCError) as exc:
        parse_campaign(camp, str(tmp_path / "c.toml"))
    assert "fault_family[0].voltage_limit" in str(exc.value)


def test_cli_refuses_a_bad_option_in_one_line(tmp_path: Path):
    f = tmp_path / "bad.toml"
    f.write_text('name = "bad"\n[controller]\nanti_windup = "clamp"\n')
    p = subprocess.run(
        [sys.executable, "-m", "ftc.cli", "validate", str(f), "--out", str(tmp_path / "o")],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "controller.anti_windup='clamp'" in lines[0]
    assert not (tmp_path / "o").exists()


def test_gains_file_round_trips_the_anti_windup_field(tmp_path: Path):
    g = dataclasses.replace(paper_gains(), anti_windup=np.array([[3.5]]))
    save_gains(g, tmp_path / "g.json")
    data = json.loads((tmp_path / "g.json").read_text())
    assert data["anti_windup"] == [[3.5]]
    assert "anti_windup" not in paper_gains().to_json()  # absent: the default
