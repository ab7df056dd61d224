"""``ftc validate [SCENARIO ...] [--out DIR]``: run validation scenarios on the MuJoCo plant.

With no scenario it runs the paper suite ``validation/paper`` (cases a-e of section 4.2).
Exit status (``ftc.errors``) 0 only when every criterion of every run passes; 1 when one
fails; 2 on bad input (reported before any simulation starts); 3 when a scenario's
``gains = "design"`` cannot be designed; 4 when an output cannot be written (disk full;
nothing truncated is left under a final name) or ``--out`` is in use by another run; 130
when interrupted. A closed stdout
(``| head -1``) changes neither the work nor the exit status.

Progress (runs, simulated seconds, ETA; :mod:`ftc.progress`) goes to stderr: a live bar on
a terminal, a plain line every ``--progress-every`` seconds otherwise, nothing with
``--quiet``; stdout holds the same lines either way.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ftc.files.outdir import claim
from ftc.io.report import summary_table
from ftc.progress import add_progress_arguments, check_progress_arguments, progress_from_args
from ftc.sim.detection import format_detection
from ftc.suite.gains import resolve_gains
from ftc.suite.outputs import (
    append_ci_summary,
    check_writable,
    validation_owner,
    write_validation,
)
from ftc.suite.saturation_region import attach_certificates, format_certificates
from ftc.suite.validate import collect_scenarios, judge, run_suite


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "scenarios", nargs="*", metavar="SCENARIO",
        help="scenario TOML files or directories (default: validation/paper)",
    )  # fmt: skip
    parser.add_argument(
        "--out", type=Path, default=Path("recordings") / "validate",
        help="output directory (default: recordings/validate)",
    )  # fmt: skip
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument("--no-recordings", action="store_true", help="skip the .rrd files")
    parser.add_argument(
        "--full-rate-recordings", action="store_true",
        help="record every row in the .rrd files (default: viewing recordings, rows 10 ms "
        "apart; the .parquet tables always hold every row)",
    )  # fmt: skip
    parser.add_argument(
        "--overwrite", action="store_true",
        help="replace another run's outputs in --out (only the files ftc wrote there)",
    )  # fmt: skip
    add_progress_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Check the input, claim --out (locked, no other run's outputs in it), run, write."""
    started = time.perf_counter()
    check_progress_arguments(args)
    scenarios = collect_scenarios(args.scenarios)
    gains = resolve_gains(scenarios)  # designs and gains files, before any simulation
    out: Path = args.out
    check_writable(out)
    owner = validation_owner(scenarios, not args.no_recordings)
    with claim(out, owner, overwrite=args.overwrite, replace_same=True):
        print(f"ftc validate: {len(scenarios)} scenario(s) -> {out}", flush=True)
        sim_total = sum(s.steps * s.dt for s in scenarios)
        with progress_from_args(args, "ftc validate", len(scenarios), sim_total) as progress:
            results, series, summaries = run_suite(scenarios, gains, progress)
        runs = judge(results)
        attach_certificates(results, runs)  # runs with a voltage limit only
        report = write_validation(
            out,
            results,
            runs,
            series,
            summaries,
            started,
            recordings=not args.no_recordings,
            figures=not args.no_figures,
            full_rate=args.full_rate_recordings,
        )
    print(summary_table(runs) + format_certificates(runs) + format_detection(runs))
    append_ci_summary(report)
    verdict = "PASS" if report["passed"] else "FAIL"
    print(f"\n{verdict}: report {out / 'report.json'}, JUnit {out / 'junit.xml'}, "
          f"HTML {out / 'report.html'}")  # fmt: skip
    return 0 if report["passed"] else 1
