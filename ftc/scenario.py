"""Scenario files (TOML in ``validation/``): everything one closed-loop run needs.

The schema is documented in ``docs/scenarios.md``. Unknown keys, wrong types and
inconsistent values are rejected with a one-line :class:`ftc.FTCError` naming the key,
before any simulation starts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ftc import FTCError
from ftc.faults import FaultSpec, parse_fault
from ftc.params import Params, params_from_mapping, read_toml
from ftc.signals import DISTURBANCE_KINDS, INPUT_KINDS, DisturbanceSpec, InputSpec
from ftc.tomlcheck import choice, number, table

OBSERVERS = ("corrected", "printed")
DERIVATIVES = ("model", "ideal", "filtered")
METRIC_OPS = ("max", "min")


@dataclass(frozen=True)
class Criterion:
    """A pass criterion: ``metric <= max`` or ``metric >= min``; with ``relative_to`` the
    threshold is ``factor * (the same metric of that scenario)``."""

    metric: str
    op: str
    threshold: float | None = None
    relative_to: str | None = None
    factor: float = 1.0
    note: str = ""


@dataclass(frozen=True)
class ControllerSpec:
    """Which gains and variants run: ``gains`` is ``"design"``, ``"paper"`` or a file."""

    enabled: bool = True
    gains: str = "design"
    observer: str = "corrected"
    derivative: str = "model"
    derivative_tau: float = 0.01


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

    @property
    def steps(self) -> int:
        return int(round(self.duration / self.dt))


TOP_KEYS = {
    "name", "description", "duration", "dt", "seed", "integrator", "outputs", "plant",
    "plant_scale", "design_params", "controller", "input", "fault", "disturbance", "noise",
    "actuator", "metrics", "criteria", "record_every",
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


def parse_scenario(data: dict[str, Any], source: str = "scenario") -> Scenario:
    """Validate a parsed scenario mapping and build a :class:`Scenario`."""
    table(source, data, TOP_KEYS)
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise FTCError(f"{source}: name={name!r} must be a non-empty string")
    kw: dict[str, Any] = {"name": name, "source": source}
    if "description" in data:
        kw["description"] = str(data["description"])
    kw["duration"] = number("duration", data.get("duration", 60.0), positive=True)
    kw["dt"] = number("dt", data.get("dt", 1e-3), positive=True)
    if kw["dt"] > kw["duration"]:
        raise FTCError(f"dt={kw['dt']} is longer than duration={kw['duration']}")
    kw["seed"] = int(number("seed", data.get("seed", 0), integer=True))
    kw["record_every"] = int(number("record_every", data.get("record_every", 1), integer=True))
    if kw["record_every"] < 1:
        raise FTCError(f"record_every={kw['record_every']} must be >= 1")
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
        raise FTCError(f"controller.gains={c['gains']!r} must be 'design', 'paper' or a path")
    ctrl = ControllerSpec(
        enabled=c.get("enabled", True),
        gains=c.get("gains", "design"),
        observer=choice("controller.observer", c.get("observer", "corrected"), OBSERVERS),
        derivative=choice("controller.derivative", c.get("derivative", "model"), DERIVATIVES),
        derivative_tau=number(
            "controller.derivative_tau", c.get("derivative_tau", 0.01), positive=True
        ),
    )
    if ctrl.gains not in ("design", "paper"):
        p = Path(ctrl.gains)
        if not p.is_absolute() and source not in ("scenario", ""):
            p = Path(source).parent / p
        if not p.is_file():
            raise FTCError(
                f"controller.gains={ctrl.gains!r}: not 'design' or 'paper', "
                "and no gains file of that name"
            )
        ctrl = replace(ctrl, gains=str(p))
    kw["controller"] = ctrl

    inp = table("input", data.get("input", {}), set(InputSpec.__dataclass_fields__))
    choice("input.type", inp.get("type", "sinusoid"), INPUT_KINDS)
    for key, v in inp.items():
        if key != "type":
            number(f"input.{key}", v)
    kw["input"] = InputSpec(**inp)

    faults = data.get("fault", [])
    if isinstance(faults, dict):
        faults = [faults]
    if not isinstance(faults, list):
        raise FTCError("fault must be a table or an array of tables ([[fault]])")
    specs = tuple(parse_fault(table(f"fault[{i}]", f, set(f)), f"fault[{i}]")
                  for i, f in enumerate(faults))  # fmt: skip
    for i, s in enumerate(specs):
        if s.start >= kw["duration"]:
            raise FTCError(
                f"fault[{i}].start={s.start} lies outside the run (duration={kw['duration']})"
            )
        if math.isfinite(s.end) and s.end > kw["duration"]:
            raise FTCError(
                f"fault[{i}].end={s.end} lies outside the run (duration={kw['duration']})"
            )
    kw["faults"] = specs

    dist = table("disturbance", data.get("disturbance", {}), {"type", "std", "period"})
    choice("disturbance.type", dist.get("type", "gaussian"), DISTURBANCE_KINDS)
    if "std" in dist and number("disturbance.std", dist["std"]) < 0:
        raise FTCError(f"disturbance.std={dist['std']!r} must be >= 0")
    if "period" in dist:
        number("disturbance.period", dist["period"], positive=True)
    kw["disturbance"] = DisturbanceSpec(**dist)

    noise = table("noise", data.get("noise", {}), {"std"})
    nout = 4 if kw["outputs"] == "full" else 3
    std = noise.get("std", 0.0)
    std = [std] * nout if not isinstance(std, list) else std
    if len(std) != nout:
        raise FTCError(f"noise.std has {len(std)} entries; outputs={kw['outputs']} has {nout}")
    for i, v in enumerate(std):
        if number(f"noise.std[{i}]", v) < 0:
            raise FTCError(f"noise.std[{i}]={v!r} must be >= 0")
    kw["noise_std"] = tuple(float(v) for v in std)

    act = table("actuator", data.get("actuator", {}), {"voltage_limit"})
    if "voltage_limit" in act:
        kw["voltage_limit"] = float(
            number("actuator.voltage_limit", act["voltage_limit"], positive=True)
        )

    met = table("metrics", data.get("metrics", {}), {"window_start"})
    ws = float(number("metrics.window_start", met.get("window_start", 10.0)))
    if not 0 <= ws < kw["duration"]:
        raise FTCError(f"metrics.window_start={ws} lies outside the run")
    kw["window_start"] = ws

    crit = data.get("criteria", [])
    if not isinstance(crit, list):
        raise FTCError("criteria must be an array of tables ([[criteria]])")
    kw["criteria"] = tuple(_criterion(i, c) for i, c in enumerate(crit))
    return Scenario(**kw)


def _criterion(i: int, raw: Any) -> Criterion:
    where = f"criteria[{i}]"
    c = table(where, raw, {"metric", "max", "min", "relative_to", "note"})
    if not isinstance(c.get("metric"), str):
        raise FTCError(f"{where}.metric must be a metric name")
    ops = [k for k in METRIC_OPS if k in c]
    rel = c.get("relative_to")
    if rel is not None and not isinstance(rel, str):
        raise FTCError(f"{where}.relative_to must be a scenario name")
    if len(ops) != 1:
        raise FTCError(f"{where}: give exactly one of 'max' or 'min'")
    op = ops[0]
    if rel is None:
        thr = float(number(f"{where}.{op}", c[op]))
        return Criterion(c["metric"], op, threshold=thr, note=str(c.get("note", "")))
    factor = float(number(f"{where}.{op}", c[op], positive=True))
    note = str(c.get("note", ""))
    return Criterion(c["metric"], op, relative_to=rel, factor=factor, note=note)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate one scenario file."""
    p = Path(path)
    if p.is_dir():
        raise FTCError(f"{p} is a directory, not a scenario file")
    return parse_scenario(read_toml(p), source=str(p))
