"""The per-run saturation certificate of ``ftc validate`` (ftc/suite/saturation_region.py).

References: the inside flag re-evaluated here from the exported ``P`` and the run's own
recorded initial state (``zeta(0)^T P zeta(0)`` in numpy, the fault taken from the scenario
file and compared with the printed largest fault); convergence measured on the MuJoCo run's
trajectory; the not-covered reasons of the shipped stuck and loss scenarios.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ftc.config.scenario import load_scenario
from ftc.resources import VALIDATION_DIR
from ftc.suite.gains import resolve_gains
from ftc.suite.saturation_region import attach_certificates, coverage, format_certificates
from ftc.suite.validate import judge, run_suite

LIMITS = VALIDATION_DIR / "limits"


@pytest.fixture(scope="module")
def inside_run():
    """The shipped inside scenario, shortened to 12 s (metrics from 8 s), run on MuJoCo."""
    s = load_scenario(LIMITS / "f_inside_certified_region.toml")
    s = replace(s, duration=12.0, window_start=8.0)
    results, _, _ = run_suite([s], resolve_gains([s]))
    runs = judge(results)
    attach_certificates(results, runs)
    return s, results[0], runs[0]


def test_inside_flag_agrees_with_numpy(inside_run) -> None:
    s, r, entry = inside_run
    b = entry["saturation_certificate"]
    assert b["covered"] is True
    P = np.array(b["P"])
    assert np.all(np.linalg.eigvalsh((P + P.T) / 2) > 0)
    order = b["state_order"]
    tr = r.recorded_trajectory()
    f = s.faults[0].values["value"]  # the scenario file's constant fault
    z = np.zeros(len(order))
    for i, name in enumerate(order):
        kind, _, st = name.partition(":")
        if kind == "e_t":
            z[i] = tr[f"ref_{st}"][0] - tr[st][0]
        elif kind == "e_s":
            z[i] = tr[st][0] - tr[f"est_{st}"][0]
        elif kind == "e_f":
            z[i] = f - tr["fhat"][0]
    level = float(z @ P @ z)
    amp = abs(s.input.offset) + abs(s.input.amplitude)
    expect = level <= 1.0 and abs(f) <= b["largest_fault"] and amp <= b["largest_reference"]
    assert b["inside"] is expect is True
    assert level == pytest.approx(b["level"], rel=1e-9, abs=1e-12)
    assert 0 < level < 1
    assert f"{b['largest_fault']:.4g}" in format_certificates([entry])


def test_inside_run_converges_on_mujoco(inside_run) -> None:
    _, r, entry = inside_run
    tr = r.recorded_trajectory()
    late = tr["t"] > 8.0
    assert not entry["diverged"]
    # the link follows the reference model and fhat the 0.07 V fault at the end
    assert np.abs(tr["ref_theta_l"][late] - tr["theta_l"][late]).max() < 1e-3
    assert abs(tr["fhat"][-1] - 0.07) < 5e-3
    assert np.abs(tr["u_f"]).max() < r.scenario.voltage_limit


@pytest.mark.parametrize(
    ("file", "words"),
    [("c_stuck_value.toml", "stuck actuator"), ("b_loss_under_limit.toml", "loss of effectiveness"),
     ("a_paper_fault_saturated.toml", "time-varying")],
)  # fmt: skip
def test_not_covered_names_its_reason(file: str, words: str) -> None:
    reason, _, _ = coverage(load_scenario(LIMITS / file))
    assert words in reason
