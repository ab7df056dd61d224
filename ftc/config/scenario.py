"""Scenario files (TOML in ``validation/``): everything one closed-loop run needs.

The schema is documented in ``docs/scenarios.md``. Unknown keys, wrong types and
inconsistent values are rejected with a one-line :class:`ftc.FTCError` naming the file and
the key, before any simulation starts; so are a name that could not be a file name
(:func:`ftc.files.names.check_name`), a run too large to run (:func:`ftc.sim.runsize.steps_of`), a
criterion on a metric that does not exist or relative to its own scenario, and a fault or
input that can never act inside the run (:func:`check_fault`, :func:`check_input`). A fault
or input key whose value makes it do nothing is a warning instead (``notes``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ftc import FTCError
from ftc.config.checks import choice, number, table, text
from ftc.config.criteria import Criterion, parse_criterion
from ftc.config.sensing import check_detection_metric, parse_detection, parse_sensor_fault, tables
from ftc.control.gains import check_gains_file
from ftc.control.laws import DISCRETISATIONS
from ftc.control.timing import Timing, whole_steps
from ftc.files.names import check_name, check_path, printable
from ftc.files.reading import path_kind, read_toml
from ftc.model.params import Params, params_from_mapping
from ftc.model.ts import output_matrix
from ftc.sim.actuator import KIND_KEYS, KINDS, PAPER_WINDOWS, FaultSpec
from ftc.sim.condition import TRIGGER_KEYS, parse_trigger
from ftc.sim.detection import DetectionSpec
from ftc.sim.metrics import metric_names as engine_metric_names
from ftc.sim.metrics import output_names
from ftc.sim.runsize import steps_of
from ftc.sim.sensor import SensorFaultSpec
from ftc.sim.signals import DISTURBANCE_KINDS, INPUT_KINDS, DisturbanceSpec, InputSpec
from ftc.sim.trajectory import STATE

OBSERVERS = ("corrected", "printed")
#: ``controller.gains`` names that are not files: the continuous LMI design, the design for
#: the scenario's control period (docs/sampled.md) and the paper's printed gains.
NAMED_GAINS = ("design", "design_period", "paper")
DERIVATIVES = ("model", "ideal", "filtered")
#: ``[controller] anti_windup``: the limit-aware law (docs/closed_loop.md, "Actuator
#: limits") or the paper's unlimited law; the default is the first with a voltage limit.
ANTI_WINDUP = ("back_calculation", "none")


@dataclass(frozen=True)
class ControllerSpec:
    """Which gains and variants run: ``gains`` is ``"design"``, ``"design_period"`` (the
    design for the scenario's control period), ``"paper"`` or a file."""

    enabled: bool = True
    gains: str = "design"
    observer: str = "corrected"
    derivative: str = "model"
    derivative_tau: float = 0.01
    #: ``"back_calculation"`` or ``"none"``; None: the default, resolved by
    #: :attr:`Scenario.anti_windup` (``"back_calculation"`` with a voltage limit).
    anti_windup: str | None = None
    #: Control period [s], an integer multiple of dt; None: dt (the controller at every
    #: physics step). Delays in control periods (``docs/timing.md``).
    period: float | None = None
    input_delay: float = 0.0
    measurement_delay: float = 0.0
    #: How the software states advance over a period: ``"rk4"`` or ``"exact"``.
    discretisation: str = "rk4"


@dataclass(frozen=True)
class Scenario:
    """One validation run (all times in seconds)."""

    name: str
    description: str = ""
    duration: float = 60.0
    dt: float = 1e-3
    seed: int = 0
    integrator: str = "RK4"
    outputs: str = "full"
    params: Params = field(default_factory=Params)
    design_params: Params = field(default_factory=Params)
    controller: ControllerSpec = field(default_factory=ControllerSpec)
    input: InputSpec = field(default_factory=InputSpec)
    faults: tuple[FaultSpec, ...] = ()
    disturbance: DisturbanceSpec = field(default_factory=DisturbanceSpec)
    noise_std: tuple[float, ...] = ()
    voltage_limit: float = math.inf
    window_start: float = 10.0
    record_every: int = 1
    criteria: tuple[Criterion, ...] = ()
    source: str = ""
    #: ``[[sensor_fault]]`` tables (:mod:`ftc.sim.sensor`).
    sensor_faults: tuple[SensorFaultSpec, ...] = ()
    #: ``[detection]`` (:mod:`ftc.sim.detection`); None: not given.
    detection: DetectionSpec | None = None

    @property
    def scored(self) -> bool:
        """Whether the detection metrics are computed (``[detection]`` or a sensor fault)."""
        return self.detection is not None or bool(self.sensor_faults)

    @property
    def sensing(self) -> bool:
        """Whether the run needs the engine's sensing hooks (:class:`ftc.sim.sensing.Sensing`):
        a sensor fault, a triggered fault or the detection metrics."""
        return self.scored or any(f.trigger is not None for f in self.faults)

    @property
    def steps(self) -> int:
        return int(round(self.duration / self.dt))

    @property
    def timing(self) -> Timing:
        """The engine's timing: the control period and the delays in physics steps
        (checked to be whole numbers when the file was read) and the discretisation."""
        c = self.controller
        return Timing.from_seconds(
            c.period, self.dt, c.measurement_delay, c.input_delay, c.discretisation
        )

    @property
    def timing_steps(self) -> tuple[int, int, int]:
        """``(N, d_y, d_u)``: the control period and the measurement and input delays in
        physics steps (:attr:`timing`)."""
        t = self.timing
        return t.period_steps, t.measurement_steps, t.input_steps

    @property
    def anti_windup(self) -> str:
        """The law that runs: ``controller.anti_windup``, or by default
        ``"back_calculation"`` when a voltage limit is set and ``"none"`` without one."""
        if self.controller.anti_windup is not None:
            return self.controller.anti_windup
        return ANTI_WINDUP[0] if math.isfinite(self.voltage_limit) else ANTI_WINDUP[1]


TOP_KEYS = {
    "name", "description", "duration", "dt", "seed", "integrator", "outputs", "plant",
    "plant_scale", "design_params", "controller", "input", "fault", "disturbance", "noise",
    "actuator", "metrics", "criteria", "record_every", "sensor_fault", "detection",
}  # fmt: skip


def _params(where: str, raw: Any, scale: Any) -> Params:
    names = set(Params.__dataclass_fields__)
    values = table(where, raw, names)
    try:
        p = params_from_mapping(values)
        if scale is not None:
            p = p.scaled(table(f"{where}_scale", scale, names))
        return p
    except FTCError as exc:
        raise FTCError(f"{where}: {exc}") from None


def parse_scenario(
    data: dict[str, Any],
    source: str = "scenario",
    where: str | None = None,
    notes: list[str] | None = None,
) -> Scenario:
    """Validate a parsed scenario mapping and build a :class:`Scenario`.

    Parameters
    ----------
    data
        The parsed TOML.
    source
        The file it came from: relative gains paths and the default name derive from it.
    where
        Prefix of the error messages and warnings (default ``source``; ``""``: none).
    notes
        Warnings are appended here (``"warning: <where>: ..."``): fault and input keys
        given values that make them do nothing.

    Raises
    ------
    FTCError
        One line, ``<where>: <key>...``, for anything that would fail or mislead later.
    """
    label = printable(source) if where is None else where
    found: list[str] = []
    try:
        scenario = _parse_scenario(data, source, found)
    except FTCError as exc:
        raise FTCError(f"{label}: {exc}" if label else str(exc)) from None
    if notes is not None:
        notes.extend(f"warning: {label}: {n}" if label else f"warning: {n}" for n in found)
    return scenario


def _parse_scenario(data: dict[str, Any], source: str, notes: list[str]) -> Scenario:
    table("", data, TOP_KEYS)
    if "name" in data:
        name = check_name("name", data["name"])
    else:
        name = check_name("name (default: the file name)", Path(source).stem)
    kw: dict[str, Any] = {"name": name, "source": source}
    if "description" in data:
        kw["description"] = text("description", data["description"])
    kw["duration"] = number("duration", data.get("duration", 60.0), positive=True)
    kw["dt"] = number("dt", data.get("dt", 1e-3), positive=True)
    if kw["dt"] > kw["duration"]:
        raise FTCError(f"dt={kw['dt']} is longer than duration={kw['duration']}")
    kw["seed"] = int(number("seed", data.get("seed", 0), integer=True, nonnegative=True))
    kw["record_every"] = int(number("record_every", data.get("record_every", 1), integer=True))
    if kw["record_every"] < 1:
        raise FTCError(f"record_every={kw['record_every']} must be >= 1")
    steps = steps_of(kw["duration"], kw["dt"], kw["record_every"])
    if kw["record_every"] > steps:
        raise FTCError(
            f"record_every={kw['record_every']} is more than the run's {steps} steps "
            "(the tables would hold one row)"
        )
    kw["integrator"] = choice(
        "integrator", data.get("integrator", "RK4"), ("RK4", "Euler", "implicit", "implicitfast")
    )
    kw["outputs"] = choice("outputs", data.get("outputs", "full"), ("full", "partial"))
    kw["params"] = _params("plant", data.get("plant", {}), data.get("plant_scale"))
    kw["design_params"] = _params("design_params", data.get("design_params", {}), None)

    c = table("controller", data.get("controller", {}), set(ControllerSpec.__dataclass_fields__))
    if "enabled" in c and not isinstance(c["enabled"], bool):
        raise FTCError(f"controller.enabled={c['enabled']!r} must be true or false")
    if "gains" in c and not isinstance(c["gains"], str):
        raise FTCError(
            f"controller.gains={c['gains']!r} must be 'design', 'design_period', 'paper' or a path"
        )
    ctrl = ControllerSpec(
        enabled=c.get("enabled", True),
        gains=check_path("controller.gains", c.get("gains", "design")),
        observer=choice("controller.observer", c.get("observer", "corrected"), OBSERVERS),
        derivative=choice("controller.derivative", c.get("derivative", "model"), DERIVATIVES),
        derivative_tau=number(
            "controller.derivative_tau", c.get("derivative_tau", 0.01), positive=True
        ),
        anti_windup=(
            choice("controller.anti_windup", c["anti_windup"], ANTI_WINDUP)
            if "anti_windup" in c
            else None
        ),
    )
    ctrl = _timing(ctrl, c, kw["dt"], kw["duration"])
    if ctrl.gains not in NAMED_GAINS:
        p = Path(ctrl.gains)
        if not p.is_absolute() and source not in ("scenario", ""):
            p = Path(source).parent / p
        if path_kind(p) != "file":
            raise FTCError(
                f"controller.gains={ctrl.gains!r}: not 'design', 'design_period' or "
                "'paper', and no gains file of that name"
            )
        check_gains_file("controller.gains", p)
        ctrl = replace(ctrl, gains=str(p))
    kw["controller"] = ctrl

    inp = table("input", data.get("input", {}), set(InputSpec.__dataclass_fields__))
    choice("input.type", inp.get("type", "sinusoid"), INPUT_KINDS)
    for key, v in inp.items():
        if key != "type":
            number(f"input.{key}", v)
    check_input(inp, kw["duration"], kw["dt"], notes)
    kw["input"] = InputSpec(**inp)

    faults = data.get("fault", [])
    if isinstance(faults, dict):
        faults = [faults]
    if not isinstance(faults, list) or not all(isinstance(f, dict) for f in faults):
        raise FTCError("fault must be a table or an array of tables ([[fault]])")
    specs = tuple(parse_fault(f, f"fault[{i}]") for i, f in enumerate(faults))
    for i, s in enumerate(specs):
        check_fault(s, kw["duration"], kw["dt"], f"fault[{i}]", notes)
    kw["faults"] = specs
    channels = output_names(output_matrix(kw["outputs"]))
    sensor = [parse_sensor_fault(f, f"sensor_fault[{i}]", channels)
              for i, f in enumerate(tables(data, "sensor_fault"))]  # fmt: skip
    for i, sf in enumerate(sensor):
        check_fault(sf, kw["duration"], kw["dt"], f"sensor_fault[{i}]", notes)
    kw["sensor_faults"] = tuple(sensor)
    windows = [(f"fault[{i}]", a, b) for i, f in enumerate(specs) for a, b in f.windows]
    windows += [(f"sensor_fault[{i}]", f.start, f.end) for i, f in enumerate(sensor)]
    n_period = Timing.from_seconds(ctrl.period, kw["dt"]).period_steps
    own_loop = n_period > 1 or bool(ctrl.measurement_delay or ctrl.input_delay)
    kw["detection"] = parse_detection(data.get("detection"), len(channels), kw["duration"],
                                      kw["dt"], windows, own_loop, bool(sensor))  # fmt: skip

    dist = table("disturbance", data.get("disturbance", {}), {"type", "std", "period"})
    choice("disturbance.type", dist.get("type", "gaussian"), DISTURBANCE_KINDS)
    if "std" in dist:
        number("disturbance.std", dist["std"], nonnegative=True)
    if "period" in dist:
        period = number("disturbance.period", dist["period"], positive=True)
        if period > kw["duration"]:
            raise FTCError(
                f"disturbance.period={period!r} is longer than the run (duration={kw['duration']})"
            )
    kw["disturbance"] = DisturbanceSpec(**dist)

    noise = table("noise", data.get("noise", {}), {"std"})
    nout = 4 if kw["outputs"] == "full" else 3
    std = noise.get("std", 0.0)
    std = [std] * nout if not isinstance(std, list) else std
    if len(std) != nout:
        raise FTCError(f"noise.std has {len(std)} entries; outputs={kw['outputs']} has {nout}")
    for i, v in enumerate(std):
        number(f"noise.std[{i}]", v, nonnegative=True)
    kw["noise_std"] = tuple(float(v) for v in std)

    act = table("actuator", data.get("actuator", {}), {"voltage_limit"})
    if "voltage_limit" in act:
        kw["voltage_limit"] = float(
            number("actuator.voltage_limit", act["voltage_limit"], positive=True)
        )
    if ctrl.anti_windup == ANTI_WINDUP[0] and "voltage_limit" not in act:
        raise FTCError(
            "controller.anti_windup='back_calculation' needs the limit it works against: "
            "give [actuator] voltage_limit"
        )

    met = table("metrics", data.get("metrics", {}), {"window_start"})
    ws = float(number("metrics.window_start", met.get("window_start", 10.0)))
    if not 0 <= ws < kw["duration"] or not _on_grid(ws, math.inf, kw["dt"], steps):
        raise FTCError(
            f"metrics.window_start={ws} lies outside the run (its last step is at "
            f"t = {(steps - 1) * kw['dt']:g} s)"
        )
    kw["window_start"] = ws

    crit = data.get("criteria", [])
    if not isinstance(crit, list):
        raise FTCError("criteria must be an array of tables ([[criteria]])")
    kw["criteria"] = tuple(parse_criterion(i, c) for i, c in enumerate(crit))
    why = "record_every > 1 skips the model-mismatch statistics"
    for i, cr in enumerate(kw["criteria"]):
        check_metric(
            f"criteria[{i}].metric", cr.metric, kw["outputs"], kw["record_every"] == 1, why
        )
        scored = kw["detection"] is not None or bool(kw["sensor_faults"])
        check_detection_metric(f"criteria[{i}].metric", cr.metric, scored)
        if cr.relative_to == name:
            raise FTCError(
                f"criteria[{i}].relative_to={name!r} names this scenario itself (a criterion "
                "relative to itself always compares a metric with itself)"
            )
    return Scenario(**kw)


def _timing(ctrl: ControllerSpec, c: dict[str, Any], dt: float, duration: float) -> ControllerSpec:
    """``[controller] period``, ``input_delay``, ``measurement_delay`` and
    ``discretisation``, checked: the period a whole number of physics steps inside the
    run, each delay >= 0 and a whole number of physics steps (``docs/timing.md``)."""
    period = None
    n = 1
    if "period" in c:
        period = float(number("controller.period", c["period"], positive=True))
        whole = whole_steps(period / dt)
        if whole is None or whole < 1:
            raise FTCError(f"controller.period={period!r} is not an integer multiple of dt={dt!r}")
        n = whole
        if period > duration:
            raise FTCError(
                f"controller.period={period!r} is longer than the run (duration={duration!r})"
            )
    delays = {}
    for key in ("input_delay", "measurement_delay"):
        d = float(number(f"controller.{key}", c.get(key, 0.0), nonnegative=True))
        steps = whole_steps(d * n)
        if steps is None:
            raise FTCError(
                f"controller.{key}={d!r} control periods is {d * n:.6g} physics steps of "
                f"dt={dt!r}: only a whole number of steps is exact"
            )
        if steps * dt >= duration:
            raise FTCError(f"controller.{key}={d!r} control periods is not shorter than the run")
        delays[key] = d
    disc = choice("controller.discretisation", c.get("discretisation", "rk4"), DISCRETISATIONS)
    return replace(
        ctrl,
        period=period,
        discretisation=disc,
        input_delay=delays["input_delay"],
        measurement_delay=delays["measurement_delay"],
    )


@functools.cache
def metric_names(outputs: str) -> tuple[str, ...]:
    """Every metric name the engine reports for ``outputs``.

    From :func:`ftc.sim.metrics.metric_names`, which knows the engine's metrics.
    """
    return engine_metric_names(output_matrix(outputs))


#: The model-mismatch metrics ``ftc validate`` adds when ``record_every`` is 1
#: (``ftc.suite.validate.flatten_mismatch``).
MISMATCH_METRICS = frozenset(
    f"mismatch.{block}{kind}_{stat}.{state}"
    for block in ("", "design.")
    for kind in ("shadow", "residual")
    for stat in ("rms", "max")
    for state in STATE
)


def check_metric(where: str, metric: str, outputs: str, mismatch: bool, why: str = "") -> None:
    """Refuse a metric name that a run with ``outputs`` does not report; ``mismatch``:
    whether the ``mismatch.*`` metrics are reported (``why`` says why not)."""
    if metric in MISMATCH_METRICS:
        if not mismatch:
            raise FTCError(f"{where}={metric!r} is not available: {why}")
        return
    if metric not in metric_names(outputs):
        raise FTCError(f"{where}={metric!r} is not a metric name")


#: A fault of these kinds needs at least one of these keys to act (each defaults to 0).
FAULT_NEEDS: dict[str, tuple[str, ...]] = {
    "step": ("value",),
    "bias": ("value",),
    "ramp": ("slope", "offset"),
    "sinusoid": ("amplitude", "offset"),
    "loss": ("rho",),
}
#: The input keys each input type uses.
INPUT_USES: dict[str, tuple[str, ...]] = {
    "sinusoid": ("amplitude", "frequency", "phase", "offset"),
    "step": ("amplitude", "offset", "start"),
    "zero": (),
}


def _on_grid(lo: float, end: float, dt: float, steps: int, hi: float = math.inf) -> bool:
    """Whether a step ``k < steps`` of the engine's grid ``t = k dt`` has ``lo <= t < end``
    and ``t <= hi``."""
    if lo > (steps - 1) * dt or lo >= end or lo > hi:
        return False
    k = max(0, math.ceil(lo / dt) - 1)
    while k * dt < lo:
        k += 1
    t = k * dt
    return k < steps and t < end and t <= hi


def _does_nothing(spec: FaultSpec | SensorFaultSpec) -> bool:
    """Whether a fault's values make it identically zero (no effect on u_act)."""
    g = spec.get
    if spec.type in ("step", "bias"):
        return g("value") == 0
    if spec.type == "ramp":
        return g("slope") == 0 and g("offset") == 0
    if spec.type == "sinusoid":
        still = g("amplitude") == 0 or (g("frequency", 1.0) == 0 and math.sin(g("phase")) == 0)
        return g("offset") == 0 and still
    if spec.type == "loss":
        return g("rho") == 0
    if spec.type == "paper":
        return g("scale", 1.0) == 0
    return False


def check_fault(
    spec: FaultSpec | SensorFaultSpec,
    duration: float,
    dt: float,
    where: str,
    notes: list[str] | None = None,
    drawn: frozenset[str] = frozenset(),
) -> None:
    """Refuse a fault that can never act inside the run; note one that does nothing.

    Refused: a window starting at or after the end of the run or ending after it, a window
    that holds no control step, a kind without any of the keys it acts through
    (:data:`FAULT_NEEDS`: a ``step`` fault without ``value`` adds 0). Noted in ``notes``
    (warnings): a ``paper`` fault whose own windows [10, 20] and [30, 45] s miss its window
    in the run, and values that make the fault identically zero (``value = 0``, ``rho =
    0``, ...) unless one of them is ``drawn`` (a campaign distribution).
    """
    if spec.start >= duration:
        raise FTCError(f"{where}.start={spec.start} lies outside the run (duration={duration})")
    if math.isfinite(spec.end) and spec.end > duration:
        raise FTCError(f"{where}.end={spec.end} lies outside the run (duration={duration})")
    steps = steps_of(duration, dt)
    if not _on_grid(spec.start, spec.end, dt, steps):
        raise FTCError(
            f"{where}: the window [{spec.start:g}, {spec.end:g}) holds no control step of the "
            f"run (duration={duration:g}, dt={dt:g}): the fault never acts"
        )
    needs = FAULT_NEEDS.get(spec.type, ())
    if needs and not any(k in spec.values for k in needs):
        keys = " or ".join(repr(k) for k in needs)
        raise FTCError(f"{where}: a {spec.type} fault without {keys} never acts (0 by default)")
    if notes is None:
        return
    if spec.type == "paper" and not any(
        _on_grid(max(spec.start, lo), spec.end, dt, steps, hi) for lo, hi in PAPER_WINDOWS
    ):
        notes.append(
            f"{where}: the paper fault acts on [10, 20] and [30, 45] s only, outside its "
            f"window [{spec.start:g}, {spec.end:g}) in this run (duration={duration:g}): it "
            "does nothing"
        )
    if not drawn & set(spec.values) and _does_nothing(spec):
        vals = ", ".join(f"{k} = {v:g}" for k, v in spec.values.items())
        notes.append(f"{where}: a {spec.type} fault with {vals} does nothing")


def check_input(inp: dict[str, Any], duration: float, dt: float, notes: list[str]) -> None:
    """Refuse a step input that never switches on inside the run; note input keys its type
    does not use (they have no effect)."""
    kind = inp.get("type", "sinusoid")
    for key in inp:
        if key != "type" and key not in INPUT_USES[kind]:
            notes.append(f"input.{key} has no effect on a {kind} input")
    if kind == "step" and not _on_grid(inp.get("start", 0.0), math.inf, dt, steps_of(duration, dt)):
        raise FTCError(
            f"input.start={inp.get('start')!r} lies outside the run (duration={duration}): "
            "the step never happens"
        )


def parse_fault(raw: dict[str, Any], where: str) -> FaultSpec:
    """Build a :class:`ftc.sim.actuator.FaultSpec` from a TOML table, naming any bad key."""
    kind = raw.get("type")
    if kind not in KINDS:
        raise FTCError(f"{where}.type={kind!r}: expected one of {', '.join(KINDS)}")
    allowed = {"type", "start", "end", *KIND_KEYS[kind], *TRIGGER_KEYS}
    for key, val in raw.items():
        if key not in allowed:
            raise FTCError(f"{where}: unknown key {key!r} for a {kind} fault")
        if key in TRIGGER_KEYS:
            continue
        if key != "type" and not (key == "end" and val == float("inf")):
            number(f"{where}.{key}", val)  # finite (end may be inf), no bool, no subnormal
    start = float(raw.get("start", 0.0))
    end = float(raw.get("end", float("inf")))
    if start < 0 or not end > start:
        raise FTCError(f"{where}: window start={start} end={end} must satisfy 0 <= start < end")
    if kind == "loss" and not 0.0 <= float(raw.get("rho", 0.0)) <= 1.0:
        raise FTCError(f"{where}.rho={raw.get('rho')!r} must lie in [0, 1]")
    vals = {k: float(v) for k, v in raw.items() if k not in ("type", "start", "end", *TRIGGER_KEYS)}
    return FaultSpec(type=kind, start=start, end=end, values=vals,
                     trigger=parse_trigger(raw, where))  # fmt: skip


def load_scenario(path: str | Path, notes: list[str] | None = None) -> Scenario:
    """Read and validate one scenario file (errors and ``notes`` name the file)."""
    p = Path(path)
    return parse_scenario(read_toml(p, "scenario file"), source=str(p), notes=notes)
