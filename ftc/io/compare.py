"""Two ``ftc validate`` reports compared: which metrics, verdicts and trajectories moved.

For "did my change alter the results?" in CI: every run of the baseline is looked up by name
in the report; every metric of a run is compared as ``|a - b| <= atol + rtol |b|`` (``b``
the baseline's value; NaN and null equal each other and nothing else); a run's verdict
(``passed``) and its divergence are compared exactly. Runs or metrics present on one side
only are reported as such; a metric only in the report is an addition (a new metric name)
and does not make the reports differ, one only in the baseline does. The default tolerances
are zero: bit-identical metrics, which is what a refactoring must give. Criteria and their
margins are not compared: they are functions of the metrics and thresholds.

Trajectories (:func:`compare_trajectories`): where both reports name a run's Parquet table
(``files.trajectory``) and both tables are beside their report.json, every column the two
share is compared row by row with the same tolerance (NaN equal to NaN, an infinity only to
itself). Per run and column that differs: the largest absolute difference, the time (the
baseline's ``t``) of the first row beyond the tolerance, and how many rows are. A table with
another number of rows, or a column of the baseline missing, differs too (the common rows
are still compared); a column only in the report is an addition, like a new metric. A
run whose table is missing on either side is listed as not compared, which is not a
difference: reports written with ``--no-recordings`` keep their tables, but a copied
report.json may travel alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ftc import FTCError
from ftc.files.names import printable
from ftc.files.reading import read_json

__all__ = [
    "ColumnMoved",
    "Comparison",
    "Moved",
    "column_difference",
    "compare_reports",
    "compare_trajectories",
    "load_report",
]


@dataclass(frozen=True)
class Moved:
    """One value that differs beyond the tolerance: run, key, report value, baseline value."""

    run: str
    key: str
    value: Any
    baseline: Any


@dataclass(frozen=True)
class ColumnMoved:
    """One trajectory column of one run beyond the tolerance: the largest absolute
    difference, the time of the first row beyond it, and how many of the rows are."""

    run: str
    column: str
    max_abs: float
    first_t: float
    beyond: int
    rows: int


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
    #: Trajectory tables compared, columns beyond the tolerance, tables of another shape
    #: (run, what differs), runs whose tables were not compared (run, why).
    tables: int = 0
    columns: list[ColumnMoved] = field(default_factory=list)
    shapes: list[tuple[str, str]] = field(default_factory=list)
    #: Columns only in the report's tables (run, column): additions, not differences.
    columns_only_in_report: list[tuple[str, str]] = field(default_factory=list)
    not_compared: list[tuple[str, str]] = field(default_factory=list)

    @property
    def same(self) -> bool:
        """True when nothing moved, no verdict changed, both hold the same runs, the report
        every metric of the baseline (new metrics are additions) and every trajectory
        compared agrees (tables not compared do not count)."""
        return not (
            self.moved
            or self.verdicts
            or self.runs_only_in_report
            or self.runs_only_in_baseline
            or self.metrics_only_in_baseline
            or self.columns
            or self.shapes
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


def column_difference(
    a: np.ndarray, b: np.ndarray, rtol: float, atol: float
) -> tuple[np.ndarray, np.ndarray]:
    """``|a - b|`` row by row (0 where both are NaN or the same infinity, inf where only
    one is NaN) and where it is beyond ``atol + rtol |b|`` (any infinite difference is)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    with np.errstate(invalid="ignore"):
        diff = np.where(a == b, 0.0, np.abs(a - b))
    both_nan = np.isnan(a) & np.isnan(b)
    diff = np.where(both_nan, 0.0, np.where(np.isnan(diff), math.inf, diff))
    with np.errstate(invalid="ignore"):
        beyond = (diff > atol + rtol * np.abs(b)) | np.isinf(diff)
    return diff, beyond


def _table_of(directory: Path, run: dict[str, Any]) -> Path | None:
    """The run's trajectory table beside its report, or None when it names none."""
    files = run.get("files")
    name = files.get("trajectory") if isinstance(files, dict) else None
    if name is None:
        return None
    if not isinstance(name, str) or name in ("", ".", "..") or Path(name).name != name:
        raise FTCError(
            f"run {printable(run['name'])}: files.trajectory={printable(repr(name))} is not a "
            "file name beside the report"
        )
    return directory / name


def _read_table(path: Path) -> dict[str, np.ndarray]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ftc.files.reading import regular_file

    regular_file(path, "trajectory table")
    try:
        t = pq.read_table(path)
        return {k: t.column(k).to_numpy().astype(float) for k in t.column_names}
    except (pa.ArrowException, OSError, ValueError, TypeError) as exc:
        msg = " ".join(str(exc).split())
        raise FTCError(f"{printable(path)} is not a trajectory table: {msg}") from None


def compare_trajectories(
    report: dict[str, dict[str, Any]],
    baseline: dict[str, dict[str, Any]],
    report_dir: str | Path,
    baseline_dir: str | Path,
    rtol: float = 0.0,
    atol: float = 0.0,
    out: Comparison | None = None,
) -> Comparison:
    """Compare the trajectory tables of the runs both reports hold (see the module
    docstring), adding to ``out`` (a new :class:`Comparison` by default)."""
    out = out if out is not None else Comparison()
    for name in sorted(set(report) & set(baseline)):
        path_a = _table_of(Path(report_dir), report[name])
        path_b = _table_of(Path(baseline_dir), baseline[name])
        missing = [
            f"no {'table named' if p is None else printable(p.name)} beside the {side}"
            for p, side in ((path_a, "report"), (path_b, "baseline"))
            if p is None or not p.exists()
        ]
        if missing or path_a is None or path_b is None:
            out.not_compared.append((name, ", ".join(missing)))
            continue
        ta, tb = _read_table(path_a), _read_table(path_b)
        out.tables += 1
        na, nb = len(next(iter(ta.values()), [])), len(next(iter(tb.values()), []))
        if na != nb:
            out.shapes.append((name, f"{na} rows, the baseline {nb}"))
        only_a, only_b = sorted(set(ta) - set(tb)), sorted(set(tb) - set(ta))
        out.columns_only_in_report += [(name, col) for col in only_a]
        if only_b:
            out.shapes.append((name, f"columns only in the baseline: {', '.join(only_b)}"))
        n = min(na, nb)
        t = tb["t"][:n] if "t" in tb else np.arange(n, dtype=float)
        for col in [c for c in tb if c in ta]:
            diff, beyond = column_difference(ta[col][:n], tb[col][:n], rtol, atol)
            if beyond.any():
                first = int(np.argmax(beyond))
                worst, count = float(diff.max()), int(beyond.sum())
                out.columns.append(ColumnMoved(name, col, worst, float(t[first]), count, n))
    return out
