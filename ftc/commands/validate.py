"""``ftc validate [SCENARIO ...] [--out DIR]``: run validation scenarios on the MuJoCo plant.

With no scenario it runs the paper suite ``validation/paper`` (cases a-e of section 4.2).
Exit status 0 only when every criterion of every run passes; 1 when one fails; 2 on bad
input (reported before any simulation starts); 4 when an output cannot be written (disk
full; nothing truncated is left under a final name); 130 when interrupted. A closed stdout
(``| head -1``) changes neither the work nor the exit status.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ftc import FTCError
from ftc.files.names import safe_join
from ftc.files.outdir import (
    VALIDATE_FILES,
    VALIDATE_PATTERNS,
    Owner,
    claim,
    validation_id,
    validation_label,
)
from ftc.io.recording import write_recording
from ftc.io.report import summary_table, write_junit, write_report, write_trajectory
from ftc.spec.scenario import Scenario
from ftc.suite.validate import (
    collect_scenarios,
    judge,
    recording_meta,
    report_header,
    run_suite,
)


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
        "--overwrite", action="store_true",
        help="replace another run's outputs in --out (only the files ftc wrote there)",
    )  # fmt: skip


def check_writable(out: Path) -> None:
    """Fail before any simulation when the output directory cannot be written."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".ftc-write-probe"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise FTCError(f"--out {out}: cannot write there ({exc.strerror or exc})") from None


def validation_owner(scenarios: list[Scenario], recordings: bool) -> Owner:
    """What a validation of ``scenarios`` writes into its output directory
    (:func:`ftc.files.outdir.claim`): one run is identified by its scenario names."""
    names = [s.name for s in scenarios]
    exts = (".parquet", ".rrd") if recordings else (".parquet",)
    files = (*VALIDATE_FILES, *(f"{n}{e}" for n in names for e in exts))
    return Owner(
        "validate", validation_id(names), validation_label(names), files, VALIDATE_PATTERNS
    )


def run(args: argparse.Namespace) -> int:
    """Claim --out (locked, no other run's outputs in it), run the scenarios, write."""
    started = time.perf_counter()
    scenarios = collect_scenarios(args.scenarios)
    out: Path = args.out
    check_writable(out)
    owner = validation_owner(scenarios, not args.no_recordings)
    with claim(out, owner, overwrite=args.overwrite, replace_same=True):
        return _run(args, scenarios, out, started)


def _run(args: argparse.Namespace, scenarios: list[Scenario], out: Path, started: float) -> int:
    print(f"ftc validate: {len(scenarios)} scenario(s) -> {out}", flush=True)
    results, series, summaries = run_suite(scenarios)
    runs = judge(results)
    for r, entry, ser, summ in zip(results, runs, series, summaries, strict=True):
        name = r.scenario.name
        traj = r.recorded_trajectory()
        write_trajectory(safe_join(out, f"{name}.parquet"), traj)
        entry["mismatch"] = summ
        entry["files"] = {"trajectory": f"{name}.parquet"}
        if not args.no_recordings:
            write_recording(safe_join(out, f"{name}.rrd"), traj, recording_meta(r, summ), ser)
            entry["files"]["recording"] = f"{name}.rrd"
    figures = []
    if not args.no_figures:
        from ftc.io.figures import paper_figures

        trajs = {r.scenario.name: r.recorded_trajectory() for r in results}
        figures = [f.name for f in paper_figures(trajs, out)]
    report = {
        **report_header(started),
        "passed": all(r["passed"] for r in runs),
        "figures": figures,
        "runs": runs,
    }
    write_report(out / "report.json", report)
    write_junit(out / "junit.xml", runs)
    print(summary_table(runs))
    verdict = "PASS" if report["passed"] else "FAIL"
    print(f"\n{verdict}: report {out / 'report.json'}, JUnit {out / 'junit.xml'}")
    return 0 if report["passed"] else 1
