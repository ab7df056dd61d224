"""The compiled kernel prototype (ftc/sim/kernel.py) against the engine it is to replace.

Reference: :func:`ftc.sim.engine.run_batch` (itself checked against scipy's integration of
(123) in tests/test_engine.py) on 5 s of the paper's scenario c with the certified design,
in a batch with a second run that also has a sinusoidal fault and a loss of effectiveness
from t = 1 s (the paper fault starts at 10 s). The two are not bit-identical: the kernel's
mat-vecs and blends sum in a fixed order without FMA, numpy's batched matmul uses BLAS
kernels with their own order; the per-operation round-off (1e-16 relative) stays near that
size in a contracting closed loop. Tolerance: 1e-12 of each column's largest magnitude,
1e-12 relative on the metrics (measured: about 2e-13 and 5e-15). A run driven past a state
bound stops at the engine's step with the same NaN tail. MuJoCo stepped from compiled code
gives exactly what ``mujoco.batch`` gives.

Skipped without numba (the dependency comes with the mismatch statistics' change).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from ftc import FTCError
from ftc.sim.actuator import FaultSpec
from ftc.sim.engine import run_batch
from ftc.sim.kernel import available, run_kernel
from ftc.sim.trajectory import MEASURED
from ftc.suite.batch import prepare
from ftc.suite.gains import resolve_gains
from ftc.suite.validate import collect_scenarios

pytestmark = pytest.mark.skipif(
    not available(), reason="numba is not installed: the compiled kernel cannot run"
)

TOL = 1e-12
STEPPERS = ("batch", "plant", "compiled")


def scenarios():
    sc = next(s for s in collect_scenarios([]) if s.name == "c_fault_ftc_design")
    sc = replace(sc, duration=5.0, window_start=1.0)
    extra = (
        FaultSpec("sinusoid", 1.0, math.inf, {"amplitude": 0.02, "frequency": 3.0}),
        FaultSpec("loss", 2.0, math.inf, {"rho": 0.2}),
    )
    other = replace(sc, seed=2, faults=(*sc.faults, *extra))
    return [sc, other]


@pytest.fixture(scope="module")
def runs():
    scen = scenarios()
    gains = resolve_gains(scen)
    ref = run_batch(prepare(scen, gains)[0], record=True)
    out = {s: run_kernel(prepare(scen, gains)[0], record=True, stepper=s)
           for s in STEPPERS}  # fmt: skip
    return ref, out


@pytest.mark.parametrize("stepper", STEPPERS)
def test_trajectory_matches_engine(runs, stepper):
    ref, out = runs
    got = out[stepper]
    assert got.trajectory is not None and ref.trajectory is not None
    assert np.isnan(got.diverged_at).all() and np.isnan(ref.diverged_at).all()
    assert np.abs(ref.trajectory["f"][1]).max() > 0.01  # the second run has a fault
    for name, want in ref.trajectory.items():
        if name in MEASURED:  # the measured outputs came with the sensing work after the spike
            continue
        have = got.trajectory[name]
        scale = np.abs(want).max(axis=1, keepdims=True)
        err = np.abs(have - want)
        assert (err <= TOL * scale).all(), (name, float((err / np.maximum(scale, 1e-300)).max()))


@pytest.mark.parametrize("stepper", STEPPERS)
def test_metrics_match_engine(runs, stepper):
    ref, out = runs
    for want, have in zip(ref.metrics, out[stepper].metrics, strict=True):
        assert want.keys() == have.keys()
        for k, v in want.items():
            if math.isnan(v):
                assert math.isnan(have[k]), k
            else:
                assert have[k] == pytest.approx(v, rel=TOL, abs=1e-300), k
    np.testing.assert_allclose(out[stepper].internal_max, ref.internal_max, rtol=TOL, atol=0)


def test_refuses_what_it_does_not_implement():
    sc = replace(scenarios()[0], duration=0.01, voltage_limit=5.0)
    inp = prepare([sc], resolve_gains([sc]))[0]
    with pytest.raises(FTCError, match="limit-aware law"):
        run_kernel(inp)


def test_compiled_stepping_is_mujoco_batch(runs):
    """MuJoCo stepped from compiled code (mj_setState / mj_step / mj_getState by address,
    one MjData per scenario) gives exactly the trajectory of stepping ``mujoco.batch``."""
    _, out = runs
    for name, want in out["batch"].trajectory.items():
        np.testing.assert_array_equal(out["compiled"].trajectory[name], want, err_msg=name)


@pytest.mark.parametrize("stepper", STEPPERS)
def test_divergence_matches_engine(stepper):
    """A 10 kV step fault from 0.3 s drives omega_m past its bound: the run stops at the
    engine's step, with the same NaN tail and the metrics up to the stop."""
    sc = replace(scenarios()[0], duration=1.0, window_start=0.1)
    big = replace(sc, seed=3, faults=(FaultSpec("step", 0.3, math.inf, {"value": 1e4}),))
    scen = [sc, big]
    gains = resolve_gains(scen)
    ref = run_batch(prepare(scen, gains)[0], record=True)
    out = run_kernel(prepare(scen, gains)[0], record=True, stepper=stepper)
    assert math.isnan(ref.diverged_at[0]) and 0.3 < ref.diverged_at[1] < 1.0
    np.testing.assert_array_equal(out.diverged_at, ref.diverged_at)
    assert "beyond" in ref.diverged_cause[1] and "beyond its bound" in out.diverged_cause[1]
    for name, want in ref.trajectory.items():
        if name in MEASURED:
            continue
        np.testing.assert_array_equal(np.isnan(out.trajectory[name]), np.isnan(want), name)
    for k, v in ref.metrics[1].items():
        assert (math.isnan(v) and math.isnan(out.metrics[1][k])) or out.metrics[1][
            k
        ] == pytest.approx(v, rel=TOL), k
