"""Pass criteria: ``metric <= max`` or ``metric >= min``, absolute or relative to another run.

The criteria of scenario and campaign files are parsed here (:func:`parse_criterion`) and
judged here (:func:`evaluate_criteria`) against the plain metric dictionaries the engine
reports (:mod:`ftc.sim.metrics`), which know nothing of criteria.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ftc import FTCError
from ftc.config.checks import number, table, text

__all__ = ["METRIC_OPS", "Criterion", "evaluate_criteria", "parse_criterion"]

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


def evaluate_criteria(
    criteria: tuple[Criterion, ...], metrics: dict[str, float], others: dict[str, dict]
) -> list[dict]:
    """Evaluate criteria against one run's metrics (``others``: name -> metrics of the
    other runs, for relative criteria). Returns plain dicts with threshold, value, verdict.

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
        ok = not (math.isnan(value) or math.isnan(thr)) and (
            value <= thr if c.op == "max" else value >= thr
        )
        out.append(
            {
                "metric": c.metric,
                "criterion": desc,
                "threshold": thr,
                "value": value,
                "passed": bool(ok),
                "note": c.note,
            }
        )
    return out
