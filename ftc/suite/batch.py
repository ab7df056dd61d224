"""From scenarios and their gains to engine inputs and back: build plants and signals, run.

Scenarios that share dt, duration, outputs, decimation and controller timing run together
as one batch of :func:`ftc.sim.engine.run_batch`. The gains are handed in, one per scenario, already
resolved (:class:`ftc.suite.gains.GainsResolver`): nothing here designs or reads gains.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ftc import InternalError
from ftc.config.scenario import Scenario
from ftc.control.gains import Gains, period_note
from ftc.control.laws import LoopMatrices
from ftc.model.plant import BatchPlant, PlantSettings, load_model
from ftc.model.ts import TSModel, build_ts_model, printed_ts_model
from ftc.progress import RunProgress
from ftc.sim.actuator import fault_arrays
from ftc.sim.detection import DetectionSpec, Detector, default_scales
from ftc.sim.engine import BatchInputs, SignalChunk, SignalSource, Timing, run_batch
from ftc.sim.metrics import output_names
from ftc.sim.sensing import Sensing
from ftc.sim.sensor import SensorBank
from ftc.sim.signals import DisturbanceStream, NoiseStream, streams
from ftc.sim.trajectory import MEASURED


@dataclass
class RunResult:
    """One scenario's outcome: metrics, divergence time, trajectory columns (T,) or None."""

    scenario: Scenario
    gains: Gains
    design_model: TSModel
    metrics: dict[str, float]
    diverged_at: float
    trajectory: dict[str, np.ndarray] | None
    #: Why the run was stopped ("" when it completed; :func:`ftc.sim.stopping.divergence_cause`).
    diverged_cause: str = ""
    #: What the limit-aware law recorded, (t, level, text) (:class:`ftc.sim.engine.BatchOutput`).
    events: list[tuple[float, str, str]] = field(default_factory=list)

    def recorded_trajectory(self) -> dict[str, np.ndarray]:
        """The trajectory columns, which only runs made with ``record=True`` have.

        Raises
        ------
        RuntimeError
            When the run was made without ``record=True``.
        """
        if self.trajectory is None:
            raise RuntimeError(f"{self.scenario.name}: run without record=True, no trajectory")
        return self.trajectory


def design_model(s: Scenario, g: Gains) -> TSModel:
    """The T-S model the controller and observer run on: the one the gains were made for."""
    if g.settings.get("model") == "printed":
        return printed_ts_model(s.outputs)
    return build_ts_model(s.design_params, s.outputs)


def fault_map(scenarios: list[Scenario], models: list[TSModel]) -> tuple[np.ndarray, np.ndarray]:
    """``(D, b)`` of the equivalent actuator-channel fault of each scenario: its plant's
    T-S matrices (vertex 1) against its design model's, ``D = B_d^+ (A_p - A_d)``,
    ``b = B_d^+ B_p`` (:class:`ftc.sim.metrics.MetricAccumulator`); one input channel."""
    D, b = [], []
    for s, design in zip(scenarios, models, strict=True):
        plant = build_ts_model(s.params, s.outputs)
        Bd = design.B[0][:, 0]  # one input: B^+ = B^T / (B^T B), exactly 1 on B itself
        D.append(Bd @ (plant.A[0] - design.A[0]) / (Bd @ Bd))
        b.append(float(Bd @ plant.B[0][:, 0]) / float(Bd @ Bd))
    return np.array(D), np.array(b)


class ScenarioSignals(SignalSource):
    """The scenarios' u(t), d(t), measurement noise and actuator model, window by window.

    Each window equals the same steps of the whole-run signals bit for bit (the random
    signals are drawn in order from each scenario's generators, :func:`ftc.sim.signals.streams`),
    so memory stays at B x window whatever the run's length.
    """

    def __init__(self, scenarios: list[Scenario], T: int, dt: float, q: int, m: int) -> None:
        self.steps, self.dt, self.m, self.q = T, dt, m, q
        self.scenarios = scenarios
        self.inputs = [s.input for s in scenarios]
        self.faults = [list(s.faults) for s in scenarios]
        self.limits = np.array([s.voltage_limit for s in scenarios])
        self._start()
        self.any_noise = not all(n.zero for n in self.noise)

    def _start(self) -> None:
        """Fresh generators: the signals from step 0 (a run may be repeated)."""
        self.dist, self.noise = [], []
        for s in self.scenarios:
            d_rng, n_rng = streams(s.seed)
            self.dist.append(DisturbanceStream(s.disturbance, self.dt, self.steps, d_rng, self.q))
            self.noise.append(NoiseStream(np.asarray(s.noise_std), n_rng))

    def chunk(self, k0: int, k1: int) -> SignalChunk:
        if k0 == 0 and self.dist and self.dist[0].position != 0:
            self._start()
        t = np.arange(k0, k1) * self.dt
        u = np.stack([i.evaluate(t) for i in self.inputs])
        d = np.stack([ds.window(k0, k1) for ds in self.dist])
        noise = None
        if self.any_noise:
            wins = [ns.window(k0, k1) for ns in self.noise]
            noise = np.stack([np.zeros((k1 - k0, self.m)) if w is None else w for w in wins])
        return SignalChunk(u, d, noise, fault_arrays(self.faults, t, self.limits))


def period_warning(s: Scenario, g: Gains) -> str | None:
    """A warning when gains designed for a control period (the gains file's optional
    ``period``, :func:`ftc.control.gains.period_note`) run at another one
    (``[controller] period``, default dt); None otherwise. Gains without a period are a
    continuous design, implemented at any period."""
    runs = s.controller.period if s.controller.period is not None else s.dt
    note = period_note(g, runs)
    return None if note is None else f"warning: {s.source}: controller.gains: {note}"


def prepare(
    scenarios: list[Scenario], gains: list[Gains]
) -> tuple[BatchInputs, list[Gains], list[TSModel]]:
    """Build the batch inputs of scenarios sharing dt, duration and outputs.

    ``gains`` holds one resolved gains set per scenario; campaigns resolve every gains set
    once, in the client, and ship them with the batch, so that a worker process (or a Dask
    worker on another machine) never designs or reads gains files itself.
    """
    s0 = scenarios[0]
    for s in scenarios:
        if (s.dt, s.steps, s.outputs) != (s0.dt, s0.steps, s0.outputs):
            raise InternalError("a batch must share dt, duration and outputs")
        if s.timing != s0.timing:
            raise InternalError("a batch must share the control period and delays")
    if len(gains) != len(scenarios):
        raise InternalError(f"{len(gains)} gains for {len(scenarios)} scenarios")
    models = [design_model(s, g) for s, g in zip(scenarios, gains, strict=True)]
    mats = LoopMatrices.stack(models, gains, [s.controller.observer for s in scenarios])
    T = s0.steps
    q = models[0].R.shape[-1]
    plant_models = [load_model(s.params, PlantSettings(s.integrator, s.dt)) for s in scenarios]
    inp = BatchInputs(
        plant=BatchPlant(plant_models),
        mats=mats,
        R=models[0].R[0],
        Jm=np.array([s.params.Jm for s in scenarios]),
        Jl=np.array([s.params.Jl for s in scenarios]),
        u=None,
        d=None,
        noise=None,
        actuator=None,
        signals=ScenarioSignals(scenarios, T, s0.dt, q, mats.C.shape[0]),
        controller_on=np.array([s.controller.enabled for s in scenarios]),
        derivative=np.array([s.controller.derivative for s in scenarios]),
        tau=np.array([s.controller.derivative_tau for s in scenarios]),
        dt=s0.dt,
        window_start=np.array([s.window_start for s in scenarios]),
        fault_map=fault_map(scenarios, models),
        anti_windup=np.array([s.anti_windup == "back_calculation" for s in scenarios]),
        sensing=sensing(scenarios, mats.C, s0.dt),
        timing=s0.timing,
    )
    return inp, gains, models


def sensing(scenarios: list[Scenario], C: np.ndarray, dt: float) -> Sensing | None:
    """The batch's sensor faults, triggered faults and detector
    (:class:`ftc.sim.sensing.Sensing`); None when no scenario has any of them."""
    if not any(s.sensing for s in scenarios):
        return None
    channels = output_names(C)
    sensors = None
    if any(s.sensor_faults for s in scenarios):
        sensors = SensorBank([list(s.sensor_faults) for s in scenarios], channels,
                             [s.seed for s in scenarios])  # fmt: skip
    specs = [s.detection or DetectionSpec() for s in scenarios]
    scale = []
    for s, d in zip(scenarios, specs, strict=True):
        d_std = 0.0 if s.disturbance.type == "none" else s.disturbance.std
        s_y, s_f = default_scales(channels, d_std, s.noise_std)
        if d.calibrate is not None:  # NaN: the RMS over the run's calibration window
            s_y, s_f = np.full(len(channels), np.nan), np.nan
        scale.append([d.fhat_scale or s_f, *(d.scale or s_y)])
    def per_run(key: str) -> np.ndarray:
        return np.array([getattr(d, key) for d in specs])

    detector = Detector(
        np.array([s.scored for s in scenarios]), np.array(scale), per_run("threshold"),
        per_run("persist"), per_run("start"), per_run("isolate_after"), dt,
        (scenarios[0].steps - 1) * dt,
        np.array([d.calibrate or (np.nan, np.nan) for d in specs]),
    )  # fmt: skip
    return Sensing([list(s.faults) for s in scenarios], sensors, detector)


def batch_key(s: Scenario) -> tuple[float, int, str, int, Timing]:
    """What the scenarios of one batch share (:func:`run_scenarios`): ``dt``, the number
    of steps, the outputs, ``record_every`` and the controller's timing."""
    return (s.dt, s.steps, s.outputs, s.record_every, s.timing)


def run_scenarios(
    scenarios: list[Scenario],
    gains: list[Gains],
    record: bool = True,
    progress: RunProgress | None = None,
) -> list[RunResult]:
    """Run scenarios with their gains (one each), batching those that can share a batch.

    Results are in input order; ``progress`` counts the runs and their simulated seconds.
    """
    if len(gains) != len(scenarios):
        raise InternalError(f"{len(gains)} gains for {len(scenarios)} scenarios")
    groups: dict[tuple, list[int]] = {}
    for i, s in enumerate(scenarios):
        groups.setdefault(batch_key(s), []).append(i)
    results: list[RunResult | None] = [None] * len(scenarios)
    for idx in groups.values():
        batch = [scenarios[i] for i in idx]
        s0 = batch[0]
        inp, batch_gains, models = prepare(batch, [gains[i] for i in idx])
        track = None if progress is None else progress.batch(len(batch), dt=s0.dt, steps=s0.steps)
        out = run_batch(inp, record=record, record_every=batch[0].record_every, progress=track)
        if track is not None:
            track.end(out.diverged_at)
        for b, i in enumerate(idx):
            traj = None
            if out.trajectory is not None:
                traj = {k: v[b] for k, v in out.trajectory.items()}
                if not (scenarios[i].sensor_faults or any(scenarios[i].noise_std)):
                    for k in MEASURED:  # the measurement is the true state itself
                        del traj[k]
            results[i] = RunResult(
                scenario=scenarios[i],
                gains=batch_gains[b],
                design_model=models[b],
                metrics=out.metrics[b],
                diverged_at=float(out.diverged_at[b]),
                trajectory=traj,
                diverged_cause=out.diverged_cause[b] if out.diverged_cause else "",
                events=(out.events[b] if out.events else [])
                + (inp.sensing.events[b] if inp.sensing is not None else []),
            )
    return [r for r in results if r is not None]


def fault_events(s: Scenario) -> list[tuple[float, str, str]]:
    """Onset and end of every window of every untriggered fault (the paper fault: two) and
    sensor fault as (t, level, text) events (a triggered fault's are the run's events,
    :class:`ftc.sim.sensing.Sensing`)."""
    ev = []
    for f in s.faults:
        if f.trigger is not None:  # its onsets and ends are events of the run
            continue
        for a, b in f.windows:
            ev.append((a, "WARN", f"fault onset: {f.type}"))
            if math.isfinite(b) and b < s.duration:
                ev.append((b, "INFO", f"fault end: {f.type}"))
    for sf in s.sensor_faults:
        if sf.trigger is None:
            ev.append((sf.start, "WARN", f"sensor fault onset: {sf.type} on {sf.channel}"))
            if math.isfinite(sf.end) and sf.end < s.duration:
                ev.append((sf.end, "INFO", f"sensor fault end: {sf.type} on {sf.channel}"))
    return sorted(ev)
