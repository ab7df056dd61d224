"""Outputs of ``ftc validate``: trajectory tables, report.json, JUnit XML, summary table.

Every criterion carries its signed margins (:func:`ftc.config.criteria.margin`) in all
three: ``margin`` and ``margin_rel`` in report.json (an infinite margin is written as
null, like every non-finite number; its sign is then the verdict's), ``margin`` and
``margin_rel`` properties of each JUnit test case (and in a failure's message), and two
columns of the printed and Markdown tables.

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
from ftc.sim.trajectory import COLUMNS, MEASURED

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

    cols = [*COLUMNS, *(k for k in MEASURED if k in traj)]  # measured: docs/sensing.md
    table = pa.table({k: np.asarray(traj[k], dtype=float) for k in cols})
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
    """One testsuite, one testcase per (run, criterion), plus one per run for divergence.

    A criterion's testcase holds its value, threshold and signed margins as ``<properties>``
    (numbers as ``repr``; ``inf``, ``-inf``, ``nan`` spelled so), and a failure's message
    names them too.
    """
    cases: list[tuple[str, str, bool, str, dict[str, Any]]] = []
    for run in runs:
        cases.append((run["name"], "completes without divergence", not run["diverged"],
                      f"diverged at t = {run['diverged_at']} s", {}))  # fmt: skip
        for c in run["criteria"]:
            m, mr = margins_of(c)
            msg = (
                f"value {c['value']!r} vs threshold {c['threshold']!r}, "
                f"margin {format_margin(m)} ({format_margin_rel(mr)})"
            )
            props = {"value": c["value"], "threshold": c["threshold"],
                     "margin": m, "margin_rel": mr}  # fmt: skip
            cases.append((run["name"], c["criterion"], c["passed"], msg, props))
    failures = sum(1 for c in cases if not c[2])
    suite = ET.Element(
        "testsuite", name="ftc validate", tests=str(len(cases)), failures=str(failures)
    )
    for classname, name, ok, msg, props in cases:
        tc = ET.SubElement(suite, "testcase", classname=classname, name=name)
        if props:
            pe = ET.SubElement(tc, "properties")
            for k, v in props.items():
                ET.SubElement(pe, "property", name=k, value=_junit_number(v))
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


def margins_of(c: dict[str, Any]) -> tuple[float, float]:
    """The ``(margin, margin_rel)`` of a judged criterion, read back from a report or a
    campaign row: a null (an infinite margin written to JSON) is ``+inf`` when the
    criterion passed and ``-inf`` when it failed; a criterion without margins (a report
    of an older ftc) gets NaN."""
    sign = math.inf if c.get("passed") else -math.inf
    out = []
    for key in ("margin", "margin_rel"):
        v = c.get(key, math.nan)
        out.append(sign if v is None else float(v))
    return out[0], out[1]


def format_margin(v: float) -> str:
    """An absolute margin for people: signed, 4 significant digits (``+0.005921``)."""
    return "nan" if math.isnan(v) else f"{v:+.4g}"


def format_margin_rel(v: float) -> str:
    """A relative margin for people: signed percent of the threshold (``+59.2 %``)."""
    if math.isnan(v):
        return "nan"
    return f"{v:+}" if math.isinf(v) else f"{100 * v:+.1f} %"


def _junit_number(v: Any) -> str:
    return "nan" if v is None else repr(float(v))


def summary_table(runs: list[dict[str, Any]]) -> str:
    """Plain-text summary: one line per criterion, grouped by run, with the value, the
    threshold, the signed margin (absolute, and relative in percent of the threshold) and
    the verdict."""
    lines = [
        f"{'run':<34} {'criterion':<58} {'value':>11} {'threshold':>11} {'margin':>11} "
        f"{'rel':>9}  verdict"
    ]
    lines.append("-" * len(lines[0]))
    for run in runs:
        if run["diverged"]:
            lines.append(f"{run['name']:<34} {'DIVERGED at t = ' + str(run['diverged_at']):<58}")
        for c in run["criteria"] or [None]:
            if c is None:
                lines.append(f"{run['name']:<34} {'(no criteria)':<58}")
                continue
            m, mr = margins_of(c)
            lines.append(
                f"{run['name']:<34} {c['criterion']:<58} {_fmt(c['value']):>11} "
                f"{_fmt(c['threshold']):>11} {format_margin(m):>11} {format_margin_rel(mr):>9}  "
                f"{'PASS' if c['passed'] else 'FAIL'}"
            )
    return "\n".join(lines)


def markdown_summary(report: dict[str, Any]) -> str:
    """The verdict table of a report as Markdown, for a CI job summary
    (``GITHUB_STEP_SUMMARY``): one row per criterion with value, threshold, signed margins
    and verdict."""
    verdict = "PASS" if report.get("passed") else "FAIL"
    lines = [
        f"### ftc validate: {verdict}",
        "",
        "| run | criterion | value | threshold | margin | rel. margin | verdict |",
        "|---|---|---:|---:|---:|---:|---|",
    ]
    for run in report["runs"]:
        name = run["name"]
        if run["diverged"]:
            lines.append(f"| {name} | diverged at t = {run['diverged_at']} s | | | | | FAIL |")
        for c in run["criteria"]:
            ok = "PASS" if c["passed"] else "**FAIL**"
            crit = str(c["criterion"]).replace("|", "\\|")
            m, mr = margins_of(c)
            lines.append(
                f"| {name} | `{crit}` | {_fmt(c['value'])} | {_fmt(c['threshold'])} "
                f"| {format_margin(m)} | {format_margin_rel(mr)} | {ok} |"
            )
    versions = report.get("versions") or {}
    lines += ["", f"{report.get('tool', 'ftc')}, mujoco {versions.get('mujoco', '?')}"]
    return "\n".join(lines) + "\n"


def _fmt(v: Any) -> str:
    return "nan" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.4g}"
