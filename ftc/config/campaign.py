"""Robustness campaigns: a base scenario, sampled plant parameters, fault families, gains sets.

A campaign file (TOML, schema in ``docs/campaigns.md``) names a base scenario, the plant
parameters to perturb (uniform, normal or grid; relative or absolute), optional fault
families, the gains sets to compare, pass criteria and which runs to record.
:func:`load_campaign` checks all of it, and every sample it implies, before any work;
unknown keys and bad values are one-line :class:`ftc.FTCError` messages naming the key.

Sampling is a pure function of ``(seed, sample id)``: each sample draws from its own
generators ``SeedSequence(seed, spawn_key=(sample, stream, index))``, so a resumed or
distributed campaign builds bit-identical scenarios in any order, on any machine.
Only the plant is perturbed; the controller keeps the base scenario's design model.

The work is split into fixed *units* (one per sample and gains set, ``unit = sample * G +
g``) and fixed *batches* of ``batch_size`` consecutive units; see
:mod:`ftc.campaign.executors` (running them), :mod:`ftc.campaign.store` (results) and
:mod:`ftc.campaign.summary` (pass rates, sensitivity, worst cases).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import itertools
import json
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ftc import FTCError
from ftc.config.box import ParamBox
from ftc.config.checks import number, table, text
from ftc.config.criteria import Criterion, parse_criterion
from ftc.config.scenario import (
    NAMED_GAINS,
    Scenario,
    check_fault,
    check_metric,
    parse_fault,
    parse_scenario,
)
from ftc.control.gains import check_gains_file
from ftc.files.names import check_name, check_path, printable
from ftc.files.reading import path_kind, read_toml
from ftc.model.params import Params
from ftc.resources import shipped
from ftc.sim.actuator import FaultSpec
from ftc.sim.decay import DECAY_METRICS
from ftc.sim.runsize import (
    BASE_BYTES,
    BATCH_BYTES_PER_RUN,
    MAX_RUNS,
    RECORD_GROUP,
    ROW_SECONDS,
    SUMMARY_BYTES_PER_RUN,
    WORKER_BYTES,
    Estimate,
    check,
    notify,
    recorded_rows,
    run_time,
    suite_memory,
)

TOP_KEYS = {
    "name",
    "description",
    "base",
    "override",
    "samples",
    "seed",
    "batch_size",
    "scenario_seed",
    "gains",
    "parameters",
    "fault_family",
    "criteria",
    "record",
    "summary",
    "required_pass_rate",
    "certificate",
}
KINDS = ("uniform", "normal", "grid")
SCENARIO_SEEDS = ("per-sample", "base")
PARAM_NAMES = tuple(f.name for f in dataclasses.fields(Params))

#: Independent random streams of a sample (the second entry of the spawn key).
_STREAM_PARAM, _STREAM_FAMILY, _STREAM_FAULT, _STREAM_SEED = 0, 1, 2, 3
_MAX_REJECTIONS = 10_000


#: Why a campaign criterion cannot be on a ``mismatch.*`` metric.
_NO_MISMATCH = "campaigns do not compute the model-mismatch statistics"


# --------------------------------------------------------------------------------------
# Specification
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Distribution:
    """A scalar distribution: ``uniform`` on [low, high], ``normal`` (mean, std, optionally
    truncated to [low, high] by rejection), or ``grid`` (the listed values)."""

    kind: str
    low: float | None = None
    high: float | None = None
    mean: float | None = None
    std: float | None = None
    values: tuple[float, ...] = ()

    def _needed(self, key: str) -> float:
        """The parameter ``key`` (``low``, ``high``, ``mean``, ``std``) this kind requires."""
        value = getattr(self, key)
        if value is None:
            raise FTCError(f"a {self.kind} distribution needs '{key}'")
        return float(value)

    def draw(self, rng: np.random.Generator, where: str) -> float:
        """One value from ``rng`` (not for grids, whose values are enumerated)."""
        if self.kind == "uniform":
            return float(rng.uniform(self._needed("low"), self._needed("high")))
        lo = -math.inf if self.low is None else self.low
        hi = math.inf if self.high is None else self.high
        mean, std = self._needed("mean"), self._needed("std")
        for _ in range(_MAX_REJECTIONS):
            v = float(rng.normal(mean, std))
            if lo <= v <= hi:
                return v
        raise FTCError(f"{where}: no value of the normal distribution fell in [{lo}, {hi}]")

    def representative(self) -> float:
        """A typical value (for checking a fault table before sampling)."""
        if self.kind == "grid":
            return self.values[0]
        if self.kind == "uniform":
            return 0.5 * (self._needed("low") + self._needed("high"))
        return self._needed("mean")

    def to_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {"kind": self.kind}
        for key in ("low", "high", "mean", "std"):
            if getattr(self, key) is not None:
                d[key] = getattr(self, key)
        if self.kind == "grid":
            d["values"] = list(self.values)
        return d


@dataclass(frozen=True)
class ParameterSpec:
    """One perturbed plant parameter; ``relative``: the draw multiplies the base value."""

    name: str
    dist: Distribution
    relative: bool

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "relative": self.relative, **self.dist.to_json()}


@dataclass(frozen=True)
class FaultFamily:
    """An alternative fault list; numeric fault keys may be distributions. A family may
    also set the actuator's ``voltage_limit`` (None: the base scenario's)."""

    name: str
    weight: float
    faults: tuple[dict[str, Any], ...]
    voltage_limit: float | None = None

    def to_json(self) -> dict[str, Any]:
        faults = [
            {k: (v.to_json() if isinstance(v, Distribution) else v) for k, v in f.items()}
            for f in self.faults
        ]
        out = {"name": self.name, "weight": self.weight, "fault": faults}
        if self.voltage_limit is not None:
            out["voltage_limit"] = self.voltage_limit
        return out


@dataclass(frozen=True)
class GainsSet:
    """A controller configuration every sample runs with (``None``: the base's setting)."""

    label: str
    gains: str | None = None
    observer: str | None = None
    derivative: str | None = None
    enabled: bool | None = None

    def to_json(self) -> dict[str, Any]:
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}


@dataclass(frozen=True)
class RecordSpec:
    """Runs re-run with a recording: the ``worst`` K per gains set by ``metric`` (highest
    first, diverged runs before all), and the listed ``samples`` (every gains set)."""

    worst: int = 3
    metric: str = "track_rms.theta_l"
    samples: tuple[int, ...] = ()


@dataclass(frozen=True)
class Sample:
    """What sample ``sample`` draws: plant, perturbed values and factors, seed, faults."""

    sample: int
    params: Params
    values: dict[str, float]
    factors: dict[str, float]
    seed: int
    family: str | None
    faults: tuple[FaultSpec, ...]
    #: The family's voltage limit (None: the base scenario's).
    voltage_limit: float | None = None
    #: Certified-box campaigns: ``"inside"`` or ``"outside"`` the certified box, and the
    #: point's box scale (:func:`box_scale`); None otherwise.
    region: str | None = None
    scale: float | None = None


#: Keys of the ``[certificate]`` section (``docs/campaigns.md``, certified-box campaigns).
CERT_KEYS = {
    "box", "file", "inside", "outside", "shell", "polytope", "kappa", "fit_start", "fit_end",
    "floor", "rate_tolerance", "bound_tolerance",
}  # fmt: skip


def box_scale(factors: dict[str, float], box: ParamBox) -> float:
    """The smallest scale ``s`` (:meth:`ftc.config.box.ParamBox.scaled`, log scale) whose box
    holds the point: ``max_i log f_i / log hi_i`` (``f_i > 1``) or ``log f_i / log lo_i``
    (``f_i < 1``) over the box's varying parameters."""
    s = 0.0
    for name, (lo, hi) in box.factors.items():
        f = factors.get(name, 1.0)
        if f > 1 and hi > 1:
            s = max(s, math.log(f) / math.log(hi))
        elif f < 1 and lo < 1:
            s = max(s, math.log(f) / math.log(lo))
        elif f != 1:
            s = math.inf
    return s


@dataclass(frozen=True)
class CertifiedSpec:
    """The ``[certificate]`` section: a certified box, where to sample, how to judge.

    Samples ``0 .. inside - 1`` are drawn log-uniformly in the box (each ``log f_i``
    uniform on ``[log lo_i, log hi_i]``); samples ``inside .. inside + outside - 1`` in the
    shell between scale 1 and ``shell``: a scale ``s`` uniform on ``(1, shell]``, then a
    point drawn uniformly on the surface of the box scaled by ``s`` (one varying parameter,
    chosen uniformly, on a face ``log f_j = s log lo_j`` or ``s log hi_j``, the others
    log-uniform within the scaled box), so every scale is equally represented.
    """

    box: ParamBox
    inside: int
    outside: int
    shell: float = 2.0
    file: str | None = None
    polytope: str = "box"
    kappa: float | None = None
    fit_start: float = 5.0
    fit_end: float | None = None
    floor: float = 1e-9
    rate_tolerance: float = 0.15
    bound_tolerance: float = 0.1

    @property
    def names(self) -> list[str]:
        """The box's varying parameters."""
        return [n for n, (lo, hi) in self.box.factors.items() if hi > lo]

    def draw(self, s: int, rng: np.random.Generator) -> tuple[dict[str, float], str, float]:
        """Factors, region and box scale of sample ``s`` (see the class docstring)."""
        names = self.names
        lo = np.log([self.box.factors[n][0] for n in names])
        hi = np.log([self.box.factors[n][1] for n in names])
        if s < self.inside:
            logf = lo + rng.random(len(names)) * (hi - lo)
            region = "inside"
        else:
            scale = float(1.0 + (self.shell - 1.0) * (1.0 - rng.random()))  # (1, shell]
            logf = scale * (lo + rng.random(len(names)) * (hi - lo))
            j = int(rng.integers(len(names)))
            logf[j] = scale * (lo[j] if rng.random() < 0.5 else hi[j])
            region = "outside"
        factors = {n: float(np.exp(v)) for n, v in zip(names, logf, strict=True)}
        return factors, region, box_scale(factors, self.box)

    def to_json(self) -> dict[str, Any]:
        d = {k: v for k, v in dataclasses.asdict(self).items() if k != "box"}
        d["box"] = self.box.to_json()
        return d


def _certificate(raw: Any, here: Path, base: Scenario) -> CertifiedSpec:
    """Parse ``[certificate]`` and check that the base scenario makes decay measurable."""
    from ftc.config.box import POLYTOPES, check_corners, load_box, parse_box

    c = table("certificate", raw, CERT_KEYS)
    if "box" not in c:
        raise FTCError("certificate.box: missing (a box file or an inline table of factors)")
    bx = c["box"]
    if isinstance(bx, str):
        check_path("certificate.box", bx)
        p = Path(bx) if Path(bx).is_absolute() else here / bx
        if path_kind(p) != "file":
            raise FTCError(f"certificate.box: box file not found: {printable(bx)}")
        box = load_box(str(p))
    elif isinstance(bx, dict):
        box = parse_box(bx, "certificate.box")
    else:
        raise FTCError("certificate.box must be a box file path or an inline table")
    check_corners(box, base.params)
    file = c.get("file")
    if file is not None:
        check_path("certificate.file", file)
        fp = Path(file) if Path(file).is_absolute() else here / file
        if path_kind(fp) != "file":
            raise FTCError(f"certificate.file: certificate file not found: {printable(file)}")
        file = str(fp)
    inside = int(number("certificate.inside", c.get("inside", 16), integer=True, nonnegative=True))
    outside = int(
        number("certificate.outside", c.get("outside", 16), integer=True, nonnegative=True)
    )
    if inside + outside == 0:
        raise FTCError("certificate: inside + outside must be at least 1 sample")
    shell = float(number("certificate.shell", c.get("shell", 2.0)))
    if not shell > 1:
        raise FTCError(f"certificate.shell={shell!r} must be > 1 (the outer box scale)")
    poly = c.get("polytope", "box")
    if poly not in POLYTOPES:
        raise FTCError(f"certificate.polytope={poly!r}: expected one of {', '.join(POLYTOPES)}")
    kappa = c.get("kappa")
    if kappa is not None and not number("certificate.kappa", kappa) > 1:
        raise FTCError(f"certificate.kappa={kappa!r} must be > 1")
    t_fault = _check_excitation(base)
    fit_start = float(number("certificate.fit_start", c.get("fit_start", 5.0), nonnegative=True))
    fit_end = c.get("fit_end")
    end = base.duration - 5.0 if fit_end is None else float(number("certificate.fit_end", fit_end))
    if not t_fault + fit_start + 1.0 <= end <= base.duration:
        raise FTCError(
            f"certificate: the fit window [{t_fault + fit_start:g}, {end:g}] s (fault step "
            f"at {t_fault:g} s + fit_start, fit_end) must be at least 1 s long and end by "
            f"the run's end ({base.duration:g} s)"
        )
    floor = float(number("certificate.floor", c.get("floor", 1e-9), positive=True))
    rtol = float(number("certificate.rate_tolerance", c.get("rate_tolerance", 0.15)))
    btol = float(number("certificate.bound_tolerance", c.get("bound_tolerance", 0.1)))
    if not 0 <= rtol < 1:
        raise FTCError(f"certificate.rate_tolerance={rtol!r} must lie in [0, 1)")
    if not btol >= 0:
        raise FTCError(f"certificate.bound_tolerance={btol!r} must be >= 0")
    return CertifiedSpec(
        box, inside, outside, shell, file, poly, None if kappa is None else float(kappa),
        fit_start, None if fit_end is None else end, floor, rtol, btol,
    )  # fmt: skip


def _check_excitation(base: Scenario) -> float:
    """The base scenario of a certified-box campaign must start at rest with only one step
    fault as excitation (the error loop's exogenous inputs zero after it): its start [s]."""
    why = []
    if base.input.type != "zero" and not (
        base.input.amplitude == 0 and base.input.offset == 0
    ):
        why.append("input.type must be 'zero'")
    if base.disturbance.type != "none" and base.disturbance.std != 0:
        why.append("disturbance.type must be 'none'")
    if any(v != 0 for v in base.noise_std):
        why.append("no measurement noise")
    if math.isfinite(base.voltage_limit):
        why.append("no actuator saturation")
    if not base.controller.enabled or base.controller.derivative != "model":
        why.append("the controller on with derivative = 'model' (what the certificate covers)")
    if base.timing_steps != (1, 0, 0):
        why.append("the controller at every physics step without delay (the continuous "
                   "certificate does not cover a control period or a delay; "
                   "`ftc certify --period` does, docs/sampled.md)")
    if base.sensor_faults:
        why.append("no [[sensor_fault]]")
    f = base.faults
    if any(spec.trigger is not None for spec in f):
        why.append("no triggered fault (when/until)")
    if len(f) != 1 or f[0].type != "step" or f[0].end < base.duration or f[0].get("value") == 0:
        why.append("exactly one [[fault]] of type 'step' with a non-zero value and no end")
    if why:
        raise FTCError(
            "certificate: the base scenario must make decay measurable (the loop at rest, "
            "then one step fault): " + "; ".join(why)
        )
    return float(f[0].start)


@dataclass(frozen=True)
class Campaign:
    """A validated campaign; see the module docstring and ``docs/campaigns.md``."""

    name: str
    source: str
    base: Scenario
    replicates: int
    seed: int
    batch_size: int
    scenario_seed: str
    parameters: tuple[ParameterSpec, ...]
    fault_families: tuple[FaultFamily, ...]
    gains: tuple[GainsSet, ...]
    criteria: tuple[Criterion, ...]
    record: RecordSpec = field(default_factory=RecordSpec)
    summary_metrics: tuple[str, ...] = ()
    required_pass_rate: dict[str, float] = field(default_factory=dict)
    description: str = ""
    #: The ``[certificate]`` section (a certified-box campaign), or None.
    certificate: CertifiedSpec | None = None
    #: Warnings and the size note found while checking the file (not part of the spec).
    notes: tuple[str, ...] = field(default=(), compare=False)

    # -- the plan --------------------------------------------------------------------

    @functools.cached_property
    def grid(self) -> list[tuple[float, ...]]:
        """Grid points: the Cartesian product of the grid parameters' values."""
        axes = [p.dist.values for p in self.parameters if p.dist.kind == "grid"]
        return list(itertools.product(*axes))

    @property
    def n_samples(self) -> int:
        """Number of samples: grid points x draws per grid point."""
        return len(self.grid) * self.replicates

    @property
    def n_units(self) -> int:
        """Number of runs: samples x gains sets."""
        return self.n_samples * len(self.gains)

    @property
    def n_batches(self) -> int:
        """Number of batches of at most ``batch_size`` runs."""
        return -(-self.n_units // self.batch_size)

    def unit(self, u: int) -> tuple[int, int]:
        """(sample, gains index) of unit ``u``."""
        return divmod(u, len(self.gains))

    def batch_units(self, j: int) -> range:
        """The units of batch ``j`` (consecutive, fixed by the campaign)."""
        return range(j * self.batch_size, min((j + 1) * self.batch_size, self.n_units))

    # -- sampling --------------------------------------------------------------------

    def _rng(self, sample: int, stream: int, index: int = 0) -> np.random.Generator:
        ss = np.random.SeedSequence(self.seed, spawn_key=(sample, stream, index))
        return np.random.default_rng(ss)

    def sample(self, s: int) -> Sample:
        """The draw of sample ``s`` (a pure function of the seed and ``s``)."""
        if not 0 <= s < self.n_samples:
            raise FTCError(f"sample {s} is outside the campaign (0 .. {self.n_samples - 1})")
        if self.certificate is not None:
            return self._certified_sample(s)
        point = self.grid[s // self.replicates]
        base = self.base.params
        values: dict[str, float] = {}
        gi = 0
        for i, p in enumerate(self.parameters):
            if p.dist.kind == "grid":
                draw = point[gi]
                gi += 1
            else:
                draw = p.dist.draw(self._rng(s, _STREAM_PARAM, i), f"parameters[{i}]")
            values[p.name] = getattr(base, p.name) * draw if p.relative else draw
        try:
            params = base.with_overrides(values)
        except FTCError as exc:
            raise FTCError(f"sample {s}: {exc}") from None
        factors = {
            k: v / getattr(base, k) if getattr(base, k) else math.nan for k, v in values.items()
        }
        family, faults, limit = None, self.base.faults, None
        if self.fault_families:
            w = np.array([f.weight for f in self.fault_families])
            k = int(self._rng(s, _STREAM_FAMILY).choice(len(w), p=w / w.sum()))
            fam = self.fault_families[k]
            family, limit = fam.name, fam.voltage_limit
            faults = tuple(
                self._fault(s, i, raw, self._rng(s, _STREAM_FAULT, i))
                for i, raw in enumerate(fam.faults)
            )
        seed = self.base.seed
        if self.scenario_seed == "per-sample":
            seed = int(self._rng(s, _STREAM_SEED).integers(2**31 - 1))
        return Sample(s, params, values, factors, seed, family, faults, limit)

    def _certified_sample(self, s: int) -> Sample:
        """Sample ``s`` of a certified-box campaign: inside the box for ``s < inside``, else
        in the shell between scale 1 and ``shell`` (:meth:`CertifiedSpec.draw`)."""
        cert = self.certificate
        assert cert is not None
        factors, region, scale = cert.draw(s, self._rng(s, _STREAM_PARAM))
        base = self.base.params
        values = {k: getattr(base, k) * v for k, v in factors.items()}
        try:
            params = base.with_overrides(values)
        except FTCError as exc:
            raise FTCError(f"sample {s} ({region} the box, scale {scale:.3g}): {exc}") from None
        seed = self.base.seed
        if self.scenario_seed == "per-sample":
            seed = int(self._rng(s, _STREAM_SEED).integers(2**31 - 1))
        return Sample(s, params, values, factors, seed, None, self.base.faults,
                      region=region, scale=scale)

    def _fault(self, s: int, i: int, raw: dict[str, Any], rng: np.random.Generator) -> FaultSpec:
        where = f"sample {s}: fault {i}"
        concrete = {
            k: (v.draw(rng, where) if isinstance(v, Distribution) else v) for k, v in raw.items()
        }
        spec = parse_fault(concrete, where)
        check_fault(spec, self.base.duration, self.base.dt, where)
        return spec

    def scenario(self, u: int) -> Scenario:
        """The scenario of unit ``u``: the base with the sample's plant, faults, seed and
        the gains set's controller settings."""
        s, g = self.unit(u)
        return self.scenario_of(self.sample(s), g)

    def scenario_of(self, smp: Sample, g: int) -> Scenario:
        """The scenario of a drawn sample with gains set ``g``."""
        gs = self.gains[g]
        ctrl = self.base.controller
        changes = {k: getattr(gs, k) for k in ("gains", "observer", "derivative", "enabled")}
        ctrl = replace(ctrl, **{k: v for k, v in changes.items() if v is not None})
        return replace(
            self.base,
            name=f"{self.name}/s{smp.sample:05d}/{gs.label}",
            params=smp.params,
            seed=smp.seed,
            faults=smp.faults,
            controller=ctrl,
            criteria=self.criteria,
            voltage_limit=(
                self.base.voltage_limit if smp.voltage_limit is None else smp.voltage_limit
            ),
        )

    def check_all_samples(self) -> None:
        """Draw every sample once (nothing kept) so a bad draw fails before any work."""
        for s in range(self.n_samples):
            self.sample(s)

    # -- identity --------------------------------------------------------------------

    def spec_json(self) -> dict[str, Any]:
        """Everything that determines the results, as canonical JSON-ready data."""
        base = dataclasses.asdict(self.base)
        for key in ("source", "description", "name", "criteria"):
            base.pop(key, None)
        return {
            "base": base,
            "samples": self.n_samples,
            "replicates": self.replicates,
            "seed": self.seed,
            "batch_size": self.batch_size,
            "scenario_seed": self.scenario_seed,
            "parameters": [p.to_json() for p in self.parameters],
            "fault_family": [f.to_json() for f in self.fault_families],
            "gains": [g.to_json() for g in self.gains],
            "criteria": [dataclasses.asdict(c) for c in self.criteria],
            **({"certificate": self.certificate.to_json()} if self.certificate else {}),
        }

    def fingerprint(self, gains_digests: list[str] | None = None) -> str:
        """SHA-256 of :meth:`spec_json` (and of the resolved gains, when given)."""
        blob = json.dumps(
            {"spec": self.spec_json(), "gains": gains_digests or []},
            sort_keys=True,
            default=str,
        )
        return hashlib.sha256(blob.encode()).hexdigest()


# --------------------------------------------------------------------------------------
# Parsing
# --------------------------------------------------------------------------------------


def _list_of_tables(where: str, v: Any) -> list[dict[str, Any]]:
    if isinstance(v, dict):
        v = [v]
    if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
        raise FTCError(f"{where} must be an array of tables ([[{where}]])")
    return v


def parse_distribution(where: str, raw: dict[str, Any], extra: set[str]) -> Distribution:
    """A :class:`Distribution` from a table with ``kind`` and its keys (plus ``extra``)."""
    kind = raw.get("kind")
    if kind not in KINDS:
        raise FTCError(f"{where}.kind={kind!r}: expected one of {', '.join(KINDS)}")
    keys = {
        "uniform": {"low", "high"},
        "normal": {"mean", "std", "low", "high"},
        "grid": {"values"},
    }[kind]
    table(where, raw, {"kind", *keys, *extra})
    if kind == "grid":
        vals = raw.get("values")
        if not isinstance(vals, list) or not vals:
            raise FTCError(f"{where}.values must be a non-empty array of numbers")
        vals = [float(number(f"{where}.values[{i}]", v)) for i, v in enumerate(vals)]
        if len(set(vals)) != len(vals):
            raise FTCError(f"{where}.values has repeated entries")
        return Distribution("grid", values=tuple(vals))
    if kind == "uniform":
        for key in ("low", "high"):
            if key not in raw:
                raise FTCError(f"{where}: a uniform distribution needs '{key}'")
        lo, hi = (float(number(f"{where}.{k}", raw[k])) for k in ("low", "high"))
        if not lo < hi:
            raise FTCError(f"{where}: low={lo} must be < high={hi}")
        return Distribution("uniform", low=lo, high=hi)
    if "std" not in raw:
        raise FTCError(f"{where}: a normal distribution needs 'std'")
    mean = raw.get("mean")
    if mean is None:
        if "relative" not in extra or not raw.get("relative", True):
            raise FTCError(f"{where}: a normal distribution needs 'mean'")
        mean = 1.0
    mean = float(number(f"{where}.mean", mean))
    std = float(number(f"{where}.std", raw["std"], positive=True))
    low = float(number(f"{where}.low", raw["low"])) if "low" in raw else None
    high = float(number(f"{where}.high", raw["high"])) if "high" in raw else None
    if low is not None and high is not None and not low < high:
        raise FTCError(f"{where}: low={low} must be < high={high}")
    return Distribution("normal", low=low, high=high, mean=mean, std=std)


def _parameter(i: int, raw: Any) -> ParameterSpec:
    where = f"parameters[{i}]"
    if not isinstance(raw, dict):
        raise FTCError(f"{where} must be a table")
    name = raw.get("name")
    if name not in PARAM_NAMES:
        raise FTCError(f"{where}.name={name!r}: expected one of {', '.join(PARAM_NAMES)}")
    rel = raw.get("relative", True)
    if not isinstance(rel, bool):
        raise FTCError(f"{where}.relative={rel!r} must be true or false")
    dist = parse_distribution(where, raw, {"name", "relative"})
    if rel:
        lows = list(dist.values) if dist.kind == "grid" else [dist.low]
        if any(v is not None and v < 0 for v in lows):
            raise FTCError(f"{where}: a relative factor must be >= 0")
    return ParameterSpec(name, dist, rel)


def _fault_family(i: int, raw: Any, base: Scenario, notes: list[str]) -> FaultFamily:
    where = f"fault_family[{i}]"
    fam = table(where, raw, {"name", "weight", "fault", "voltage_limit"})
    name = fam.get("name", f"family{i}")
    if not isinstance(name, str) or not name:
        raise FTCError(f"{where}.name={name!r} must be a non-empty string")
    weight = float(number(f"{where}.weight", fam.get("weight", 1.0), positive=True))
    faults = []
    for j, f in enumerate(_list_of_tables(f"{where}.fault", fam.get("fault", []))):
        fw = f"{where}.fault[{j}]"
        parsed: dict[str, Any] = {}
        for key, v in f.items():
            parsed[key] = parse_distribution(f"{fw}.{key}", v, set()) if isinstance(v, dict) else v
        for key, v in parsed.items():
            if isinstance(v, Distribution) and key == "type":
                raise FTCError(f"{fw}.type must be a fault type, not a distribution")
            if isinstance(v, Distribution) and v.kind == "grid":
                raise FTCError(f"{fw}.{key}: fault values may be uniform or normal, not grid")
        typical = {
            k: (v.representative() if isinstance(v, Distribution) else v) for k, v in parsed.items()
        }
        spec = parse_fault(typical, fw)
        drawn = frozenset(k for k, v in parsed.items() if isinstance(v, Distribution))
        check_fault(spec, base.duration, base.dt, fw, notes, drawn)
        faults.append(parsed)
    limit = None
    if "voltage_limit" in fam:
        limit = float(number(f"{where}.voltage_limit", fam["voltage_limit"], positive=True))
    return FaultFamily(name, weight, tuple(faults), limit)


def _gains_set(i: int, raw: Any, here: Path) -> GainsSet:
    """One gains set: a name (``design``, ``paper``), a gains file, or a table."""
    from ftc.config.scenario import DERIVATIVES, OBSERVERS

    where = f"gains[{i}]"
    if isinstance(raw, str):
        raw = {"gains": raw}
    g = table(where, raw, {"label", "gains", "observer", "derivative", "enabled"})
    for key in ("label", "gains", "observer", "derivative"):
        if key in g and (not isinstance(g[key], str) or not g[key]):
            raise FTCError(f"{where}.{key}={g[key]!r} must be a non-empty string")
    if "gains" in g:
        check_path(f"{where}.gains", g["gains"])
    if "enabled" in g and not isinstance(g["enabled"], bool):
        raise FTCError(f"{where}.enabled={g['enabled']!r} must be true or false")
    if g.get("observer", OBSERVERS[0]) not in OBSERVERS:
        raise FTCError(
            f"{where}.observer={g['observer']!r}: expected one of {', '.join(OBSERVERS)}"
        )
    if g.get("derivative", DERIVATIVES[0]) not in DERIVATIVES:
        raise FTCError(
            f"{where}.derivative={g['derivative']!r}: expected one of {', '.join(DERIVATIVES)}"
        )
    gains = g.get("gains")
    label = g.get("label")
    if gains is not None and gains not in NAMED_GAINS:
        p = Path(gains) if Path(gains).is_absolute() else here / gains
        if path_kind(p) != "file":
            raise FTCError(f"{where}: gains file not found: {printable(gains)}")
        check_gains_file(f"{where}.gains", p)
        label = label or p.stem
        gains = str(p)
    label = label or gains
    if label is None:
        raise FTCError(f"{where}: give a 'label' (or 'gains')")
    check_name(f"{where}.label" if "label" in g else f"{where}.label (default: from gains)", label)
    return GainsSet(label, gains, g.get("observer"), g.get("derivative"), g.get("enabled"))


def _merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """Top-level keys of ``override`` replace the base's; tables merge one level deep."""
    out = dict(base)
    for key, v in override.items():
        if isinstance(v, dict) and isinstance(out.get(key), dict):
            out[key] = {**out[key], **v}
        else:
            out[key] = v
    return out


def _base_scenario(data: dict[str, Any], source: str, notes: list[str]) -> Scenario:
    raw = data.get("base")
    here = Path(source).parent
    if isinstance(raw, str):
        check_path("base", raw)
        path = Path(raw) if Path(raw).is_absolute() else here / raw
        if path_kind(path) != "file":
            raise FTCError(f"base: scenario file not found: {printable(raw)}")
        mapping, src, where = read_toml(path, "scenario file"), str(path), printable(path)
    elif isinstance(raw, dict):
        mapping, src, where = raw, source, ""
    else:
        raise FTCError("base must be a scenario file path or an inline [base] table")
    override = data.get("override")
    if override is not None:
        if not isinstance(override, dict):
            raise FTCError("override must be a table of scenario keys")
        mapping = _merge(mapping, override)
        where = f"{where} with [override]" if where else "[override]"
    try:
        return parse_scenario(mapping, source=src, where=where, notes=notes)
    except FTCError as exc:
        raise FTCError(f"base: {exc}") from None


def _metric_checker(cert: CertifiedSpec | None, base: Scenario) -> Any:
    """``check_metric`` for the campaign's criteria, record and summary metrics; a certified-box
    campaign also has :data:`ftc.sim.decay.DECAY_METRICS`."""

    def check(where: str, metric: str) -> None:
        if cert is not None and metric in DECAY_METRICS:
            return
        check_metric(where, metric, base.outputs, False, _NO_MISMATCH)

    return check


def parse_campaign(
    data: dict[str, Any], source: str = "campaign.toml", workers: int | None = None
) -> Campaign:
    """Validate a parsed campaign mapping and build a :class:`Campaign` (every sample is
    drawn once, so a bad draw is reported too).

    Its size is checked before the samples are drawn (:data:`ftc.sim.runsize.MAX_RUNS` runs,
    the memory estimate of :func:`estimate_campaign` on ``workers`` processes);
    the warnings and a note on a large campaign are in :attr:`Campaign.notes`.
    """
    notes: list[str] = []
    table("", data, TOP_KEYS)
    if "base" not in data:
        raise FTCError("base: missing (a scenario file path or an inline [base] table)")
    base = _base_scenario(data, source, notes)
    if "name" in data:
        name = check_name("name", data["name"])
    else:
        name = check_name("name (default: the file name)", Path(source).stem)
    params = tuple(
        _parameter(i, p)
        for i, p in enumerate(_list_of_tables("parameters", data.get("parameters", [])))
    )
    cert = None
    if "certificate" in data:
        for key in ("parameters", "fault_family", "samples"):
            if key in data:
                raise FTCError(
                    f"{key}: a campaign with [certificate] draws its samples from the box "
                    "(certificate.inside, certificate.outside) and keeps the base's fault"
                )
        cert = _certificate(data["certificate"], Path(source).parent, base)
        params = tuple(
            ParameterSpec(
                n, Distribution("uniform", low=lo**cert.shell, high=hi**cert.shell), True
            )
            for n, (lo, hi) in cert.box.factors.items()
            if hi > lo
        )
        data = {**data, "samples": cert.inside + cert.outside}
    names = [p.name for p in params]
    for n in names:
        if names.count(n) > 1:
            raise FTCError(f"parameters: {n!r} is listed twice")
    has_grid = any(p.dist.kind == "grid" for p in params)
    has_random = any(p.dist.kind != "grid" for p in params)
    if "samples" in data:
        replicates = int(number("samples", data["samples"], positive=True, integer=True))
    elif has_random or not has_grid:
        raise FTCError("samples: missing (the number of samples to draw)")
    else:
        replicates = 1
    seed = int(number("seed", data.get("seed", 0), integer=True, nonnegative=True))
    batch = int(number("batch_size", data.get("batch_size", 64), positive=True, integer=True))
    sseed = data.get("scenario_seed", "per-sample")
    if sseed not in SCENARIO_SEEDS:
        raise FTCError(f"scenario_seed={sseed!r}: expected one of {', '.join(SCENARIO_SEEDS)}")

    families = tuple(
        _fault_family(i, f, base, notes)
        for i, f in enumerate(_list_of_tables("fault_family", data.get("fault_family", [])))
    )
    fnames = [f.name for f in families]
    for n in fnames:
        if fnames.count(n) > 1:
            raise FTCError(f"fault_family: two families are named {n!r}")

    raw_gains = data.get("gains", [base.controller.gains])
    here = Path(source).parent
    if isinstance(raw_gains, str | dict):
        raw_gains = [raw_gains]
    if not isinstance(raw_gains, list) or not raw_gains:
        raise FTCError("gains must be a non-empty array of gains names, files or tables")
    gains = tuple(_gains_set(i, g, here) for i, g in enumerate(raw_gains))
    labels = [g.label for g in gains]
    if cert is not None and len(gains) != 1:
        raise FTCError("gains: a campaign with [certificate] checks one gains set (the certified)")
    for lab in labels:
        if labels.count(lab) > 1:
            raise FTCError(f"gains: two gains sets are labelled {lab!r}; give each a 'label'")

    metric_ok = _metric_checker(cert, base)
    runs = replicates * len(gains)
    for p in params:
        runs *= len(p.dist.values) if p.dist.kind == "grid" else 1
    if runs > MAX_RUNS:
        raise FTCError(
            f"samples: {runs} runs (samples x grid points x gains sets), more than the "
            f"{MAX_RUNS} a campaign may have"
        )

    if "criteria" in data:
        if not isinstance(data["criteria"], list):
            raise FTCError("criteria must be an array of tables ([[criteria]])")
        criteria = tuple(parse_criterion(i, c) for i, c in enumerate(data["criteria"]))
        where = "criteria"
    else:
        criteria, where = base.criteria, "base criteria"
    for i, c in enumerate(criteria):
        if c.relative_to is not None:
            raise FTCError(
                f"{where}[{i}] on {c.metric} is relative_to {c.relative_to!r}: campaign criteria "
                "must be absolute (give [[criteria]] in the campaign)"
            )
        metric_ok(f"{where}[{i}].metric", c.metric)

    rec_raw = table("record", data.get("record", {}), {"worst", "metric", "samples"})
    rec_samples = rec_raw.get("samples", [])
    if not isinstance(rec_samples, list):
        raise FTCError(f"record.samples={rec_samples!r} must be an array of sample ids")
    rec = RecordSpec(
        worst=int(number("record.worst", rec_raw.get("worst", 3), integer=True)),
        metric=rec_raw.get("metric", "track_rms.theta_l"),
        samples=tuple(rec_samples),
    )
    if rec.worst < 0:
        raise FTCError(f"record.worst={rec.worst} must be >= 0")
    if not isinstance(rec.metric, str):
        raise FTCError(f"record.metric={rec.metric!r} is not a metric name")
    metric_ok("record.metric", rec.metric)

    summ = table("summary", data.get("summary", {}), {"metrics"})
    smetrics = summ.get("metrics")
    if smetrics is None:
        smetrics = list(dict.fromkeys([c.metric for c in criteria] + [rec.metric]))
    if not isinstance(smetrics, list) or not all(isinstance(m, str) for m in smetrics):
        raise FTCError("summary.metrics must be an array of metric names")
    for j, m in enumerate(smetrics):
        metric_ok(f"summary.metrics[{j}]", m)

    req = data.get("required_pass_rate", {})
    if isinstance(req, int | float) and not isinstance(req, bool):
        req = {lab: req for lab in labels}
    req = table("required_pass_rate", req, set(labels))
    for lab, v in req.items():
        if not 0 <= number(f"required_pass_rate.{lab}", v) <= 1:
            raise FTCError(f"required_pass_rate.{lab}={v!r} must lie in [0, 1]")

    camp = Campaign(
        name=name,
        source=source,
        base=base,
        replicates=replicates,
        seed=seed,
        batch_size=batch,
        scenario_seed=sseed,
        parameters=params,
        fault_families=families,
        gains=gains,
        criteria=criteria,
        record=rec,
        summary_metrics=tuple(smetrics),
        required_pass_rate={k: float(v) for k, v in req.items()},
        description=text("description", data.get("description", "")),
        certificate=cert,
    )
    for i, s in enumerate(rec.samples):
        if isinstance(s, bool) or not isinstance(s, int) or not 0 <= s < camp.n_samples:
            raise FTCError(
                f"record.samples[{i}]={s!r} is not a sample id (0 .. {camp.n_samples - 1})"
            )
    size = check(estimate_campaign(camp, workers), f"campaign {name}")
    camp.check_all_samples()
    return replace(camp, notes=(*notes, *([size] if size else [])))


def load_campaign(path: str | Path, workers: int | None = None) -> Campaign:
    """Read and validate a campaign file (every sample drawn once; nothing simulated).

    A path that does not exist but names a shipped campaign (``campaigns/robustness``,
    ``validation/campaigns/smoke.toml``) is read from the installed package. Errors name
    the file; warnings and a note on a large campaign are printed on stderr
    (:func:`ftc.sim.runsize.notify`), after every check has passed.
    """
    p = Path(path)
    if path_kind(p) == "missing":
        p = shipped(str(path)) or shipped(f"campaigns/{path}") or p
    data = read_toml(p, "campaign file")
    try:
        camp = parse_campaign(data, source=str(p), workers=workers)
    except FTCError as exc:
        raise FTCError(f"{printable(p)}: {exc}") from None
    notify(camp.notes)
    return camp


def estimate_campaign(camp: Campaign, workers: int | None = None) -> Estimate:
    """Estimate of ``ftc campaign`` on ``workers`` local processes (default: one per core),
    the re-run recorded cases included."""
    units, steps = camp.n_units, camp.base.steps
    batch = max(1, min(camp.batch_size, units))
    n_batches = -(-units // batch)
    w = max(1, min(workers or os.cpu_count() or 1, n_batches))
    gsets = len(camp.gains)
    recorded = min(
        units, gsets * min(camp.record.worst, camp.n_samples) + gsets * len(camp.record.samples)
    )
    rows = recorded_rows(steps, camp.base.record_every)
    group = min(RECORD_GROUP, recorded)
    workers_bytes = w * (WORKER_BYTES + batch * BATCH_BYTES_PER_RUN)
    memory = float(BASE_BYTES + units * SUMMARY_BYTES_PER_RUN + workers_bytes)
    timing, sensing = camp.base.timing, camp.base.sensing
    seconds = -(-n_batches // w) * run_time(steps, batch, timing, sensing)
    if recorded:  # re-run RECORD_GROUP at a time in the client, trajectories kept
        memory = max(memory, suite_memory([rows] * group, group))
        seconds += -(-recorded // RECORD_GROUP) * run_time(steps, group, timing, sensing)
        seconds += recorded * rows * ROW_SECONDS
    return Estimate(units, steps, memory, seconds)
