"""``ftc compare REPORT BASELINE [--rtol R] [--atol A]``: did a change alter the results?

Compares two ``report.json`` files of ``ftc validate`` (:mod:`ftc.io.compare`) and prints
what moved. Exit status 0 when every metric agrees within the tolerances (default: exactly)
and every verdict is the same; 1 when something moved (a verdict, as for failed criteria);
2 on bad input (a missing file, a file that is not a report, a negative tolerance).
"""

from __future__ import annotations

import argparse
import math

from ftc import FTCError
from ftc.errors import EXIT_CRITERIA_FAILED, EXIT_OK
from ftc.io.compare import compare_reports, load_report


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


def run(args: argparse.Namespace) -> int:
    """Compare, print what moved, return 0 (same) or 1 (moved)."""
    for flag, value in (("--rtol", args.rtol), ("--atol", args.atol)):
        if not (math.isfinite(value) and value >= 0.0):
            raise FTCError(f"{flag}={value!r} must be a finite number >= 0")
    report, baseline = load_report(args.report), load_report(args.baseline)
    c = compare_reports(report, baseline, rtol=args.rtol, atol=args.atol)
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
    tol = f"rtol={args.rtol:g}, atol={args.atol:g}"
    if c.same:
        print(f"SAME: {c.compared} metrics of {len(report)} run(s) agree ({tol})")
        return EXIT_OK
    print(
        f"MOVED: {len(c.moved)} of {c.compared} metrics, {len(c.verdicts)} verdict(s) ({tol})"
    )
    return EXIT_CRITERIA_FAILED
