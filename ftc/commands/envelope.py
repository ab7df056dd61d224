"""``ftc envelope TARGET --vary QUANTITY=LO:HI``: where each criterion of a scenario starts
to fail, found by a batched search on the MuJoCo loop (:mod:`ftc.envelope`).

``TARGET`` is a scenario file (``--vary`` then required) or an envelope file
(``validation/envelopes/*.toml``: a scenario and its options; options given on the command
line win). Exit status (``ftc.errors``): 0 the search completed, 2 bad input (before any
simulation), 3 a ``"design"`` that cannot be designed, 4 ``--out`` cannot be written or is
in use; a criterion failing somewhere in the range is what an envelope measures, not an
error; 1 when a point the nominal certificate covers diverged
(:func:`ftc.envelope.certificate.check_certificate`), or a point inside a region of the
saturation certificate diverged or failed a criterion
(:func:`ftc.envelope.saturation.check_saturation`). Docs: ``docs/envelope.md``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ftc import FTCError
from ftc.console import say
from ftc.progress import add_progress_arguments, check_progress_arguments, progress_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("target", metavar="TARGET", help="scenario file or envelope file")
    parser.add_argument(
        "--vary", action="append", metavar="QUANTITY=LO:HI",
        help="quantity and range, e.g. fault.0.value=0:2 (twice: a boundary curve of the "
        "second over a grid of the first)",
    )  # fmt: skip
    parser.add_argument(
        "--criteria", nargs="+", metavar="METRIC",
        help="judge only the criteria on these metrics (default: every absolute criterion)",
    )  # fmt: skip
    parser.add_argument(
        "--resolution", type=float, help="width of the boundary interval (default: range / 50)"
    )
    parser.add_argument("--points", type=int, help="points per bracket per round (default 8)")
    parser.add_argument("--grid", type=int, help="values of the first of two quantities (5)")
    parser.add_argument(
        "--out", type=Path, default=Path("recordings") / "envelope",
        help="output directory (default: recordings/envelope)",
    )  # fmt: skip
    parser.add_argument("--resume", action="store_true", help="continue a stored search")
    parser.add_argument(
        "--overwrite", action="store_true",
        help="replace another run's outputs in --out (only the files ftc wrote there)",
    )  # fmt: skip
    parser.add_argument(
        "--workers", type=int, default=1,
        help="local worker processes (default 1: in this process)",
    )  # fmt: skip
    parser.add_argument("--scheduler", help="address of a Dask scheduler")
    parser.add_argument(
        "--max-rounds", type=int, help="stop after this many rounds (--resume continues)"
    )
    parser.add_argument(
        "--box", metavar="SPEC",
        help="also check the robust certificate over this box of plants (a box file or "
        "inline keys, as ftc certify --box)",
    )  # fmt: skip
    add_progress_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Check the request completely, then search and print the boundaries."""
    from ftc.envelope.run import run_envelope
    from ftc.envelope.spec import build_spec, load_target

    data, source, opts = load_target(args.target)
    vary = args.vary or opts.get("vary") or []
    notes: list[str] = []
    check_progress_arguments(args)
    if args.workers < 1:
        raise FTCError(f"--workers={args.workers} must be >= 1")
    if args.max_rounds is not None and args.max_rounds < 1:
        raise FTCError(f"--max-rounds={args.max_rounds} must be >= 1")
    spec = build_spec(
        data,
        source,
        vary,
        criteria=args.criteria or opts.get("criteria"),
        resolution=args.resolution if args.resolution is not None else opts.get("resolution"),
        points=args.points if args.points is not None else opts.get("points", 8),
        grid=args.grid if args.grid is not None else opts.get("grid", 5),
        notes=notes,
    )
    box_spec = args.box or opts.get("box")
    box = None
    if box_spec:
        from ftc.config.box import check_corners, load_box

        box = load_box(box_spec)
        check_corners(box, spec.base.design_params)
    for n in notes:
        say(f"ftc: {n}")
    outcome = run_envelope(
        spec,
        args.out,
        workers=args.workers,
        scheduler=args.scheduler,
        resume=args.resume,
        overwrite=args.overwrite,
        max_rounds=args.max_rounds,
        box=box,
        progress=lambda what, runs, sim: progress_from_args(
            args, f"envelope {spec.base.name} {what}", runs, sim
        ),
    )
    print(table(outcome.report))
    rep = outcome.report
    cert = rep["certificate"]
    if cert.get("certified") is None:
        print(f"nominal certificate: not checked ({cert['reason']})")
    else:
        print(coverage_line("nominal certificate", "(design plant, additive faults)", cert))
        b = cert.get("box")
        if b is not None:
            print(coverage_line(f"box certificate ({b['label']})", "", b))
    sat = cert.get("saturation")
    if sat is not None:
        from ftc.envelope.saturation import saturation_lines

        print("\n".join(saturation_lines(sat, [q["quantity"] for q in rep["vary"]])))
    done = "complete" if rep["complete"] else "stopped early (--resume continues)"
    per = rep["runs_per_boundary"]
    per_s = f", {per:.1f} runs per boundary" if per is not None else ""
    rounds = f"{rep['rounds']} round{'s' if rep['rounds'] != 1 else ''}"
    print(
        f"\n{done}: {rounds}, {rep['runs']} runs ({outcome.ran} run now, "
        f"{outcome.reused} read back){per_s}, {rep['wall_time_s']:.1f} s; "
        f"report {args.out / 'envelope.json'}"
    )
    from ftc.envelope.markdown import markdown_summary
    from ftc.io.step_summary import append_step_summary

    append_step_summary(markdown_summary(rep))  # the CI job summary (GITHUB_STEP_SUMMARY)
    return 0 if cert["consistent"] else 1


def table(rep: dict[str, Any]) -> str:
    """The boundaries, one line per criterion (and grid value)."""
    q = rep["vary"][-1]["quantity"]
    lines = []
    for r in rep["results"]:
        at = ", ".join(f"{k} = {v:g}" for k, v in (r.get("at") or {}).items())
        head = f"{r['criterion']:<34} {at:<24}" if at else f"{r['criterion']:<34}"
        if r["status"] != "boundary":
            lo, hi = rep["vary"][-1]["lo"], rep["vary"][-1]["hi"]
            verb = "holds" if r["status"] == "holds" else "fails"
            lines.append(f"{head} {verb} over the whole range {q} in [{lo:g}, {hi:g}]")
            continue
        parts = []
        for b in r["boundaries"]:
            arrow = "pass -> fail" if b["passes"] == "below" else "fail -> pass"
            parts.append(f"{arrow} in [{b['lo']:.6g}, {b['hi']:.6g}]")
        lines.append(f"{head} {q}: " + "; ".join(parts))
    return "\n".join(lines)


def coverage_line(name: str, what: str, c: dict[str, Any]) -> str:
    """One certificate's line: its verdict and how many points it covers, how many of them
    diverged, and a contradiction when one did."""
    verdict = "certified" if c["certified"] else "not certified"
    points = f"the points {what}".rstrip()
    return (
        f"{name}: {verdict}; it covers {c['covered']} of {points}, {c['diverged_covered']} "
        "of them diverged" + ("" if c["consistent"] else ": CONTRADICTION with the certificate")
    )
