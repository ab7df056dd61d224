"""The run-size estimate prices a batch at the loop the engine runs it on.

Reference: :func:`ftc.sim.engine.engine_path` on the real batch inputs of each scenario
(:func:`ftc.suite.batch.prepare`, the paper's printed gains: no design), against the
constants :func:`ftc.sim.runsize.run_time` uses.
"""

from __future__ import annotations

import pytest

from ftc.config.scenario import parse_scenario
from ftc.sim import runsize
from ftc.sim.engine import engine_path
from ftc.sim.kernel import available
from ftc.suite.batch import prepare
from ftc.suite.gains import resolve_gains

BIAS = {"type": "bias", "value": 0.1, "start": 0.5}
#: name: (scenario keys, the loop the engine is expected to choose)
CASES = {
    "every step": ({}, "kernel"),
    "period": ({"controller": {"gains": "paper", "period": 0.01}}, "kernel"),
    "period and delay": (
        {"controller": {"gains": "paper", "period": 0.005, "input_delay": 1}},
        "kernel",
    ),
    "exact": (
        {"controller": {"gains": "paper", "period": 0.005, "discretisation": "exact"}},
        "numpy",
    ),
    "detection": ({"detection": {}, "fault": [BIAS]}, "numpy"),
    "sensor fault": (
        {"sensor_fault": [{"type": "bias", "channel": "theta_l", "value": 0.01}]},
        "numpy",
    ),
    "triggered": (
        {"fault": [{"type": "bias", "value": 0.1, "when": "abs(theta_l) > 0.1"}]},
        "numpy",
    ),
}


@pytest.mark.parametrize("name", CASES)
def test_estimate_prices_the_engines_loop(name, monkeypatch):
    if not available():
        pytest.skip("numba is not installed")
    monkeypatch.delenv("FTC_ENGINE", raising=False)
    data = {"name": "r", "duration": 1.0, "dt": 1e-3, "metrics": {"window_start": 0.5},
            "controller": {"gains": "paper"}, **CASES[name][0]}  # fmt: skip
    s = parse_scenario(data)
    inp, _, _ = prepare([s], resolve_gains([s]))
    T, B, N = s.steps, 3, s.timing.period_steps
    path = engine_path(inp)
    assert path == CASES[name][1]
    if path == "kernel":
        per_run = runsize.STEP_SECONDS_PER_RUN + runsize.CONTROL_SECONDS_PER_RUN / N
        expected = T * (runsize.STEP_SECONDS + B * per_run)
    else:
        expected = T * (runsize.NUMPY_STEP_SECONDS + B * runsize.NUMPY_STEP_SECONDS_PER_RUN)
    assert runsize.run_time(T, B, s.timing, s.sensing) == pytest.approx(expected, rel=1e-12)
