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

``--box SPEC`` certifies the whole loop over a box of plants instead
(:func:`ftc.synthesis.robust.certify_box`; ``--polytope box|hull``); ``--export`` then writes
the polytope, every vertex's matrices and the Lyapunov matrices.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any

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
    parser.add_argument(
        "--box",
        metavar="SPEC",
        help="certify over a box of plants: a TOML file or inline keys of relative factors "
        "on Table 1 parameters (e.g. 'all = 0.2', 'k = [0.8, 1.2]'); the observer and "
        "controller stay on the gains' design model (docs/design.md, robust certificate)",
    )
    parser.add_argument(
        "--polytope",
        choices=("box", "hull"),
        default="box",
        help="with --box: box = the box of the ratios k/Jm, Bv/Jm, Ktau/Jm, k/Jl, mgh/Jl "
        "(default); hull = the convex hull of the box corners' ratios (tighter, more vertices)",
    )


def run_box(args: argparse.Namespace, gains_name: str, kappa: float) -> int:
    """``ftc certify GAINS --box SPEC``: :func:`ftc.synthesis.robust.certify_box`."""
    from ftc.config.box import load_box
    from ftc.model.params import Params, params_from_mapping
    from ftc.synthesis.certificate import model_for_gains
    from ftc.synthesis.robust import certify_box
    from ftc.synthesis.robust import export_payload as robust_export

    if args.derivative != "model":
        raise FTCError("--box certifies the model-based derivative only (--derivative model)")
    box = load_box(args.box)
    gains = load_gains(gains_name)
    if args.params:
        nominal = load_params(args.params)
    elif isinstance(gains.settings.get("params"), dict):
        nominal = params_from_mapping(gains.settings["params"])
    else:
        nominal = Params()
    ts = model_for_gains(gains)
    cert = certify_box(
        ts,
        gains,
        box,
        nominal,
        polytope=args.polytope,
        observer=args.observer,
        kappa=kappa,
        min_decay=args.min_decay,
    )
    heading = f"gains: {gains.name} (C: {gains.outputs}), controller on the design model"
    return report(args, heading, cert.table(), cert.certified, lambda: robust_export(cert))


def report(
    args: argparse.Namespace,
    heading: str,
    table: str,
    certified: bool,
    payload: Callable[[], dict[str, Any]],
) -> int:
    """Print a certificate, export its matrices when asked; the exit status of the verdict."""
    print(heading)
    print(table)
    if args.export:
        write_json_atomic(args.export, payload())
        print(f"vertex matrices written to {args.export}")
    return EXIT_OK if certified else EXIT_DESIGN


def solver_kappa(args: argparse.Namespace) -> float:
    """The certificate's kappa (``--kappa`` or the default), options checked."""
    from ftc.synthesis.certificate import KAPPA

    kappa = KAPPA if args.kappa is None else args.kappa
    if not (kappa > 1):
        raise FTCError(f"--kappa {args.kappa!r} must be > 1")
    if not (args.min_decay >= 0):
        raise FTCError(f"--min-decay {args.min_decay!r} must be >= 0")
    return float(kappa)


def run(args: argparse.Namespace) -> int:
    from ftc.synthesis.certificate import certify, export_payload, model_for_gains

    if args.export:  # never over an input: the gains file or the plant file, any spelling
        gains_file = None if args.gains == "paper" else args.gains  # 'paper': a keyword
        box_file = args.box if args.box and "=" not in args.box else None
        for flag, src in (("GAINS", gains_file), ("--params", args.params), ("--box", box_file)):
            if src and same_file(args.export, src):
                raise FTCError(
                    f"--export {args.export} is the {flag} file {src}; choose another file"
                )
    kappa = solver_kappa(args)
    if args.box:
        return run_box(args, args.gains, kappa)
    gains = load_gains(args.gains)
    params = load_params(args.params) if args.params else None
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
    heading = f"gains: {gains.name} (C: {gains.outputs}), {model}"
    return report(args, heading, cert.table(), cert.certified, lambda: export_payload(cert))
