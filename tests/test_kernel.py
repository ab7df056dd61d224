"""The compiled engine path (ftc/sim/kernel.py) against the numpy loop it replaces.

Reference: :func:`ftc.sim.engine.run_numpy` (itself checked against scipy's integration of
(123) in tests/test_engine.py, and the reference path for every configuration) on 3 s of
the default suite's five runs (the paper's scenarios a to e: controller off and on, the
designed and the printed gains, the corrected and the printed observer) in one batch,
plus a run of scenario c with a sinusoidal fault, a loss of effectiveness and a stuck
actuator window held at its onset command, and runs of the limit-aware law (a stuck
actuator detected, a fault beyond the limit), the ideal and filtered derivatives, and a
control period with measurement and input delays. The two are not bit-identical: the kernel's
mat-vecs and blends sum in a fixed order without FMA, numpy's batched matmul uses BLAS
kernels with their own order; the per-operation round-off (1e-16 relative) stays near
that size in a contracting closed loop. Tolerance: 1e-12 of each column's largest
magnitude, 1e-12 relative or 1e-15 absolute on the metrics (measured: at most 2e-14
and 5e-13 relative; an estimation error rms of 1.7e-5 differs by 1.8e-18, 1e-12 of it),
and absolute 1e-12 /s on the growth rates ``ln(growth) / span``: their error is the growth's
relative error over the span, and relative to a small rate it grows (2e-12 at 0.066 /s). A run
driven past a state bound stops at the numpy loop's step with the same NaN tail and the
same cause text.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from ftc import FTCError
from ftc.model.plant import BatchPlant
from ftc.sim.actuator import FaultSpec
from ftc.sim.engine import ENGINE_ENV, engine_path, run_batch, run_numpy
from ftc.sim.kernel import available, run_kernel
from ftc.sim.sensor import SensorFaultSpec
from ftc.suite.batch import prepare
from ftc.suite.gains import resolve_gains
from ftc.suite.validate import collect_scenarios

pytestmark = pytest.mark.skipif(
    not available(), reason="numba is not installed: the compiled kernel cannot run"
)

TOL = 1e-12
#: The absolute floor on metrics: errors (x - xhat, ...) are differences of states of
#: order 1 whose round-off is 1e-16, so a small error's relative difference is larger.
ATOL = 1e-15


def paper(duration: float = 3.0):
    return [replace(s, duration=duration, window_start=1.0) for s in collect_scenarios([])]


def faulty(sc):
    extra = (
        FaultSpec("sinusoid", 1.0, math.inf, {"amplitude": 0.02, "frequency": 3.0}),
        FaultSpec("loss", 2.0, math.inf, {"rho": 0.2}),
        FaultSpec("stuck", 1.2, 1.7, {}),
    )
    return replace(sc, seed=2, faults=(*sc.faults, *extra))


def both(scen, record=True):
    gains = resolve_gains(scen)
    ref = run_numpy(prepare(scen, gains)[0], record=record)
    got = run_kernel(prepare(scen, gains)[0], record=record)
    return ref, got


def assert_same(ref, got):
    """Trajectories within TOL of each column's scale, NaN where the reference has NaN;
    metrics and internal maxima within TOL relative; the same stops and causes."""
    np.testing.assert_array_equal(got.diverged_at, ref.diverged_at)
    assert got.diverged_cause == ref.diverged_cause
    assert ref.trajectory is not None and got.trajectory is not None
    assert got.trajectory.keys() == ref.trajectory.keys()
    for name, want in ref.trajectory.items():
        have = got.trajectory[name]
        np.testing.assert_array_equal(np.isnan(have), np.isnan(want), err_msg=name)
        scale = np.nanmax(np.abs(np.nan_to_num(want, nan=0.0)), axis=1, keepdims=True)
        err = np.nan_to_num(np.abs(have - want), nan=0.0)
        assert (err <= TOL * scale).all(), (name, float((err / np.maximum(scale, 1e-300)).max()))
    for want, have in zip(ref.metrics, got.metrics, strict=True):
        assert want.keys() == have.keys()
        for k, v in want.items():
            if math.isnan(v):
                assert math.isnan(have[k]), k
            else:  # a rate ln(growth) / span: absolute, its growth's relative error / span
                atol = TOL if k.startswith("track_growth_rate.") else ATOL
                assert have[k] == pytest.approx(v, rel=TOL, abs=atol), k
    np.testing.assert_allclose(got.internal_max, ref.internal_max, rtol=TOL, atol=0)


@pytest.fixture(scope="module")
def paper_runs():
    scen = paper()
    c = next(s for s in scen if s.name == "c_fault_ftc_design")
    return both([*scen, faulty(c)])


def test_paper_scenarios_match_numpy_loop(paper_runs):
    ref, got = paper_runs
    assert np.isnan(ref.diverged_at).all()
    assert np.abs(ref.trajectory["f"][-1]).max() > 0.01  # the extra run has a fault
    assert_same(ref, got)


def test_stuck_actuator_holds_the_onset_command(paper_runs):
    """Independent of the numpy loop: during the stuck window [1.2, 1.7) s the actuator
    input is the command at its onset (0.2 s loss of effectiveness not yet active), and
    the command moves meanwhile."""
    _, got = paper_runs
    tr = got.trajectory
    t = tr["t"][-1]
    inside = (t >= 1.2 - 1e-9) & (t < 1.7 - 1e-9)
    k0 = int(np.flatnonzero(inside)[0])
    u_act, u_c = tr["u_act"][-1], tr["u_c"][-1]
    np.testing.assert_array_equal(u_act[inside], u_c[k0])
    assert np.ptp(u_c[inside]) > 0
    assert u_act[k0 + int(inside.sum())] != u_c[k0]


def test_limit_aware_law_with_stuck_actuator_matches_numpy_loop():
    """The limit-aware law (saturated command, back-calculation, stuck detector): a run
    stuck at 0.05 V under a 0.5 V limit (detected, then integral and adaptation frozen)
    and one whose step fault exceeds a 0.12 V limit give the numpy loop's trajectories,
    metrics and event texts; the stuck run is detected within the documented delay."""
    from ftc.control.antiwindup import DETECTION_DELAY

    sc = next(s for s in paper(6.0) if s.name == "c_fault_ftc_design")
    stuck = replace(sc, seed=2, voltage_limit=0.5,
                    faults=(FaultSpec("stuck", 1.0, math.inf, {"value": 0.05}),))  # fmt: skip
    step = FaultSpec("step", 0.5, math.inf, {"value": 0.3})
    weak = replace(sc, seed=4, voltage_limit=0.12, faults=(*sc.faults, step))
    ref, got = both([sc, stuck, weak])
    assert_same(ref, got)
    assert got.events == ref.events
    kinds = [[level for _, level, _ in ev] for ev in got.events]
    assert kinds[0] == [] and "ERROR" in kinds[1] and kinds[2][0] == "WARN"
    t_stuck = next(t for t, level, _ in got.events[1] if level == "ERROR")
    assert 1.0 < t_stuck < 1.0 + DETECTION_DELAY
    assert "actuator stuck at 0.05" in got.events[1][-1][2]


def test_derivative_variants_match_numpy_loop():
    """The ``ideal`` (true state, fault and disturbance; under a loss of effectiveness)
    and ``filtered`` derivatives beside the default ``model`` one, in one batch."""
    sc = next(s for s in paper() if s.name == "c_fault_ftc_design")
    ctl = sc.controller
    loss = FaultSpec("loss", 1.0, math.inf, {"rho": 0.2})
    ideal = replace(sc, seed=2, controller=replace(ctl, derivative="ideal"),
                    faults=(*sc.faults, loss))  # fmt: skip
    filt = replace(sc, seed=3, controller=replace(ctl, derivative="filtered", derivative_tau=0.02))
    ref, got = both([sc, ideal, filt])
    assert_same(ref, got)


@pytest.mark.parametrize(("period", "my", "mu"), [(0.004, 1.0, 0.5), (0.002, 0.0, 2.0)])
def test_period_and_delays_match_numpy_loop(period, my, mu):
    """A control period of N dt with the law's outputs held, a measurement and an input
    delay, beside the limit-aware law with a stuck actuator and the filtered derivative
    (tests/test_timing.py checks both paths against an independent sampled loop)."""
    sc = next(s for s in paper(2.5) if s.name == "c_fault_ftc_design")
    ctl = replace(sc.controller, period=period, measurement_delay=my, input_delay=mu)
    sc = replace(sc, controller=ctl)
    stuck = replace(sc, seed=2, voltage_limit=0.5,
                    faults=(FaultSpec("stuck", 1.0, math.inf, {"value": 0.05}),))  # fmt: skip
    filt = replace(sc, seed=3, controller=replace(ctl, derivative="filtered", derivative_tau=0.02))
    ref, got = both([sc, stuck, filt])
    assert_same(ref, got)
    assert got.events == ref.events


def test_diverging_run_matches_numpy_loop():
    """A 10 kV step fault from 0.3 s drives omega_m past its bound: the run stops at the
    numpy loop's step, with the same NaN tail, metrics and cause text."""
    sc = next(s for s in paper(1.0) if s.name == "c_fault_ftc_design")
    sc = replace(sc, window_start=0.1)
    big = replace(sc, seed=3, faults=(FaultSpec("step", 0.3, math.inf, {"value": 1e4}),))
    ref, got = both([sc, big])
    assert math.isnan(ref.diverged_at[0]) and 0.3 < ref.diverged_at[1] < 1.0
    assert "beyond" in ref.diverged_cause[1]
    assert_same(ref, got)


CASES = [("batch", "window"), ("batch", "batch"), ("rollout", "batch")]


@pytest.mark.parametrize(("method", "stepper"), CASES)
def test_mujoco_warning_stops_with_the_plants_text(method, stepper):
    """A 1e150 V step overflows MuJoCo's acceleration: MuJoCo warns and resets, and both
    paths stop the run with the plant's own warning text at the same step; on the
    ``rollout`` method of :class:`ftc.model.plant.BatchPlant` the kernel's live rows give
    what the numpy loop gives; the kernel's own C plants (``stepper="window"``) give the
    text of ``mujoco.batch``."""
    sc = next(s for s in paper(0.5) if s.name == "b_fault_no_ftc")
    sc = replace(sc, window_start=0.1)
    big = replace(sc, seed=3, faults=(FaultSpec("step", 0.2, math.inf, {"value": 1e150}),))
    scen = [sc, big]
    gains = resolve_gains(scen)
    inputs = [prepare(scen, gains)[0] for _ in range(2)]
    for inp in inputs:
        inp.plant = BatchPlant(inp.plant.models, method=method)
    ref = run_numpy(inputs[0], record=True)
    got = run_kernel(inputs[1], record=True, stepper=stepper)
    if method == "batch":  # rollout's own handling of the overflow is its own
        assert ref.diverged_cause[1].startswith("MuJoCo"), ref.diverged_cause[1]
    assert_same(ref, got)


def test_dispatch_rule(monkeypatch):
    """The default suite's batch runs on the kernel, a sensor fault on numpy;
    FTC_ENGINE forces a path, and forcing the kernel on what it lacks is an FTCError."""
    sc = paper(0.01)
    gains = resolve_gains(sc)
    monkeypatch.delenv(ENGINE_ENV, raising=False)
    assert engine_path(prepare(sc, gains)[0]) == "kernel"
    bias = (SensorFaultSpec("bias", "theta_l", 0.0, math.inf, {"value": 0.01}),)
    inp = prepare([replace(s, sensor_faults=bias) for s in sc], gains)[0]
    assert engine_path(inp) == "numpy"
    monkeypatch.setenv(ENGINE_ENV, "numpy")
    assert engine_path(prepare(sc, gains)[0]) == "numpy"
    monkeypatch.setenv(ENGINE_ENV, "kernel")
    with pytest.raises(FTCError, match="no sensor faults"):
        run_batch(inp)
    with pytest.raises(FTCError, match="no sensor faults"):
        run_kernel(inp)
    monkeypatch.setenv(ENGINE_ENV, "fast")
    with pytest.raises(FTCError, match="expected 'numpy' or 'kernel'"):
        engine_path(inp)


def test_without_numba_the_numpy_loop_runs_with_one_warning(monkeypatch):
    """numba not importable (a declared dependency, but a broken install happens): the
    numpy loop runs, one RuntimeWarning per process; forcing the kernel is an FTCError."""
    from ftc.sim import engine, kernel

    monkeypatch.setattr(kernel, "available", lambda: False)
    monkeypatch.setattr(engine, "_warned_no_numba", [])
    monkeypatch.delenv(ENGINE_ENV, raising=False)
    sc = paper(0.01)
    inp = prepare(sc, resolve_gains(sc))[0]
    with pytest.warns(RuntimeWarning, match="numba cannot be imported"):
        assert engine_path(inp) == "numpy"
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert engine_path(inp) == "numpy"  # no second warning
    monkeypatch.setenv(ENGINE_ENV, "kernel")
    with pytest.raises(FTCError, match="numba cannot be imported"):
        engine_path(inp)


def test_designs_give_each_run_its_own_matrices_bit_for_bit():
    """The kernel's table of distinct designs (``_designs``): a batch of six runs over
    three designs, two of which differ only in the sign of a zero, gives three rows, and
    every run's row is its own input bit for bit."""
    from ftc.sim.kernel import _designs

    rng = np.random.default_rng(7)
    a, h = rng.normal(size=(3, 2, 5)), rng.normal(size=(3, 4))
    a[0, 1, 2], h[0, 1] = 0.0, 0.0
    a[2], h[2] = a[0], h[0]
    a[2, 1, 2] = -0.0  # equal as numbers, not as bits
    runs = [0, 1, 0, 2, 1, 0]
    gidx, (a1, h1) = _designs(a[runs], h[runs])
    assert a1.shape == (3, 2, 5) and h1.shape == (3, 4)
    assert gidx.dtype == np.int64 and a1.flags.c_contiguous
    np.testing.assert_array_equal(a1[gidx].view(np.uint64), a[runs].view(np.uint64))
    np.testing.assert_array_equal(h1[gidx].view(np.uint64), h[runs].view(np.uint64))
    assert len(set(gidx.tolist())) == 3


def _bits(out):
    """A batch output as comparable bits (NaN-aware): trajectories, metrics, stops,
    causes, events, internal maxima."""
    traj = {k: v.tobytes() for k, v in out.trajectory.items()}
    mets = [{k: np.float64(v).tobytes() for k, v in m.items()} for m in out.metrics]
    return (traj, mets, out.diverged_at.tobytes(), out.diverged_cause, out.events,
            out.internal_max.tobytes())  # fmt: skip


@pytest.mark.parametrize("period", [None, 0.003])
def test_both_steppers_give_the_same_bits(period):
    """The kernel stepping its own C models run after run (``stepper="window"``,
    :mod:`ftc.model.native`) and the kernel around ``mujoco.batch`` step after step
    (``"batch"``) give the same bits: five plants of different parameters, the paper's
    fault, a stuck actuator under the limit-aware law, a weak limit with a step fault and a
    run diverging on its bound, every 1 ms and with a control period, a measurement and
    an input delay; recorded every second step."""
    from ftc.model.native import available as native_available

    if not native_available():
        pytest.skip("libmujoco cannot be called: the window stepper falls back to batch")
    sc = next(s for s in paper(2.0) if s.name == "c_fault_ftc_design")
    if period is not None:
        sc = replace(sc, controller=replace(sc.controller, period=period,
                                            measurement_delay=1.0, input_delay=1.0))  # fmt: skip
    stuck = replace(sc, seed=2, voltage_limit=0.5, params=replace(sc.params, k=sc.params.k * 1.2),
                    faults=(FaultSpec("stuck", 1.0, math.inf, {"value": 0.05}),))  # fmt: skip
    step = FaultSpec("step", 0.5, math.inf, {"value": 0.3})
    weak = replace(sc, seed=4, voltage_limit=0.12, params=replace(sc.params, Jl=sc.params.Jl * 0.8),
                   faults=(*sc.faults, step))  # fmt: skip
    big = replace(sc, seed=3, params=replace(sc.params, m=sc.params.m * 1.1),
                  faults=(FaultSpec("step", 0.3, math.inf, {"value": 1e4}),))  # fmt: skip
    other = replace(sc, seed=5, params=replace(sc.params, Bv=sc.params.Bv * 0.9))
    scen = [sc, stuck, weak, big, other]
    gains = resolve_gains(scen)
    out = {st: run_kernel(prepare(scen, gains)[0], record=True, record_every=2, stepper=st)
           for st in ("window", "batch")}  # fmt: skip
    assert 0.3 < out["batch"].diverged_at[3] < 2.0
    assert out["batch"].events[2] and out["batch"].events[2][0][1] == "WARN"  # the weak limit
    assert _bits(out["window"]) == _bits(out["batch"])


def test_stepper_env_misspelt_is_one_line_error(monkeypatch):
    """FTC_STEPPER set to something else than the two steppers: a one-line FTCError naming
    the variable and the choices, before the loop starts."""
    monkeypatch.setenv("FTC_STEPPER", "fast")
    sc = paper(0.01)
    inp = prepare(sc, resolve_gains(sc))[0]
    with pytest.raises(FTCError, match=r"FTC_STEPPER='fast': expected one of window, batch"):
        run_kernel(inp)
