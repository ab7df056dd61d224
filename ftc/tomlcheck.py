"""Checks shared by the scenario and campaign file parsers: one-line errors naming the key."""

from __future__ import annotations

import math
from typing import Any

from ftc import FTCError


def number(where: str, v: Any, positive: bool = False, integer: bool = False) -> float:
    """A finite number (an integer with ``integer``; > 0 with ``positive``)."""
    bad = isinstance(v, bool) or not isinstance(v, int | float)
    if bad or (integer and not isinstance(v, int)):
        raise FTCError(f"{where}={v!r} is not {'an integer' if integer else 'a number'}")
    if not math.isfinite(v):
        raise FTCError(f"{where}={v!r} is not finite")
    if positive and v <= 0:
        raise FTCError(f"{where}={v!r} must be > 0")
    return v


def table(where: str, v: Any, allowed: set[str]) -> dict[str, Any]:
    """A TOML table whose keys are all in ``allowed``."""
    if not isinstance(v, dict):
        raise FTCError(f"{where} must be a table")
    for key in v:
        if key not in allowed:
            raise FTCError(f"{where}: unknown key {key!r} (allowed: {', '.join(sorted(allowed))})")
    return v


def choice(where: str, v: Any, options: tuple[str, ...]) -> str:
    """One of ``options``."""
    if v not in options:
        raise FTCError(f"{where}={v!r}: expected one of {', '.join(options)}")
    return v
