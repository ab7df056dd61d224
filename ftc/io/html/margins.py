"""Signed margins of judged criteria, as a report shows them.

A criterion of ``report.json`` carries its signed margin when the writer computed it
(``margin`` absolute, ``margin_rel`` relative; a null there is an infinite margin whose
sign is the verdict's). A report without them (an older ftc) gets them computed from ``value``,
``threshold`` and the criterion's direction by the same function that writes them
(:func:`ftc.config.criteria.margin`).
"""

from __future__ import annotations

import math
from typing import Any

from ftc.config.criteria import margin
from ftc.io.report import margins_of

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
    """``(absolute, relative)`` signed margin of a judged criterion: read back as written
    (:func:`ftc.io.report.margins_of`), or for a report without them computed from its
    value and threshold by :func:`ftc.config.criteria.margin`, the function that writes
    them."""
    if "margin" in c:
        return margins_of(c)
    return margin(direction(c), _num(c.get("value")), _num(c.get("threshold")))
