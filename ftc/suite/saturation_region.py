"""Whether a validation run starts inside the certified region of the saturated loop.

For every run with a finite ``[actuator] voltage_limit`` and the controller on,
:func:`attach_certificates` adds to its report entry a block ``saturation_certificate``
(beside the metrics, not a metric; schema in ``docs/saturation.md``, "Validation runs"):
whether the certificate of :func:`ftc.synthesis.saturation.certify_saturation` covers the
run at all (``covered``, with the ``reason`` when not), and, when it does, whether the run's
error state ``zeta = (e_t, x_I, e_s, e_f)`` at the start (or at the constant fault's onset)
lies in the certified ellipsoid ``zeta^T P zeta <= 1`` with the fault no larger than the
certified largest fault and the reference amplitude within the certified one (``inside``).

The certificate is computed once per distinct (gains, voltage limit, anti-windup gain,
reference amplitude, fault) and shared by the runs with that key. Not in the paper, which
has no voltage limit; what the certificate assumes is listed in ``docs/saturation.md``.
"""

from __future__ import annotations

import json
import math
import time
from typing import Any

import numpy as np

from ftc import FTCError
from ftc.config.scenario import Scenario
from ftc.control.gains import Gains
from ftc.sim.trajectory import STATE
from ftc.suite.batch import RunResult
from ftc.synthesis.saturation import (
    SaturationCertificate,
    certify_saturation,
    default_anti_windup,
)

__all__ = [
    "anti_windup_of",
    "attach_certificates",
    "coverage",
    "format_certificates",
    "reference_amplitude",
    "run_coverage",
]

#: Additive fault kinds that are constant over their window.
CONSTANT = ("step", "bias")


def reference_amplitude(s: Scenario) -> float:
    """``max_t |u(t)|`` of the scenario's nominal input [V] (the certificate's ``R``)."""
    inp = s.input
    if inp.type == "sinusoid":
        return abs(inp.offset) + abs(inp.amplitude)
    if inp.type == "step":
        return max(abs(inp.offset), abs(inp.offset + inp.amplitude))
    return 0.0


def coverage(s: Scenario) -> tuple[str, float, float]:
    """Why the certificate does not cover a scenario (``""`` when it does), the constant
    fault ``f`` [V] (signed) and its onset [s] (0 without a fault)."""
    c = s.controller
    if c.derivative != "model":
        return f"derivative {c.derivative!r}: the certificate is for the model-based one", 0, 0
    if s.params != s.design_params:
        return "the plant differs from the design model the certificate is solved on", 0, 0
    faults = [f for f in s.faults if not (f.type in CONSTANT and f.get("value") == 0.0)]
    kinds = {f.type for f in faults}
    if "stuck" in kinds:
        return "a stuck actuator is not covered (the single input is lost)", 0, 0
    if "loss" in kinds:
        return ("a loss of effectiveness (a multiplicative fault) is not covered, only a "
                "constant additive one"), 0, 0  # fmt: skip
    if kinds - set(CONSTANT):
        which = ", ".join(sorted(kinds - set(CONSTANT)))
        return f"a time-varying fault ({which}) is not covered, only a constant additive one", 0, 0
    if len(faults) > 1:
        return "more than one fault component (a time-varying sum) is not covered", 0, 0
    if s.disturbance.type != "none" and s.disturbance.std > 0:
        return (f"a disturbance (std {s.disturbance.std:g}) acts; the certificate assumes "
                "none"), 0, 0  # fmt: skip
    if any(v > 0 for v in s.noise_std):
        return "measurement noise; the certificate assumes none", 0, 0
    if not faults:
        return "", 0.0, 0.0
    f = faults[0]
    if f.end < s.duration:
        return "a fault that ends (a second step) is not covered", 0, 0
    return "", f.get("value"), f.start


def run_coverage(s: Scenario, gains: Gains) -> tuple[str, float, float]:
    """:func:`coverage` with the gains and the limit: also refused are gains on the printed
    model, ``|u| + |f|`` reaching the limit (no unsaturated equilibrium) and a fault with the
    printed observer (it enters the error system)."""
    reason, signed, onset = coverage(s)
    fault, ref = abs(signed), reference_amplitude(s)
    if not reason and gains.settings.get("model") == "printed":
        reason = "gains on the paper's printed model: the certificate needs the plant's"
    if not reason and ref + fault >= s.voltage_limit:
        reason = (f"|u| <= {ref:g} V plus |f| = {fault:g} V reach the {s.voltage_limit:g} V"
                  " limit: no unsaturated equilibrium")  # fmt: skip
    if not reason and s.controller.observer != "corrected" and fault > 0:
        reason = "the printed observer: the fault enters the error system, only f = 0"
    return reason, signed, onset


def anti_windup_of(s: Scenario, gains: Gains) -> np.ndarray:
    """The ``E_aw`` the certificate is solved with: the gains' (or the default rule's) for
    ``back_calculation``; zero for ``none``, which runs the paper's law (``psi_1 = 0``
    satisfies its sector condition, ``E_aw`` unused)."""
    E_aw = default_anti_windup(gains)
    return E_aw if s.anti_windup == "back_calculation" else np.zeros_like(E_aw)


def initial_error(
    r: RunResult, state_order: tuple[str, ...], onset: float, fault: float
) -> tuple[np.ndarray, float]:
    """The error state ``zeta`` at the fault's onset (row 0 when the fault is there from
    the start), from the recorded trajectory: ``e_t = x_r - x``, ``e_s = x - xhat``,
    ``e_f = f - fhat``; ``x_I`` is not recorded and taken as 0 (exact at t = 0; at a later
    onset the loop is at its equilibrium before the step when nothing else acts)."""
    tr = r.recorded_trajectory()
    k = int(np.searchsorted(tr["t"], onset - 1e-12))
    zeta = np.zeros(len(state_order))
    for i, name in enumerate(state_order):
        kind, _, s = name.partition(":")
        if kind == "e_t" and s in STATE:
            zeta[i] = tr[f"ref_{s}"][k] - tr[s][k]
        elif kind == "e_s" and s in STATE:
            zeta[i] = tr[s][k] - tr[f"est_{s}"][k]
        elif kind == "e_f":
            zeta[i] = fault - tr["fhat"][k]
    return zeta, float(tr["t"][k])


def _block(cert: SaturationCertificate | None, r: RunResult, signed: float, onset: float,
           ref: float, reason: str) -> dict[str, Any]:
    fault = abs(signed)
    base: dict[str, Any] = {
        "covered": cert is not None, "inside": None, "reason": reason, "level": None,
        "largest_fault": None, "largest_reference": None, "decay": None,
        "reference": ref, "fault": fault, "onset": onset, "voltage_limit": r.scenario.voltage_limit,
    }  # fmt: skip
    if cert is None:
        return base
    lp = cert.loop
    base.update(
        largest_fault=cert.max_fault, largest_reference=cert.max_reference,
        anti_windup=lp.E_aw.tolist(), state_order=list(lp.system.state_order),
    )  # fmt: skip
    reg = cert.region
    zeta, t0 = initial_error(r, lp.system.state_order, onset, signed)
    base.update(zeta0=zeta.tolist(), zeta0_time=t0)
    if reg is None:
        base.update(inside=False, reason=f"no region certified at |u| <= {ref:g} V, "
                    f"|f| <= {fault:g} V under {lp.limit:g} V")  # fmt: skip
        return base
    level = float(reg.level(zeta))
    base.update(level=level, decay=reg.decay_rate, P=reg.P.tolist())
    why = []
    if level > 1.0:
        why.append(f"zeta(0)^T P zeta(0) = {level:.4g} > 1")
    if fault > cert.max_fault:
        why.append(f"|f| = {fault:g} V above the certified {cert.max_fault:.4g} V")
    if ref > cert.max_reference:
        why.append(f"|u| <= {ref:g} V above the certified {cert.max_reference:.4g} V")
    base["inside"] = not why
    base["reason"] = "; ".join(why) if why else (
        f"zeta(0)^T P zeta(0) = {level:.4g} <= 1, |f| = {fault:g} <= {cert.max_fault:.4g} V, "
        f"|u| <= {ref:g} <= {cert.max_reference:.4g} V")  # fmt: skip
    return base


def attach_certificates(results: list[RunResult], runs: list[dict[str, Any]]) -> float:
    """Add ``saturation_certificate`` to every report entry of a run with a finite voltage
    limit and the controller on (see the module docstring); returns the seconds spent."""
    t0 = time.perf_counter()
    cache: dict[tuple, SaturationCertificate | str] = {}
    for r, entry in zip(results, runs, strict=True):
        s = r.scenario
        if not (math.isfinite(s.voltage_limit) and s.controller.enabled):
            continue
        reason, signed, onset = run_coverage(s, r.gains)
        fault, ref = abs(signed), reference_amplitude(s)
        if reason:
            entry["saturation_certificate"] = _block(None, r, signed, onset, ref, reason)
            continue
        g = r.gains
        E_aw = anti_windup_of(s, g)
        key = (json.dumps(Gains.to_json(g), sort_keys=True, default=str), s.voltage_limit,
               E_aw.tobytes(), ref, fault, s.controller.observer)  # fmt: skip
        if key not in cache:
            try:
                cache[key] = certify_saturation(
                    r.design_model, g, s.voltage_limit, ref, fault, E_aw, s.controller.observer
                )
            except FTCError as exc:  # e.g. gains whose error system the fault enters
                cache[key] = str(exc)
        got = cache[key]
        if isinstance(got, str):
            entry["saturation_certificate"] = _block(None, r, signed, onset, ref, got)
        else:
            entry["saturation_certificate"] = _block(got, r, signed, onset, ref, "")
    return time.perf_counter() - t0


def format_certificates(runs: list[dict[str, Any]]) -> str:
    """One line per run that has a ``saturation_certificate`` block ("" when none)."""
    lines = []
    for run in runs:
        b = run.get("saturation_certificate")
        if b is None:
            continue
        if not b["covered"]:
            what = "not covered"
        else:
            what = "inside" if b["inside"] else "outside"
        lines.append(f"  {run['name']}: {what}: {b['reason']}")
    if not lines:
        return ""
    return "\n\nsaturation certificate (docs/saturation.md):\n" + "\n".join(lines)
