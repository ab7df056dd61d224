"""``ftc certify GAINS``: certify a gains file on the closed-loop error system.

``GAINS`` is a gains file or the keyword ``paper`` (the printed gains, certified on the
printed model). The command builds the error system of every vertex combination (i, j, k),
prints each one's slowest eigenvalue, searches a common quadratic Lyapunov matrix with the
largest decay rate (Clarabel, then re-checked in numpy) and prints the verdict. Exit status
0 only when certified, 3 when not certified (the paper's printed gains: an eigenvalue of
+1.48e-4 1/s), 2 on bad input, 4 when ``--export`` cannot be written (``ftc.errors``).

``--export FILE`` writes ``{"state_order": [...], "index_base": 0, "vertices": [{"index":
[i, j, k], "A": [[..]]}, ...], "P": [[..]] | null, "certificate": {...}}``; indices are
0-based (vertex 1 of the paper is index 0). See ``docs/design.md``.
"""

from __future__ import annotations

import argparse

from ftc import FTCError
from ftc.control.gains import load_gains, write_json_atomic
from ftc.errors import EXIT_DESIGN, EXIT_OK
from ftc.files.outdir import same_file
from ftc.model.params import load_params


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the options of ``ftc certify``."""
    parser.add_argument("gains", metavar="GAINS", help="gains file (JSON) or 'paper'")
    parser.add_argument("--export", metavar="FILE", help="write the vertex matrices as JSON")
    parser.add_argument(
        "--params",
        metavar="FILE",
        help="TOML file of the plant to certify on (default: the plant in the gains' "
        "settings; the printed model for 'paper')",
    )
    parser.add_argument(
        "--observer",
        choices=("corrected", "printed"),
        default="corrected",
        help="observer (7): corrected = G_i fhat (default), printed = B_i fhat",
    )
    parser.add_argument(
        "--derivative",
        choices=("model", "ideal"),
        default="model",
        help="D term: model = causal model-based derivative (default), ideal = the paper's (18)",
    )
    parser.add_argument("--kappa", type=float, default=None, help="bound on cond(P) (default 1e6)")
    parser.add_argument(
        "--min-decay",
        type=float,
        default=0.0,
        metavar="RATE",
        help="decay rate [1/s] the whole loop must reach (default 0: stability)",
    )


def run(args: argparse.Namespace) -> int:
    from ftc.synthesis.certificate import KAPPA, certify, export_payload, model_for_gains

    if args.export:  # never over an input: the gains file or the plant file, any spelling
        gains_file = None if args.gains == "paper" else args.gains  # 'paper': a keyword
        for flag, src in (("GAINS", gains_file), ("--params", args.params)):
            if src and same_file(args.export, src):
                raise FTCError(
                    f"--export {args.export} is the {flag} file {src}; choose another file"
                )
    gains = load_gains(args.gains)
    params = load_params(args.params) if args.params else None
    kappa = KAPPA if args.kappa is None else args.kappa
    if not (kappa > 1):
        raise FTCError(f"--kappa {args.kappa!r} must be > 1")
    if not (args.min_decay >= 0):
        raise FTCError(f"--min-decay {args.min_decay!r} must be >= 0")
    ts = model_for_gains(gains, params)
    cert = certify(
        ts,
        gains,
        observer=args.observer,
        derivative=args.derivative,
        kappa=kappa,
        min_decay=args.min_decay,
    )
    model = (
        "printed model"
        if gains.settings.get("model") == "printed" and not params
        else (f"plant from {args.params}" if params else "design plant")
    )
    print(f"gains: {gains.name} (C: {gains.outputs}), {model}")
    print(cert.table())
    if args.export:
        write_json_atomic(args.export, export_payload(cert))
        print(f"vertex matrices written to {args.export}")
    return EXIT_OK if cert.certified else EXIT_DESIGN
