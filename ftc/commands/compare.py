"""``ftc compare REPORT BASELINE [--rtol R] [--atol A]``: did a change alter the results?

Compares two ``report.json`` files of ``ftc validate`` (:mod:`ftc.io.compare`) and prints
what moved: metrics and verdicts, and, where the Parquet trajectory tables the reports name
are beside them, every trajectory column (largest difference, time of the first row beyond
the tolerance). Exit status 0 when every metric and every trajectory compared agrees within
the tolerances (default: exactly) and every verdict is the same; 1 when something moved (a
verdict, as for failed criteria: a metric, a verdict, a run on one side only, a metric of
the baseline missing from the report, a trajectory column, a table of another shape; a
metric only in the report is an addition and listed, not a move); 2 on bad input (a missing
file, a file that is not a report, a table that is not Parquet, a negative tolerance). A
table missing on either side is reported as not compared and does not change the status;
``--no-trajectories`` compares the metrics only.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from ftc import FTCError
from ftc.errors import EXIT_CRITERIA_FAILED, EXIT_OK
from ftc.io.compare import Comparison, compare_reports, compare_trajectories, load_report


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the options of ``ftc compare``."""
    parser.add_argument("report", metavar="REPORT", help="report.json to check")
    parser.add_argument("baseline", metavar="BASELINE", help="report.json to compare with")
    parser.add_argument(
        "--rtol", type=float, default=0.0, help="relative tolerance on metrics (default 0)"
    )
    parser.add_argument(
        "--atol", type=float, default=0.0, help="absolute tolerance on metrics (default 0)"
    )
    parser.add_argument(
        "--no-trajectories",
        action="store_true",
        help="compare the metrics only, not the Parquet tables beside the reports",
    )


def run(args: argparse.Namespace) -> int:
    """Compare, print what moved, return 0 (same) or 1 (moved)."""
    for flag, value in (("--rtol", args.rtol), ("--atol", args.atol)):
        if not (math.isfinite(value) and value >= 0.0):
            raise FTCError(f"{flag}={value!r} must be a finite number >= 0")
    report, baseline = load_report(args.report), load_report(args.baseline)
    c = compare_reports(report, baseline, rtol=args.rtol, atol=args.atol)
    if not args.no_trajectories:
        dirs = Path(args.report).parent, Path(args.baseline).parent
        compare_trajectories(report, baseline, *dirs, rtol=args.rtol, atol=args.atol, out=c)
    for m in c.verdicts:
        print(f"verdict  {m.run}: {m.key} {m.baseline!r} -> {m.value!r}")
    for m in c.moved:
        print(f"moved    {m.run}: {m.key} {m.baseline!r} -> {m.value!r}")
    for name in c.runs_only_in_baseline:
        print(f"missing  run {name} (in the baseline only)")
    for name in c.runs_only_in_report:
        print(f"new      run {name} (not in the baseline)")
    for run_name, key in c.metrics_only_in_baseline:
        print(f"missing  {run_name}: {key} (in the baseline only)")
    for run_name, key in c.metrics_only_in_report:
        print(f"new      {run_name}: {key} (not in the baseline)")
    print_trajectories(c)
    tol = f"rtol={args.rtol:g}, atol={args.atol:g}"
    tables = "" if args.no_trajectories else f", {c.tables} trajectory table(s)"
    if c.same:
        new, cols = len(c.metrics_only_in_report), len(c.columns_only_in_report)
        added = f"; {new} new metric(s), additions" if new else ""
        added += f"; {cols} new table column(s), additions" if cols else ""
        print(f"SAME: {c.compared} metrics of {len(report)} run(s){tables} agree ({tol}{added})")
        return EXIT_OK
    moved_tables = len({m.run for m in c.columns} | {run for run, _ in c.shapes})
    print(
        f"MOVED: {len(c.moved)} of {c.compared} metrics, {len(c.verdicts)} verdict(s), "
        f"{moved_tables} of {c.tables} trajectory table(s) ({tol})"
    )
    return EXIT_CRITERIA_FAILED


def print_trajectories(c: Comparison) -> None:
    """The trajectory lines: tables of another shape, columns beyond the tolerance, runs
    whose tables were not compared."""
    for run_name, what in c.shapes:
        print(f"table    {run_name}: {what}")
    for run_name, col in c.columns_only_in_report:
        print(f"new      {run_name}: table column {col} (not in the baseline)")
    for m in c.columns:
        print(
            f"column   {m.run}: {m.column} max |diff| {m.max_abs:.6g}, first beyond the "
            f"tolerance at t = {m.first_t:.6g} s ({m.beyond} of {m.rows} rows)"
        )
    for run_name, why in c.not_compared:
        print(f"skipped  {run_name}: trajectory not compared ({why})")
