"""Signed margins of judged criteria, as a report shows them.

A criterion of ``report.json`` carries its signed margin when the writer computed it
(``margin`` absolute, ``margin_rel`` relative; a null there is an infinite margin whose
sign is the verdict's). A report without them (an older ftc) gets them computed here the
same way from ``value``, ``threshold`` and the criterion's direction: ``threshold - value``
for an upper bound (``<=``, ``op = "max"``), ``value - threshold`` for a lower bound, so the
margin is non-negative exactly when the criterion passes; relative: over ``|threshold|``.
A NaN value or threshold has both margins ``-inf``.
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["criterion_margins", "direction"]


def direction(c: dict[str, Any]) -> str:
    """``"max"`` (value <= threshold) or ``"min"`` (value >= threshold) of a judged
    criterion: its ``op`` if written, else read from its text (``"x >= 0.5"``)."""
    op = c.get("op")
    if op in ("max", "min"):
        return str(op)
    return "min" if ">=" in str(c.get("criterion", "")) else "max"


def _num(v: Any) -> float:
    return math.nan if v is None else float(v)


def criterion_margins(c: dict[str, Any]) -> tuple[float, float]:
    """``(absolute, relative)`` signed margin of a judged criterion (see the module)."""
    if "margin" in c:
        sign = math.inf if c.get("passed") else -math.inf
        m, mr = c.get("margin"), c.get("margin_rel")
        return (sign if m is None else float(m)), (sign if mr is None else float(mr))
    value, thr = _num(c.get("value")), _num(c.get("threshold"))
    if math.isnan(value) or math.isnan(thr):
        return -math.inf, -math.inf
    if value == thr:
        return 0.0, 0.0
    d = thr - value if direction(c) == "max" else value - thr
    scale = abs(thr)
    if scale == 0.0 or math.isinf(scale) or math.isinf(d):
        return d, math.copysign(math.inf, d)
    return d, d / scale
