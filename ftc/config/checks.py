"""Checks shared by the scenario and campaign file parsers: one-line errors naming the key."""

from __future__ import annotations

import math
import sys
from typing import Any

from ftc import FTCError


def number(
    where: str, v: Any, positive: bool = False, integer: bool = False, nonnegative: bool = False
) -> float:
    """A finite number (an integer with ``integer``; > 0 with ``positive``, >= 0 with
    ``nonnegative``). Booleans are not numbers, and subnormal floats (``0 < |v| <
    2.2e-308``), which no quantity of a run can mean, are refused."""
    bad = isinstance(v, bool) or not isinstance(v, int | float)
    if bad or (integer and not isinstance(v, int)):
        raise FTCError(f"{where}={v!r} is not {'an integer' if integer else 'a number'}")
    if not math.isfinite(v):
        raise FTCError(f"{where}={v!r} is not finite")
    if isinstance(v, float) and v != 0 and abs(v) < sys.float_info.min:
        raise FTCError(f"{where}={v!r} is subnormal (below {sys.float_info.min:.3g} in magnitude)")
    if positive and v <= 0:
        raise FTCError(f"{where}={v!r} must be > 0")
    if nonnegative and v < 0:
        raise FTCError(f"{where}={v!r} must be >= 0")
    return v


def text(where: str, v: Any) -> str:
    """A string (descriptions, notes)."""
    if not isinstance(v, str):
        raise FTCError(f"{where}={v!r} must be a string")
    return v


def table(where: str, v: Any, allowed: set[str]) -> dict[str, Any]:
    """A TOML table whose keys are all in ``allowed`` (``where`` empty: the top level)."""
    if not isinstance(v, dict):
        raise FTCError(f"{where or 'the top level'} must be a table")
    for key in v:
        if key not in allowed:
            at = f"{where}: " if where else ""
            raise FTCError(f"{at}unknown key {key!r} (allowed: {', '.join(sorted(allowed))})")
    return v


def choice(where: str, v: Any, options: tuple[str, ...]) -> str:
    """One of ``options``."""
    if v not in options:
        raise FTCError(f"{where}={v!r}: expected one of {', '.join(options)}")
    return v
