"""Outputs of ``ftc validate``: trajectory tables, report.json, JUnit XML, summary table.

Every file is written to a temporary name in its directory, flushed to disk, checked and
renamed when complete (:mod:`ftc.files.atomic`), so neither an interrupted nor a failed write
(e.g. a full disk) leaves a half-written file under its final name.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

from ftc.files.atomic import atomic_write, check_parquet, write_json_atomic
from ftc.sim.trajectory import COLUMNS

#: How trajectory tables are encoded: every column float64 as BYTE_STREAM_SPLIT (the
#: bytes of each significance grouped, which zstd compresses far better than whole
#: doubles), no dictionary (a float column's dictionary fills up and falls back, costing
#: its size once more), zstd level 3. Lossless: read back bit for bit. Measured on the
#: paper suite (60,000 rows x 23 columns): 11.2 MB per table with zstd alone, 6.9 MB so.
PARQUET_OPTIONS: dict[str, Any] = {
    "compression": "zstd",
    "compression_level": 3,
    "use_dictionary": False,
    "use_byte_stream_split": True,
}


def write_trajectory(path: Path, traj: dict[str, np.ndarray]) -> None:
    """Write a run's trajectory table as Parquet (one row per control step, float64,
    encoded as :data:`PARQUET_OPTIONS` says)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table({k: np.asarray(traj[k], dtype=float) for k in COLUMNS})
    atomic_write(
        path,
        lambda tmp: pq.write_table(table, tmp, **PARQUET_OPTIONS),
        verify=check_parquet(table.num_rows),
    )


def read_trajectory(path: Path) -> dict[str, np.ndarray]:
    """Read a trajectory table written by :func:`write_trajectory`."""
    import pyarrow.parquet as pq

    t = pq.read_table(path)
    return {k: t.column(k).to_numpy() for k in t.column_names}


def json_safe(v: Any) -> Any:
    """JSON-safe copy of a value: NaN and inf become None (JSON has neither).

    Dicts, lists and tuples are copied recursively (tuples become lists) and numpy scalars
    become Python numbers; anything else is returned as it is. Used for ``report.json`` and
    for the campaign's manifest and result rows (:mod:`ftc.campaign.store`).
    """
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: json_safe(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [json_safe(x) for x in v]
    if isinstance(v, np.floating | np.integer):
        return json_safe(v.item())
    return v


def write_report(path: Path, report: dict[str, Any]) -> None:
    write_json_atomic(path, json_safe(report))


def write_junit(path: Path, runs: list[dict[str, Any]]) -> None:
    """One testsuite, one testcase per (run, criterion), plus one per run for divergence."""
    cases = []
    for run in runs:
        cases.append((run["name"], "completes without divergence", not run["diverged"],
                      f"diverged at t = {run['diverged_at']} s"))  # fmt: skip
        for c in run["criteria"]:
            cases.append((run["name"], c["criterion"], c["passed"],
                          f"value {c['value']!r} vs threshold {c['threshold']!r}"))  # fmt: skip
    failures = sum(1 for c in cases if not c[2])
    suite = ET.Element(
        "testsuite", name="ftc validate", tests=str(len(cases)), failures=str(failures)
    )
    for classname, name, ok, msg in cases:
        tc = ET.SubElement(suite, "testcase", classname=classname, name=name)
        if not ok:
            ET.SubElement(tc, "failure", message=msg).text = msg
    root = ET.Element("testsuites")
    root.append(suite)
    tree = ET.ElementTree(root)
    atomic_write(
        path,
        lambda tmp: tree.write(tmp, encoding="utf-8", xml_declaration=True),
        verify=ET.parse,
    )


def summary_table(runs: list[dict[str, Any]]) -> str:
    """Plain-text summary: one line per criterion, grouped by run."""
    lines = [f"{'run':<34} {'criterion':<58} {'value':>11} {'threshold':>11}  verdict"]
    lines.append("-" * len(lines[0]))
    for run in runs:
        if run["diverged"]:
            lines.append(f"{run['name']:<34} {'DIVERGED at t = ' + str(run['diverged_at']):<58}")
        for c in run["criteria"] or [None]:
            if c is None:
                lines.append(f"{run['name']:<34} {'(no criteria)':<58}")
                continue
            lines.append(
                f"{run['name']:<34} {c['criterion']:<58} {_fmt(c['value']):>11} "
                f"{_fmt(c['threshold']):>11}  {'PASS' if c['passed'] else 'FAIL'}"
            )
    return "\n".join(lines)


def markdown_summary(report: dict[str, Any]) -> str:
    """The verdict table of a report as Markdown, for a CI job summary
    (``GITHUB_STEP_SUMMARY``): one row per criterion with value, threshold and verdict."""
    verdict = "PASS" if report.get("passed") else "FAIL"
    lines = [
        f"### ftc validate: {verdict}",
        "",
        "| run | criterion | value | threshold | verdict |",
        "|---|---|---:|---:|---|",
    ]
    for run in report["runs"]:
        name = run["name"]
        if run["diverged"]:
            lines.append(f"| {name} | diverged at t = {run['diverged_at']} s | | | FAIL |")
        for c in run["criteria"]:
            ok = "PASS" if c["passed"] else "**FAIL**"
            crit = str(c["criterion"]).replace("|", "\\|")
            lines.append(
                f"| {name} | `{crit}` | {_fmt(c['value'])} | {_fmt(c['threshold'])} | {ok} |"
            )
    versions = report.get("versions") or {}
    lines += ["", f"{report.get('tool', 'ftc')}, mujoco {versions.get('mujoco', '?')}"]
    return "\n".join(lines) + "\n"


def _fmt(v: Any) -> str:
    return "nan" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.4g}"
