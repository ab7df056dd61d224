"""Two ``ftc validate`` reports compared: which metrics and verdicts moved, within tolerances.

For "did my change alter the results?" in CI: every run of the baseline is looked up by
name in the report; every metric of a run is compared as ``|a - b| <= atol + rtol |b|``
(``b`` the baseline's value; NaN and null equal each other and nothing else); a run's
verdict (``passed``) and its divergence are compared exactly. Runs or metrics present on
one side only are reported as such. The default tolerances are zero: bit-identical
metrics, which is what a refactoring must give.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ftc import FTCError
from ftc.files.names import printable
from ftc.files.reading import read_json

__all__ = ["Comparison", "Moved", "compare_reports", "load_report"]


@dataclass(frozen=True)
class Moved:
    """One value that differs beyond the tolerance: run, key, report value, baseline value."""

    run: str
    key: str
    value: Any
    baseline: Any


@dataclass
class Comparison:
    """What moved between a report and its baseline (plain lists, empty when nothing)."""

    compared: int = 0
    moved: list[Moved] = field(default_factory=list)
    verdicts: list[Moved] = field(default_factory=list)
    runs_only_in_report: list[str] = field(default_factory=list)
    runs_only_in_baseline: list[str] = field(default_factory=list)
    metrics_only_in_report: list[tuple[str, str]] = field(default_factory=list)
    metrics_only_in_baseline: list[tuple[str, str]] = field(default_factory=list)

    @property
    def same(self) -> bool:
        """True when nothing moved, no verdict changed and both hold the same runs/metrics."""
        return not (
            self.moved
            or self.verdicts
            or self.runs_only_in_report
            or self.runs_only_in_baseline
            or self.metrics_only_in_report
            or self.metrics_only_in_baseline
        )


def load_report(path: str | Path) -> dict[str, dict[str, Any]]:
    """The runs of a report.json by name (each with ``metrics``), checked for their shape."""
    p = Path(path)
    data = read_json(p, "report")
    runs = data.get("runs") if isinstance(data, dict) else None
    if not isinstance(runs, list) or not all(_is_run(r) for r in runs):
        raise FTCError(f"{printable(p)} is not an ftc validate report (no runs with metrics)")
    return {r["name"]: r for r in runs}


def _is_run(r: Any) -> bool:
    return (
        isinstance(r, dict)
        and isinstance(r.get("name"), str)
        and isinstance(r.get("metrics"), dict)
    )


def _number(v: Any) -> float | None:
    """A metric value as a float (null and NaN as NaN), or None when it is not a number."""
    if v is None:
        return math.nan
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    return float(v)


def _close(a: Any, b: Any, rtol: float, atol: float) -> bool:
    x, y = _number(a), _number(b)
    if x is None or y is None:
        return bool(a == b)
    if math.isnan(x) or math.isnan(y):
        return math.isnan(x) and math.isnan(y)
    if math.isinf(x) or math.isinf(y):
        return x == y
    return abs(x - y) <= atol + rtol * abs(y)


def compare_reports(
    report: dict[str, dict[str, Any]],
    baseline: dict[str, dict[str, Any]],
    rtol: float = 0.0,
    atol: float = 0.0,
) -> Comparison:
    """Compare the runs of ``report`` with those of ``baseline`` (see the module docstring)."""
    out = Comparison()
    out.runs_only_in_report = sorted(set(report) - set(baseline))
    out.runs_only_in_baseline = sorted(set(baseline) - set(report))
    for name in sorted(set(report) & set(baseline)):
        a, b = report[name], baseline[name]
        ma, mb = a["metrics"], b["metrics"]
        out.metrics_only_in_report += [(name, k) for k in sorted(set(ma) - set(mb))]
        out.metrics_only_in_baseline += [(name, k) for k in sorted(set(mb) - set(ma))]
        for key in sorted(set(ma) & set(mb)):
            out.compared += 1
            if not _close(ma[key], mb[key], rtol, atol):
                out.moved.append(Moved(name, key, ma[key], mb[key]))
        for key in ("passed", "diverged"):
            if a.get(key) != b.get(key):
                out.verdicts.append(Moved(name, key, a.get(key), b.get(key)))
    return out
