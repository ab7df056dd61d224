"""What an envelope search varies: quantities of a scenario, their ranges, the criteria judged.

A quantity is a path into the scenario's TOML (``docs/scenarios.md``) naming one number:

==============================  ============================================================
``fault.N.KEY``                 a key of fault component ``N`` (0-based): ``value`` (bias,
                                step, stuck), ``rho`` (loss), ``slope`` / ``offset`` (ramp),
                                ``amplitude`` / ``frequency`` / ``phase`` / ``offset``
                                (sinusoid)
``plant_scale.P``               the factor of plant parameter ``P`` (``Jm Jl h m k Bv Ktau g``)
``plant.P``                     plant parameter ``P`` itself
``actuator.voltage_limit``      the saturation limit [V]
``noise.std``                   the measurement noise std of every output
``disturbance.std``             the std of d(t)
==============================  ============================================================

``--vary QUANTITY=LO:HI`` gives one (:func:`parse_vary`). Each point of a search is the
scenario's own TOML with the quantities set, parsed again by
:func:`ftc.config.scenario.parse_scenario`, so every check of a scenario file holds for every
point (``rho`` in [0, 1], a key the fault kind does not have, ...). The range's two ends are
parsed (and their plants compiled) before any simulation: a bad spec is one line, exit 2.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from ftc import FTCError
from ftc.config.criteria import Criterion
from ftc.config.scenario import Scenario, parse_scenario
from ftc.files.names import printable
from ftc.model.params import Params
from ftc.model.plant import PlantSettings, load_model

__all__ = ["EnvelopeSpec", "Quantity", "apply", "build_spec", "parse_vary", "point_scenario"]

PARAMS = tuple(Params.__dataclass_fields__)
FAULT_KEYS = ("value", "rho", "slope", "offset", "amplitude", "frequency", "phase")
_FORMS = (
    "fault.N.KEY (KEY one of " + ", ".join(FAULT_KEYS) + "), plant_scale.P, plant.P "
    "(P one of " + ", ".join(PARAMS) + "), actuator.voltage_limit, noise.std, disturbance.std"
)
_VARY_RE = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_.]*)\s*=\s*([^:]+):([^:]+)\s*$")


@dataclass(frozen=True)
class Quantity:
    """One varied quantity: its path and range ``[lo, hi]`` (``lo < hi``)."""

    path: str
    lo: float
    hi: float

    def to_json(self) -> dict[str, Any]:
        return {"quantity": self.path, "lo": self.lo, "hi": self.hi}


def _number(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise FTCError(f"--vary {what}: {text.strip()!r} is not a number") from None
    if not math.isfinite(v):
        raise FTCError(f"--vary {what}: {text.strip()!r} is not a finite number")
    return v


def check_path(path: str) -> None:
    """Refuse a quantity path that names nothing an envelope can vary (one line)."""
    parts = path.split(".")
    ok = (
        (len(parts) == 3 and parts[0] == "fault" and parts[1].isdigit() and parts[2] in FAULT_KEYS)
        or (len(parts) == 2 and parts[0] in ("plant_scale", "plant") and parts[1] in PARAMS)
        or path in ("actuator.voltage_limit", "noise.std", "disturbance.std")
    )
    if not ok:
        raise FTCError(f"--vary: unknown quantity {path!r}; expected one of {_FORMS}")


def parse_vary(text: str) -> Quantity:
    """``QUANTITY=LO:HI`` (e.g. ``fault.0.value=0:2``) as a :class:`Quantity`.

    Raises
    ------
    FTCError
        Not of that form, an unknown quantity, a bound that is not a finite number, or an
        empty range (``LO >= HI``).
    """
    m = _VARY_RE.match(text)
    if m is None:
        raise FTCError(f"--vary {text!r}: expected QUANTITY=LO:HI, e.g. fault.0.value=0:2")
    path, lo_s, hi_s = m.groups()
    check_path(path)
    lo, hi = _number(lo_s, f"{path} lower bound"), _number(hi_s, f"{path} upper bound")
    if not lo < hi:
        raise FTCError(f"--vary {path}={lo:g}:{hi:g} is an empty range (it needs LO < HI)")
    return Quantity(path, lo, hi)


def apply(data: dict[str, Any], values: dict[str, float]) -> dict[str, Any]:
    """A deep copy of the scenario TOML ``data`` with each quantity path set to its value.

    Raises
    ------
    FTCError
        ``fault.N`` names a fault component the scenario does not have.
    """
    out = copy.deepcopy(data)
    for path, v in values.items():
        parts = path.split(".")
        if parts[0] == "fault":
            faults = out.get("fault", [])
            if isinstance(faults, dict):
                faults = out["fault"] = [faults]
            i = int(parts[1])
            if not isinstance(faults, list) or i >= len(faults):
                n = len(faults) if isinstance(faults, list) else 0
                raise FTCError(f"--vary {path}: the scenario has {n} fault component(s)")
            faults[i][parts[2]] = float(v)
        elif path == "noise.std":
            out.setdefault("noise", {})["std"] = float(v)
        else:
            out.setdefault(parts[0], {})[parts[1]] = float(v)
    return out


@dataclass(frozen=True)
class EnvelopeSpec:
    """A checked envelope request.

    Attributes
    ----------
    data, source
        The scenario's TOML and the file it came from.
    base
        The scenario as given (its own values of the quantities).
    quantities
        One quantity (a boundary per criterion) or two (a boundary curve: the second's
        boundary at each of ``grid`` values of the first).
    criteria
        The criteria judged (absolute thresholds only).
    resolution
        Width of the boundary interval to reach, in units of the searched quantity.
    points
        Points per bracket per round (the batch width of a refinement).
    grid
        Values of the first quantity of a two-quantity search.
    """

    data: dict[str, Any]
    source: str
    base: Scenario
    quantities: tuple[Quantity, ...]
    criteria: tuple[Criterion, ...]
    resolution: float
    points: int
    grid: int

    @property
    def searched(self) -> Quantity:
        """The quantity whose boundary is searched (the last one)."""
        return self.quantities[-1]

    def to_json(self) -> dict[str, Any]:
        return {
            "scenario": self.base.name,
            "source": self.source,
            "vary": [q.to_json() for q in self.quantities],
            "criteria": [describe(c) for c in self.criteria],
            "resolution": self.resolution,
            "points": self.points,
            "grid": self.grid if len(self.quantities) == 2 else None,
        }

    def fingerprint(self, gains_digest: str) -> str:
        """SHA-256 of the scenario TOML, the request and the gains: a resume must match.

        The resolution is left out: a search to a finer resolution asks for the same points
        first (:func:`ftc.envelope.search.search`), so ``--resume --resolution R`` refines
        a stored search further."""
        request = {k: v for k, v in self.to_json().items() if k != "resolution"}
        blob = json.dumps(
            {"data": self.data, "request": request, "gains": gains_digest},
            sort_keys=True,
            default=str,
        )
        return hashlib.sha256(blob.encode()).hexdigest()


def describe(c: Criterion) -> str:
    """``metric <= T`` / ``metric >= T``, as the criteria rows write it."""
    return f"{c.metric} {'<=' if c.op == 'max' else '>='} {c.threshold:g}"


def point_scenario(spec: EnvelopeSpec, values: dict[str, float]) -> Scenario:
    """The scenario at one point: the TOML with the values set, parsed and checked, with the
    envelope's criteria (the relative ones of the file dropped)."""
    s = parse_scenario(apply(spec.data, values), source=spec.source, notes=None)
    return replace(s, criteria=spec.criteria)


def select_criteria(
    s: Scenario, names: list[str] | None, notes: list[str]
) -> tuple[Criterion, ...]:
    """The criteria an envelope judges: those named (by metric), or all of the scenario's.

    A criterion relative to another run (``relative_to``) has no threshold of its own at a
    point of the search: named, it is refused; otherwise it is left out with a note.
    """
    where = printable(s.source)
    if names:
        chosen = []
        for n in names:
            found = [c for c in s.criteria if c.metric == n]
            if not found:
                have = ", ".join(c.metric for c in s.criteria) or "none"
                raise FTCError(f"--criteria {n!r}: {where} has no criterion on it (it has: {have})")
            for c in found:
                if c.relative_to is not None:
                    raise FTCError(
                        f"--criteria {n!r}: {where} judges it relative to {c.relative_to!r}; "
                        "an envelope needs an absolute threshold (write max = or min = a number)"
                    )
            chosen.extend(found)
        return tuple(chosen)
    kept = []
    for c in s.criteria:
        if c.relative_to is None:
            kept.append(c)
        else:
            notes.append(
                f"note: {where}: criterion on {c.metric} relative to {c.relative_to!r} left out "
                "(an envelope judges each point alone)"
            )
    if not kept:
        raise FTCError(f"{where}: no criterion with an absolute threshold to find a boundary of")
    return tuple(kept)


def build_spec(
    data: dict[str, Any],
    source: str,
    vary: list[str],
    *,
    criteria: list[str] | None = None,
    resolution: float | None = None,
    points: int = 8,
    grid: int = 5,
    notes: list[str] | None = None,
) -> EnvelopeSpec:
    """Check an envelope request completely, before any simulation.

    The scenario is parsed as given and at every corner of the range (its plants compiled
    by MuJoCo), so a value the scenario cannot take fails here.

    Raises
    ------
    FTCError
        One line naming what is wrong.
    """
    notes = [] if notes is None else notes
    base = parse_scenario(data, source=source, notes=notes)
    if not vary:
        raise FTCError("give the quantity to vary: --vary QUANTITY=LO:HI")
    if len(vary) > 2:
        raise FTCError(f"--vary given {len(vary)} times; an envelope varies one or two quantities")
    qs = tuple(parse_vary(v) for v in vary)
    if len(qs) == 2 and qs[0].path == qs[1].path:
        raise FTCError(f"--vary {qs[0].path} given twice")
    searched = qs[-1]
    width = searched.hi - searched.lo
    res = width / 50 if resolution is None else resolution
    if not (math.isfinite(res) and res > 0):
        raise FTCError(f"--resolution={res!r} must be a positive number")
    if res >= width:
        raise FTCError(
            f"--resolution={res:g} is not below the width {width:g} of the range of {searched.path}"
        )
    if points < 1:
        raise FTCError(f"--points={points} must be >= 1")
    if len(qs) == 2 and grid < 2:
        raise FTCError(f"--grid={grid} must be >= 2 (values of {qs[0].path})")
    chosen = select_criteria(base, criteria, notes)
    spec = EnvelopeSpec(data, source, base, qs, chosen, float(res), points, grid)
    corners: list[dict[str, float]] = [{}]
    for q in qs:
        corners = [{**c, q.path: v} for c in corners for v in (q.lo, q.hi)]
    for c in corners:
        at = ", ".join(f"{k} = {v:g}" for k, v in c.items())
        try:
            s = point_scenario(spec, c)
            load_model(s.params, PlantSettings(s.integrator, s.dt))
        except FTCError as exc:
            raise type(exc)(f"--vary at {at}: {exc}") from None
    return spec


#: Keys of an envelope file's ``[envelope]`` table (the command line's options).
FILE_KEYS = {"vary", "criteria", "resolution", "points", "grid", "box"}


def load_target(path: str) -> tuple[dict[str, Any], str, dict[str, Any]]:
    """The scenario TOML, its source and the envelope file's options from ``path``.

    ``path`` is a scenario file (the options then come from the command line), or an
    envelope file: a ``[scenario]`` table (a whole scenario, ``docs/scenarios.md``) and an
    ``[envelope]`` table with ``vary`` (a list of ``QUANTITY=LO:HI``), and optionally
    ``criteria`` (metric names), ``resolution``, ``points``, ``grid``, ``box`` (a box file
    for the robust certificate, relative to the envelope file). A shipped file is
    found by its name (``envelopes/bias_design``, :func:`ftc.resources.shipped`).
    """
    from ftc.config.checks import number, table
    from ftc.files.reading import path_kind, read_toml
    from ftc.resources import shipped

    p = Path(path)
    if path_kind(p) == "missing":
        found = shipped(path)
        if found is None:
            raise FTCError(f"scenario or envelope file not found: {printable(p)}")
        p = found
    data = read_toml(p, "scenario file")
    if "envelope" not in data:
        return data, str(p), {}
    where = printable(p)
    try:
        table("", data, {"envelope", "scenario"})
        opts = table("envelope", data["envelope"], FILE_KEYS)
        scen = data.get("scenario")
        if not isinstance(scen, dict):
            raise FTCError("scenario must be a table (the scenario the envelope varies)")
        vary = opts.get("vary")
        if not isinstance(vary, list) or not all(isinstance(v, str) for v in vary):
            raise FTCError("envelope.vary must be a list of 'QUANTITY=LO:HI' strings")
        crit = opts.get("criteria")
        if crit is not None and (
            not isinstance(crit, list) or not all(isinstance(c, str) for c in crit)
        ):
            raise FTCError("envelope.criteria must be a list of metric names")
        out: dict[str, Any] = {"vary": vary, "criteria": crit}
        if "resolution" in opts:
            res = number("envelope.resolution", opts["resolution"], positive=True)
            out["resolution"] = float(res)
        if "box" in opts:
            if not isinstance(opts["box"], str):
                raise FTCError("envelope.box must be the path of a box file")
            bp = Path(opts["box"])
            out["box"] = str(bp if bp.is_absolute() else p.parent / bp)
        for key in ("points", "grid"):
            if key in opts:
                out[key] = int(number(f"envelope.{key}", opts[key], integer=True, positive=True))
    except FTCError as exc:
        raise FTCError(f"{where}: {exc}") from None
    return scen, str(p), out
