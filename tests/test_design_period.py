"""``controller.gains = "design_period"``: the design for the scenario's control period.

The reference is the sampled-data certificate of each gains set at the period
(:func:`ftc.synthesis.sampled_certificate.certify_sampled`, itself checked against an
independently simulated loop in ``tests/test_sampled.py``) against what MuJoCo does: at a
20 ms period the continuous design is certified unstable and its run diverges; the design
for the period is certified and its run stays bounded, with its error after a step fault
decaying.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ftc import FTCError
from ftc.config.scenario import parse_scenario
from ftc.model.ts import build_ts_model
from ftc.suite.batch import run_scenarios
from ftc.suite.gains import GainsResolver
from ftc.synthesis.sampled import Timing
from ftc.synthesis.sampled_certificate import certify_sampled

PERIOD = 0.02


def scenario(gains: str, duration: float = 20.0, **controller: object):
    data = {
        "name": f"p20_{gains}",
        "duration": duration,
        "controller": {"gains": gains, "period": PERIOD, **controller},
        "input": {"type": "zero"},
        "disturbance": {"type": "none"},
        "fault": [{"type": "step", "value": 0.05, "start": 1.0}],
        "metrics": {"window_start": 2.0},
    }
    return parse_scenario(data, where="")


@pytest.fixture(scope="module")
def runs():
    resolver = GainsResolver()
    scenarios = [scenario("design"), scenario("design_period")]
    gains = resolver.all(scenarios)
    return scenarios, gains, run_scenarios(scenarios, gains)


def test_design_period_carries_its_period_and_is_shared(runs) -> None:
    scenarios, gains, _ = runs
    assert gains[0].period is None and gains[1].period == pytest.approx(PERIOD)
    # one design per distinct request: a second scenario at the same period reuses it
    resolver = GainsResolver()
    a = resolver(scenarios[1])
    assert resolver(scenario("design_period", duration=5.0)) is a


def test_certificate_verdicts_agree_with_mujoco(runs) -> None:
    scenarios, gains, results = runs
    ts = build_ts_model(scenarios[0].design_params, scenarios[0].outputs)
    timing = Timing(PERIOD, scenarios[0].dt)
    cont, disc = (certify_sampled(ts, g, timing) for g in gains)
    assert not cont.certified and max(cont.spectral_radius) > 1.0
    assert disc.certified and disc.decay_rate is not None and disc.decay_rate > 0.3
    # MuJoCo: the continuous design at 20 ms diverges, the design for the period does not
    assert not math.isnan(results[0].diverged_at)
    assert math.isnan(results[1].diverged_at)
    traj = results[1].trajectory
    assert traj is not None
    e = np.abs(traj["ref_theta_l"] - traj["theta_l"])
    t = traj["t"]
    early = e[(t > 1.0) & (t < 4.0)].max()
    late = e[t > 16.0].max()
    assert late < 0.05 * early  # the step fault's transient has decayed


def test_design_period_names_are_checked() -> None:
    with pytest.raises(FTCError, match="design_period"):
        scenario("design_periods")
