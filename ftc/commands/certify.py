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
(:func:`ftc.synthesis.robust.certify_box`; ``--polytope box|hull``), with L2-gain bounds to
``e_t:theta_l``, ``e_f`` and the equivalent fault's remainder ``r_f = f_eq - fhat``;
``--export`` then writes the polytope, every vertex's matrices and the Lyapunov matrices.

``--voltage-limit V`` certifies the loop under a voltage limit instead
(:func:`ftc.synthesis.saturation.certify_saturation`): an invariant ellipsoid of the saturated
loop for ``|u(t)| <= --reference`` and a constant fault ``|f| <= --fault``, the largest fault
and reference amplitude it holds for; ``--design-anti-windup FILE`` also synthesises the
anti-windup gain and writes the gains with it (``docs/saturation.md``).

``--period TS [--input-delay D] [--measurement-delay D] [--dt DT]`` certifies the
sampled-data loop at the control period instead
(:func:`ftc.synthesis.sampled_certificate.certify_sampled`, ``docs/sampled.md``): the
one-period maps at frozen memberships, their spectral radii and a common quadratic
Lyapunov function, the rate reported as ``-ln(rho) / TS`` [1/s].
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ftc import DesignError, FTCError
from ftc.commands.design import add_period_options
from ftc.control.gains import load_gains, period_note, write_json_atomic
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
    smp = parser.add_argument_group("at a control period (docs/sampled.md)")
    add_period_options(
        smp,
        "certify the sampled-data loop at this control period [s] (ZOH plant, one RK4 "
        "step of the software per period), a whole number of physics steps",
    )
    smp.add_argument(
        "--input-delay",
        type=float,
        default=0.0,
        metavar="D",
        help="with --period: input delay in control periods (a fraction when D TS is a whole "
        "number of physics steps)",
    )
    smp.add_argument(
        "--measurement-delay",
        type=float,
        default=0.0,
        metavar="D",
        help="with --period: measurement delay in control periods (same rules)",
    )
    sat = parser.add_argument_group("under a voltage limit (docs/saturation.md)")
    sat.add_argument(
        "--voltage-limit",
        type=float,
        metavar="V",
        help="certify the saturated loop: u_c = sat_V(u_f), plant input sat_V(u_c + f)",
    )
    sat.add_argument(
        "--reference",
        type=float,
        default=0.1,
        metavar="R",
        help="with --voltage-limit: bound on the nominal input |u(t)| [V] (default 0.1)",
    )
    sat.add_argument(
        "--fault",
        type=float,
        default=0.0,
        metavar="F",
        help="with --voltage-limit: constant additive fault |f| to certify [V] (default 0)",
    )
    sat.add_argument(
        "--anti-windup",
        metavar="E1,..",
        help="with --voltage-limit: back-calculation gain E_aw (default: the gains' own)",
    )
    sat.add_argument(
        "--design-anti-windup",
        metavar="FILE",
        help="with --voltage-limit: synthesise E_aw by LMI (largest region) and write the "
        "gains with it to FILE",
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


def run_saturation(args: argparse.Namespace, kappa: float) -> int:
    """``ftc certify GAINS --voltage-limit V``: the saturated loop's certificate
    (:func:`ftc.synthesis.saturation.certify_saturation`)."""
    import numpy as np

    from ftc.control.gains import Gains
    from ftc.synthesis.certificate import model_for_gains
    from ftc.synthesis.saturation import DECAY, certify_saturation, check_limit
    from ftc.synthesis.saturation import export_payload as saturation_export

    del kappa  # the region's LMI bounds W = P^-1 instead (ftc.synthesis.saturation.W_CAP)
    if args.box:
        raise FTCError("--voltage-limit and --box cannot be combined")
    if args.derivative != "model":
        raise FTCError("--voltage-limit certifies the model-based derivative only")
    check_limit(args.voltage_limit, args.reference, args.fault)
    E_aw = None
    if args.anti_windup is not None:
        if args.design_anti_windup:
            raise FTCError("--anti-windup and --design-anti-windup cannot be combined")
        try:
            vals = [float(x) for x in args.anti_windup.split(",")]
        except ValueError:
            raise FTCError(f"--anti-windup {args.anti_windup!r}: expected numbers E1,..") from None
        if not all(np.isfinite(vals)):
            raise FTCError(f"--anti-windup {args.anti_windup!r} must be finite")
        E_aw = np.array(vals)[:, None]
    out = args.design_anti_windup
    if out and args.gains != "paper" and same_file(out, args.gains):
        raise FTCError(f"--design-anti-windup {out} is the GAINS file; choose another file")
    if out and args.export and Path(out).resolve() == Path(args.export).resolve():
        raise FTCError(f"--design-anti-windup {out} is also the --export file; choose another")
    gains = load_gains(args.gains)
    params = load_params(args.params) if args.params else None
    ts = model_for_gains(gains, params)
    if E_aw is not None and E_aw.shape != (gains.H_int.shape[0], gains.G.shape[2]):
        raise FTCError(
            f"--anti-windup has {E_aw.size} value(s), the gains have "
            f"{gains.H_int.shape[0]} integral channel(s) x {gains.G.shape[2]} input(s)"
        )
    cert = certify_saturation(
        ts, gains, args.voltage_limit, args.reference, args.fault, E_aw, args.observer,
        min_decay=args.min_decay if args.min_decay > 0 else DECAY, design=bool(out),
    )  # fmt: skip
    heading = f"gains: {gains.name} (C: {gains.outputs}), voltage limit {args.voltage_limit:g} V"
    status = report(args, heading, cert.table(), cert.certified, lambda: saturation_export(cert))
    if out:
        if not cert.designed:
            raise DesignError("the anti-windup LMI has no re-checked solution; nothing written")
        data: dict[str, Any] = Gains.to_json(gains)
        data["anti_windup"] = cert.loop.E_aw.tolist()
        data.setdefault("provenance", {})["anti_windup"] = cert.summary()
        write_json_atomic(out, data)
        print(f"gains with the designed anti-windup written to {out}")
    return status


def run_sampled(args: argparse.Namespace, kappa: float) -> int:
    """``ftc certify GAINS --period TS``: the sampled-data certificate
    (:func:`ftc.synthesis.sampled_certificate.certify_sampled`)."""
    from ftc.synthesis.certificate import model_for_gains
    from ftc.synthesis.sampled import Timing
    from ftc.synthesis.sampled_certificate import certify_sampled
    from ftc.synthesis.sampled_certificate import export_payload as sampled_export

    if args.box or args.voltage_limit is not None:
        raise FTCError("--period cannot be combined with --box or --voltage-limit")
    if args.derivative != "model":
        raise FTCError("--period certifies the model-based derivative only (--derivative model)")
    timing = Timing(args.period, args.dt, args.input_delay, args.measurement_delay)
    gains = load_gains(args.gains)
    params = load_params(args.params) if args.params else None
    ts = model_for_gains(gains, params)
    note = period_note(gains, timing.period)
    if note:
        print(f"warning: {note}")
    cert = certify_sampled(
        ts, gains, timing, observer=args.observer, kappa=kappa, min_decay=args.min_decay
    )
    heading = f"gains: {gains.name} (C: {gains.outputs}), sampled at {timing.period:g} s"
    return report(args, heading, cert.table(), cert.certified, lambda: sampled_export(cert))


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
    if args.period is not None:
        return run_sampled(args, kappa)
    if args.input_delay or args.measurement_delay:
        raise FTCError("--input-delay and --measurement-delay need --period")
    if args.voltage_limit is not None:
        return run_saturation(args, kappa)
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
    if gains.period is not None:
        heading += (
            f"\nnote: designed for a control period of {gains.period:g} s; this is the "
            f"continuous certificate (its Ts -> 0 limit), see --period {gains.period:g}"
        )
    return report(args, heading, cert.table(), cert.certified, lambda: export_payload(cert))
