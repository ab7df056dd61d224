"""Pass criteria: ``metric <= max`` or ``metric >= min``, absolute or relative to another run.

The criteria of scenario and campaign files are parsed here (:func:`parse_criterion`) and
judged here (:func:`evaluate_criteria`) against the plain metric dictionaries the engine
reports (:mod:`ftc.sim.metrics`), which know nothing of criteria. Every judged criterion
carries its signed margin (:func:`margin`): how far the value is from its threshold,
non-negative exactly when the criterion passes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ftc import FTCError
from ftc.config.checks import number, table, text

__all__ = ["METRIC_OPS", "Criterion", "evaluate_criteria", "margin", "parse_criterion", "passes"]

#: The two kinds of threshold a criterion can have.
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


def parse_criterion(i: int, raw: Any) -> Criterion:
    """Criterion ``criteria[i]`` of a scenario or campaign file (keys checked, one line
    naming the key on an error)."""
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
    note = text(f"{where}.note", c.get("note", ""))
    if rel is None:
        thr = float(number(f"{where}.{op}", c[op]))
        return Criterion(c["metric"], op, threshold=thr, note=note)
    factor = float(number(f"{where}.{op}", c[op], positive=True))
    return Criterion(c["metric"], op, relative_to=rel, factor=factor, note=note)


def passes(op: str, value: float, threshold: float) -> bool:
    """The verdict of ``value <= threshold`` (``op == "max"``) or ``value >= threshold``
    (``"min"``); a NaN value or threshold fails."""
    if math.isnan(value) or math.isnan(threshold):
        return False
    return value <= threshold if op == "max" else value >= threshold


def margin(op: str, value: float, threshold: float) -> tuple[float, float]:
    """Signed margin of a criterion: ``(absolute, relative)``, >= 0 exactly when it passes.

    Absolute: ``threshold - value`` for ``max`` (``value <= threshold``), ``value -
    threshold`` for ``min``; relative: the absolute margin over ``|threshold|``. A relative
    criterion (``max = 0.1`` with ``relative_to``) has the threshold ``factor x`` the other
    run's metric and the same margins. Zero on the threshold itself (the inequality is not
    strict, so that is a pass).

    Non-finite cases: a NaN value or threshold (an undefined metric, a missing metric or
    reference run, a diverged run) fails with both margins ``-inf``, as far from passing as
    it gets; an infinite value or threshold gives the infinite difference it implies
    (``0`` when both are the same infinity). Where ``|threshold|`` is zero or infinite the
    relative margin has no finite scale and is ``+inf``, ``-inf`` or ``0`` by the sign of
    the absolute margin.
    """
    if math.isnan(value) or math.isnan(threshold):
        return -math.inf, -math.inf
    if value == threshold:
        return 0.0, 0.0
    d = threshold - value if op == "max" else value - threshold
    scale = abs(threshold)
    if scale == 0.0 or math.isinf(scale) or math.isinf(d):
        return d, math.copysign(math.inf, d)
    return d, d / scale


def evaluate_criteria(
    criteria: tuple[Criterion, ...], metrics: dict[str, float], others: dict[str, dict]
) -> list[dict]:
    """Evaluate criteria against one run's metrics (``others``: name -> metrics of the
    other runs, for relative criteria). Returns plain dicts with threshold, value, verdict
    and the signed margins (:func:`margin`: ``margin`` absolute, ``margin_rel`` relative).

    A missing metric or reference run, or a NaN value, fails the criterion.
    """
    out = []
    for c in criteria:
        value = metrics.get(c.metric, math.nan)
        if c.relative_to is None:
            if c.threshold is None:
                raise ValueError(f"criterion on {c.metric}: no threshold and no relative_to")
            thr = c.threshold
            desc = f"{c.metric} {'<=' if c.op == 'max' else '>='} {thr:g}"
        else:
            ref = others.get(c.relative_to, {}).get(c.metric, math.nan)
            thr = c.factor * ref
            desc = (
                f"{c.metric} {'<=' if c.op == 'max' else '>='} {c.factor:g} x "
                f"{c.metric}[{c.relative_to}]"
            )
        ok = passes(c.op, value, thr)
        m_abs, m_rel = margin(c.op, value, thr)
        out.append(
            {
                "metric": c.metric,
                "criterion": desc,
                "threshold": thr,
                "value": value,
                "passed": bool(ok),
                "margin": m_abs,
                "margin_rel": m_rel,
                "note": c.note,
            }
        )
    return out
