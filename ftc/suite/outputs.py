"""What a validation writes: per-run tables and recordings, report.json, JUnit XML, figures.

One recording path serves ``ftc validate`` and a campaign's worst cases:
:func:`write_run_files` writes a run's trajectory table and Rerun recording with the
mismatch statistics of :func:`ftc.suite.validate.run_mismatch` (which knows to skip them
for a decimated trajectory). :func:`write_validation` writes a whole suite's outputs into
a directory claimed by :func:`ftc.files.outdir.claim` (owner from
:func:`validation_owner`).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from ftc import FTCError, OutputError
from ftc.config.scenario import Scenario
from ftc.files.names import safe_join
from ftc.files.outdir import (
    VALIDATE_FILES,
    VALIDATE_PATTERNS,
    Owner,
    validation_id,
    validation_label,
)
from ftc.io.recording import viewing_every, write_recording
from ftc.io.report import markdown_summary, write_junit, write_report, write_trajectory
from ftc.model.params import Params
from ftc.provenance import stamp, viewer_requirement
from ftc.suite.batch import RunResult
from ftc.suite.validate import design_reference, events_of

__all__ = [
    "append_ci_summary",
    "check_writable",
    "recording_meta",
    "report_header",
    "validation_owner",
    "write_run_files",
    "write_validation",
]


def check_writable(out: Path) -> None:
    """Fail before any simulation when the output directory cannot be written (exit 4),
    or names a file that is not a directory (bad input, exit 2)."""
    if out.exists() and not out.is_dir():
        raise FTCError(f"--out {out} exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".ftc-write-probe"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise OutputError(f"--out {out}: cannot write there ({exc.strerror or exc})") from None


def validation_owner(scenarios: list[Scenario], recordings: bool) -> Owner:
    """What a validation of ``scenarios`` writes into its output directory
    (:func:`ftc.files.outdir.claim`): one run is identified by its scenario names."""
    names = [s.name for s in scenarios]
    exts = (".parquet", ".rrd") if recordings else (".parquet",)
    files = (*VALIDATE_FILES, *(f"{n}{e}" for n in names for e in exts))
    return Owner(
        "validate", validation_id(names), validation_label(names), files, VALIDATE_PATTERNS
    )


def recording_meta(
    r: RunResult, summary: dict[str, Any], info: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Metadata for :func:`ftc.io.recording.write_recording` of one run.

    ``info`` adds lines to the run's information panel (a campaign's sample and gains set).
    """
    s = r.scenario
    ref = design_reference(r)
    return {
        "scenario": s.name,
        "dt": s.dt * s.record_every,
        "params": s.params,
        "design_params": ref if isinstance(ref, Params) else None,
        "R": r.design_model.R[0],
        "events": events_of(r),
        "derive_sector_events": False,
        "fault_windows": [(a, b, f.type) for f in s.faults for a, b in f.windows],
        "voltage_limit": s.voltage_limit,
        "summary": summary,
        "info": {
            "description": s.description,
            "gains": r.gains.name,
            "observer": s.controller.observer,
            "controller": "on" if s.controller.enabled else "off",
            "derivative": s.controller.derivative,
            "seed": s.seed,
            **(info or {}),
        },
    }


def report_header(started: float) -> dict[str, Any]:
    """Provenance of a report (:func:`ftc.provenance.stamp`), its wall time and viewer."""
    return {
        **stamp(),
        "wall_time_s": round(time.perf_counter() - started, 3),
        "viewer": viewer_requirement(),
    }


def write_run_files(
    r: RunResult,
    series: dict[str, np.ndarray],
    summary: dict[str, Any],
    directory: Path,
    stem: str,
    recording: bool = True,
    info: dict[str, Any] | None = None,
    full_rate: bool = False,
) -> dict[str, str]:
    """Write ``<stem>.parquet`` (and ``<stem>.rrd``) of one run into ``directory``.

    ``series`` and ``summary`` are the run's mismatch statistics
    (:func:`ftc.suite.validate.run_mismatch`); ``info`` adds lines to the recording's
    information panel. The recording is a viewing recording (rows
    :data:`ftc.io.recording.VIEWING_STEP` apart) unless ``full_rate``; the table holds
    every recorded row. Returns the file names written, by kind.
    """
    traj = r.recorded_trajectory()
    write_trajectory(safe_join(directory, f"{stem}.parquet"), traj)
    files = {"trajectory": f"{stem}.parquet"}
    if recording:
        meta = recording_meta(r, summary, info)
        every = 1 if full_rate else viewing_every(meta["dt"])
        write_recording(safe_join(directory, f"{stem}.rrd"), traj, meta, series, every=every)
        files["recording"] = f"{stem}.rrd"
    return files


def write_validation(
    out: Path,
    results: list[RunResult],
    runs: list[dict[str, Any]],
    series: list[dict[str, np.ndarray]],
    summaries: list[dict[str, Any]],
    started: float | None = None,
    recordings: bool = True,
    figures: bool = True,
    full_rate: bool = False,
) -> dict[str, Any]:
    """Every output of a validation into ``out``; returns the report (as written).

    ``runs`` are the report entries of :func:`ftc.suite.validate.judge` (completed here
    with each run's mismatch summary and file names). ``full_rate``: recordings of every
    row instead of viewing recordings (:func:`write_run_files`).
    """
    started = time.perf_counter() if started is None else started
    for r, entry, ser, summ in zip(results, runs, series, summaries, strict=True):
        entry["mismatch"] = summ
        entry["files"] = write_run_files(
            r, ser, summ, out, r.scenario.name, recordings, full_rate=full_rate
        )
    written: list[str] = []
    if figures:
        from ftc.io.figures import paper_figures  # matplotlib only when figures are drawn

        trajs = {r.scenario.name: r.recorded_trajectory() for r in results}
        written = [f.name for f in paper_figures(trajs, out)]
    report = {
        **report_header(started),
        "passed": all(r["passed"] for r in runs),
        "figures": written,
        "runs": runs,
    }
    from ftc.io.html import write_validation_html  # report.html (docs/report.md)

    write_validation_html(out, report)  # before report.json, which is the last word
    write_report(out / "report.json", report)
    write_junit(out / "junit.xml", runs)
    return report


def append_ci_summary(report: dict[str, Any]) -> Path | None:
    """Append the verdict table (:func:`ftc.io.report.markdown_summary`) to the file that
    ``GITHUB_STEP_SUMMARY`` names (:func:`ftc.io.step_summary.append_step_summary`)."""
    from ftc.io.step_summary import append_step_summary

    return append_step_summary(markdown_summary(report))
