"""The envelope against the saturation certificate: inside a certified region the criteria hold.

The certificate of the loop under a voltage limit (:mod:`ftc.synthesis.saturation`,
docs/saturation.md) is an invariant ellipsoid ``zeta^T P zeta <= 1`` of the error state,
solved for a limit ``V``, a reference amplitude ``R`` (``max |u(t)|``) and a constant fault
``F``, inside which the loop decays at least at the imposed rate (0.1 1/s). A point of an
envelope search is *covered* when the certificate's assumptions hold there
(:func:`ftc.suite.saturation_region.run_coverage`, the same rules as ``report.json``'s
``saturation_certificate``: a finite limit, the model-based derivative, the design plant,
at most one constant additive fault that does not end, no disturbance, no noise,
``R + F < V``), and *inside* a certified region when the region at its ``(V, R, F)`` exists
(:func:`ftc.synthesis.saturation.solve_region`, re-checked in numpy). The engine starts at
rest with the observer at the true state, so the error state at the fault's onset is the
fault step ``zeta0 = F e_f`` (``x_I = 0``; at a later onset the loop is at its equilibrium
when nothing else acts, as in :func:`ftc.suite.saturation_region.initial_error`), which
the region is solved to contain; its level ``zeta0^T P zeta0`` is reported.

One region is solved per distinct ``(V, E_aw, R, F)`` among the covered points (about 1 s
each here): a voltage-limit or fault-magnitude envelope solves one per point.

**Contradiction.** An envelope under a limit states its criteria as what the certified loop
must achieve (convergence: a bounded tracking error after a transient, no stuck alarm):
a point inside a certified region that diverged, or where a criterion fails, contradicts
the certificate; ``ftc envelope`` names it and exits 1. This is stricter than the nominal
and box checks (:mod:`ftc.envelope.certificate`, divergence only): judge a performance
criterion the certificate does not imply in an envelope without a limit, or leave it out
with ``--criteria``. Not in the paper, which has no voltage limit.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from typing import Any

import numpy as np

from ftc import FTCError
from ftc.config.scenario import Scenario
from ftc.control.gains import Gains
from ftc.suite.batch import design_model
from ftc.suite.saturation_region import anti_windup_of, reference_amplitude, run_coverage
from ftc.synthesis.saturation import DECAY, Region, SaturatedLoop, saturated_loop, solve_region

__all__ = ["check_saturation", "saturation_lines"]

#: A point's quantities, as the search keys it.
Point = tuple[float, ...]


def _why_contradiction(row: dict[str, Any], names: list[str]) -> str:
    """Why a stored row contradicts the certificate ("" when it does not)."""
    if row.get("diverged"):
        return "diverged"
    failed = [
        f"{n} fails (margin {c.get('margin')})"
        for n, c in zip(names, row.get("criteria") or [], strict=False)
        if not c.get("passed")
    ]
    if len(row.get("criteria") or []) < len(names):
        failed.append("criteria not judged")
    return "; ".join(failed)


def check_saturation(
    base: Scenario,
    gains: Gains,
    points: list[tuple[Point, Scenario, dict[str, Any]]],
    names: list[str],
) -> tuple[dict[str, Any] | None, dict[Point, str]]:
    """The saturation certificate against the evaluated points (see the module).

    Parameters
    ----------
    base
        The scenario as given (its design model).
    gains
        The gains searched.
    points
        Every evaluated point: its quantities' values, its scenario and its stored row.
    names
        The criteria, in the rows' order (``metric <= T``).

    Returns
    -------
    summary, status
        ``summary`` None when no point has a finite voltage limit with the controller on;
        else ``checked`` (points under a limit), ``covered``, ``inside``, ``not_covered``
        (reason: count), ``regions`` (one per certified ``(V, R, F)``: its decay rate, the
        link-angle error ``beta`` it contains, the points it covers and their level),
        ``outside`` (covered points without a region), ``inside_range`` (per quantity, the
        smallest and largest value inside), ``contradictions`` (``values``, ``why``),
        ``consistent``, ``solve_time_s``. ``status`` per point under a limit:
        ``"inside"``, ``"outside"`` or ``"not covered"``.
    """
    under = [
        (p, s, row)
        for p, s, row in points
        if math.isfinite(s.voltage_limit) and s.controller.enabled
    ]
    if not under:
        return None, {}
    t0 = time.perf_counter()
    model = design_model(base, gains)
    loops: dict[tuple, SaturatedLoop | str] = {}
    solved: dict[tuple, Region | str] = {}
    status: dict[Point, str] = {}
    refused: Counter[str] = Counter()
    regions: dict[tuple, dict[str, Any]] = {}
    outside: list[dict[str, Any]] = []
    bad: list[dict[str, Any]] = []
    inside_values: list[Point] = []
    for p, s, row in sorted(under, key=lambda t: t[0]):
        reason, signed, _ = run_coverage(s, gains)
        if reason:
            status[p] = "not covered"
            refused[reason] += 1
            continue
        E_aw = anti_windup_of(s, gains)
        R, F, V = reference_amplitude(s), abs(signed), s.voltage_limit
        lk = (V, E_aw.tobytes(), s.controller.observer)
        if lk not in loops:
            try:
                loops[lk] = saturated_loop(model, gains, V, E_aw, s.controller.observer)
            except FTCError as exc:
                loops[lk] = str(exc)
        key = (*lk, R, F)
        if key not in solved:
            lp = loops[lk]
            if isinstance(lp, str):
                solved[key] = lp
            elif lp.fault_enters and F > 0:
                solved[key] = "the fault enters the error system (K_f != I): only f = 0"
            else:
                reg = solve_region(lp, R, F, DECAY)
                solved[key] = reg if reg is not None else (
                    f"no region certified at |u| <= {R:g} V, |f| <= {F:g} V under {V:g} V")
        got = solved[key]
        if isinstance(got, str):
            status[p] = "outside"
            outside.append({"values": list(p), "reason": got})
            continue
        lp = loops[lk]
        assert not isinstance(lp, str)
        zeta0 = np.zeros(lp.A.shape[1])
        zeta0[lp.e_f] = signed
        level = float(got.level(zeta0))
        status[p] = "inside"
        inside_values.append(p)
        reg_entry = regions.setdefault(key, {
            "voltage_limit": V, "reference": R, "fault": F,
            "anti_windup": E_aw.ravel().tolist(), "decay_rate": got.decay_rate,
            "beta": got.beta, "points": [], "level": [],
        })  # fmt: skip
        reg_entry["points"].append(list(p))
        reg_entry["level"].append(level)
        why = _why_contradiction(row, names)
        if why:
            bad.append({"values": list(p), "why": why})
    n_q = len(under[0][0])
    span = (
        [[min(v[i] for v in inside_values), max(v[i] for v in inside_values)] for i in range(n_q)]
        if inside_values
        else None
    )
    summary = {
        "checked": len(under),
        "covered": len(under) - sum(refused.values()),
        "inside": len(inside_values),
        "not_covered": dict(refused),
        "regions": list(regions.values()),
        "outside": outside,
        "inside_range": span,
        "min_decay": DECAY,
        "contradictions": bad,
        "consistent": not bad,
        "solve_time_s": round(time.perf_counter() - t0, 3),
    }
    return summary, status


def saturation_lines(sat: dict[str, Any], quantities: list[str]) -> list[str]:
    """The printed summary of :func:`check_saturation`'s ``summary``: one line, then one
    per contradiction naming the point."""

    def at(values: list[float]) -> str:
        return ", ".join(f"{q} = {v:g}" for q, v in zip(quantities, values, strict=True))

    span = sat.get("inside_range")
    where = (
        " (" + ", ".join(f"{q} in [{lo:g}, {hi:g}]" for q, (lo, hi) in
                         zip(quantities, span, strict=True)) + ")"
        if span else ""
    )  # fmt: skip
    n_bad = len(sat["contradictions"])
    lines = [
        f"saturation certificate: {sat['covered']} of the {sat['checked']} points under a "
        f"voltage limit covered, {sat['inside']} inside a certified region{where}, "
        f"{n_bad} of them contradict it"
        + ("" if sat["consistent"] else ": CONTRADICTION with the certificate")
    ]
    lines += [f"  contradiction at {at(c['values'])}: {c['why']}" for c in sat["contradictions"]]
    return lines
