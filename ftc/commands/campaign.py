"""``ftc campaign FILE [--workers N] [--scheduler ADDRESS] [--resume] [--out DIR]``.

Runs a robustness campaign (``docs/campaigns.md``): every sample of the campaign file with
every gains set, batched on the local cores (default) or as tasks on a Dask cluster.
Results are appended to ``DIR/results.jsonl`` as batches finish; ``--resume`` continues an
interrupted campaign. At the end: ``results.parquet``, ``summary.json`` (pass rates, worst
cases, sensitivity), ``plots/*.png``, recordings of the worst cases in ``worst/`` and
``report.html`` (:mod:`ftc.io.html`). Where ``GITHUB_STEP_SUMMARY`` is set, the pass rates,
their intervals and the worst cases are appended to it in Markdown
(:func:`ftc.campaign.markdown.markdown_summary`).

Exit status (``ftc.errors``): 0 when the campaign completed and every required pass rate
was met (or none was set), 1 when one was not met, 2 on bad input (a malformed
``--scheduler`` address included; reported before any simulation), 3 when a gains set's
design is infeasible, 4 when an output cannot be written, ``--out`` is in use or a
well-formed ``--scheduler`` address does not answer as a Dask scheduler, 130 when
interrupted.

Progress (runs, simulated seconds, ETA; :mod:`ftc.progress`) goes to stderr while the
batches run (simulated seconds every 1000 engine steps, in this process and in worker
processes; per finished batch on Dask), runs counted as they are stored: a live bar on a
terminal, a plain line every ``--progress-every`` seconds
otherwise, nothing with ``--quiet``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from ftc import FTCError
from ftc.campaign.scheduler import CONNECT_TIMEOUT, parse_address
from ftc.files.names import safe_join
from ftc.progress import add_progress_arguments, check_progress_arguments, progress_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``ftc campaign``."""
    parser.add_argument("file", metavar="FILE", type=Path, help="campaign TOML file")
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="local worker processes (default: one per core; 1 runs in this process)",
    )
    parser.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="run the batches on a Dask distributed scheduler (e.g. tcp://host:8786)",
    )
    parser.add_argument(
        "--connect-timeout",
        type=float,
        default=CONNECT_TIMEOUT,
        metavar="S",
        help=f"seconds to reach the scheduler and a first worker (default {CONNECT_TIMEOUT:g})",
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue the campaign already in --out (finished runs are not re-run)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="DIR",
        help="output directory (default: recordings/campaigns/<name>)",
    )
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="remove another run's outputs in --out first (only the files ftc wrote there)",
    )
    parser.add_argument(
        "--no-recordings", action="store_true", help="do not re-run the worst cases recorded"
    )
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    add_progress_arguments(parser)
    parser.add_argument(
        "--dry-run",
        action="store_true",
        help="check the campaign file and print its plan; simulate nothing",
    )


def _fmt(v: float | None) -> str:
    return "nan" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.4g}"


def print_table(s: dict[str, Any]) -> None:
    """The verdict table of a campaign summary (``summary.json``): per gains set the pass
    rate with its 95 % interval (``93.8 % (88.1-97.3 %)``), per criterion the same, the
    required rate judged on the lower bound; per criterion its smallest signed margin and
    the sample that holds it; then per summary metric its mean, 95th
    percentile and CVaR (the mean of the worst 10 % of the runs)."""
    from ftc.campaign.statistics import format_rate
    from ftc.io.report import format_margin, format_margin_rel, margins_of

    ci = f"{100 * s['verdict']['confidence']:g} % CI"
    print(f"\n{'gains':<16} {'runs':>6} {'passed':>7}  {'rate (' + ci + ')':<22} "
          f"{'diverged':>8}  required (on the lower bound)")  # fmt: skip
    for label, pr in s["pass_rate"].items():
        req = (
            "-"
            if pr["required"] is None
            else f">= {100 * pr['required']:.1f} %: "
            + ("met" if pr["met"] else f"NOT met (lower bound {100 * pr['lower']:.2f} %)")
        )
        print(
            f"{label:<16} {pr['runs']:>6} {pr['passed']:>7}  "
            f"{format_rate(pr['passed'], pr['runs']):<22} {pr['diverged']:>8}  {req}"
        )
        if len(pr["criteria"]) > 1:  # each criterion's own pass rate, named last
            for cr in pr["criteria"]:
                print(f"{'':<23} {cr['passed']:>7}  {format_rate(cr['passed'], pr['runs']):<22} "
                      f"{'':>8}  {cr['criterion']}")  # fmt: skip
    for label, pr in s["pass_rate"].items():
        for cr in pr["criteria"]:
            sm = cr.get("smallest_margin")
            if sm:
                m, mr = margins_of(sm)
                print(f"smallest margin [{label}] {cr['criterion']}: {format_margin(m)} "
                      f"({format_margin_rel(mr)}) in sample {sm['sample']}")  # fmt: skip
    by_family = s.get("pass_rate_by_family") or {}
    if by_family:  # the families side by side (e.g. unlimited, voltage limit, stuck)
        print(f"\n{'gains':<16} {'fault family':<20} {'runs':>6} {'passed':>7}  "
              f"{'rate (' + ci + ')':<22} {'diverged':>8}")  # fmt: skip
        for label, fams in by_family.items():
            for fam, pr in fams.items():
                rate = format_rate(pr["passed"], pr["runs"])
                print(f"{label:<16} {fam:<20} {pr['runs']:>6} {pr['passed']:>7}  "
                      f"{rate:<22} {pr['diverged']:>8}")  # fmt: skip
    frac = f"{100 * s['verdict']['cvar_worst_fraction']:g} %"
    print(f"\n{'metric':<22} {'gains':<16} {'mean':>10} {'p95':>10}  CVaR (worst {frac})")
    for label in s["gains"]:
        for m, st in s["metrics"].get(label, {}).items():
            cv = st["cvar"]
            value = (
                "nan"
                if not cv["runs"]
                else f"{'-' if cv['worse'] == 'lower' else ''}inf, {cv['diverged']} diverged"
                if cv["diverged"]
                else _fmt(cv["value"])
            )
            print(
                f"{m:<22} {label:<16} {_fmt(st.get('mean')):>10} {_fmt(st.get('p95')):>10}  "
                f"{value} (worst {cv['tail']} of {cv['runs']}, {cv['worse']} is worse)"
            )


def run(args: argparse.Namespace) -> int:
    """Check the campaign file, run or resume it, print the pass rates; the exit status."""
    from ftc.config.campaign import load_campaign

    if args.workers is not None and args.scheduler:
        raise FTCError("--workers and --scheduler exclude each other (Dask decides the workers)")
    if args.workers is not None and args.workers < 1:
        raise FTCError(f"--workers={args.workers} must be >= 1")
    if args.resume and args.overwrite:
        raise FTCError("--resume and --overwrite exclude each other")
    if not 0 < args.connect_timeout < math.inf:
        raise FTCError(f"--connect-timeout {args.connect_timeout!r} must be a positive number")
    check_progress_arguments(args)
    if args.scheduler is not None:
        parse_address(args.scheduler)  # the syntax, before the campaign file is read
    camp = load_campaign(args.file, workers=args.workers)
    from ftc.campaign.summary import required_notes
    from ftc.sim.runsize import notify

    notify(required_notes(camp))
    out = args.out or safe_join(Path("recordings") / "campaigns", camp.name)
    if args.dry_run:
        print(
            f"campaign {camp.name}: {camp.n_samples} samples x {len(camp.gains)} gains sets "
            f"({', '.join(g.label for g in camp.gains)}) = {camp.n_units} runs of "
            f"{camp.base.duration:g} s in {camp.n_batches} batches of <= {camp.batch_size}; "
            f"parameters: {', '.join(p.name for p in camp.parameters) or 'none'}"
        )
        return 0
    from ftc.campaign.run import run_campaign

    res = run_campaign(
        camp,
        out,
        workers=args.workers,
        scheduler=args.scheduler,
        connect_timeout=args.connect_timeout,
        resume=args.resume,
        overwrite=args.overwrite,
        recordings=not args.no_recordings,
        plots=not args.no_plots,
        progress=lambda what, runs, sim: progress_from_args(
            args, " ".join(filter(None, ("campaign", camp.name, what))), runs, sim
        ),
    )
    s = res.summary
    print_table(s)
    if "certificate" in s:
        from ftc.campaign.certified import print_agreement

        print_agreement(s["certificate"])
    metric = s["worst"]["metric"]
    for label in s["gains"]:
        worst = s["worst"].get(label, [])
        if worst:
            cases = ", ".join(f"s{w['sample']}={_fmt(w['value'])}" for w in worst)
            print(f"worst {metric} [{label}]: {cases}")
    sim = res.phases.get("simulate", 0.0)
    rate = f", {res.steps / sim:.3g} scenario-steps/s" if res.steps and sim > 0 else ""
    print(f"\nwall time {res.wall_s:.1f} s (simulation {sim:.1f} s{rate})")
    print(f"summary {out / 'summary.json'}, table {out / 'results.parquet'}, "
          f"report {out / 'report.html'}")  # fmt: skip
    from ftc.campaign.markdown import markdown_summary
    from ftc.io.step_summary import append_step_summary

    append_step_summary(markdown_summary(s))  # the CI job summary, when GITHUB_STEP_SUMMARY is set
    return 0 if s["passed"] else 1
