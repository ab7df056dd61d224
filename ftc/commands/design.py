"""``ftc design``: certified observer and PID-FTTC gains by LMIs.

``--method lmi`` (default) is the separated design of :mod:`ftc.synthesis.design`;
``--method paper`` is Theorem 1 reconstructed (:mod:`ftc.synthesis.theorem1`). Either
result goes through the same certificate as ``ftc certify``; the certificate's summary is
stored in the gains file's provenance. Exit status (``ftc.errors``) 0 when the design is
certified with the requested decay rates; 3 when an LMI is infeasible or fails its numpy
re-check (nothing written), or when the design was computed but is not certified (the file
is still written, so that it can be inspected); 2 on bad input; 4 when ``--out`` cannot be
written.

``--box SPEC`` (the syntax of ``ftc certify --box``) designs gains certified over a box of
plants instead (:func:`ftc.synthesis.robust_design.design_box`): exit 0 when the whole box
is certified at ``--min-decay``; 3 when only a smaller box is (the gains of the largest
certified scale are written, and the scale and the binding constraint printed) or none.

``--period TS`` designs for a control period
(:func:`ftc.synthesis.discrete_design.design_for_period`, ``docs/sampled.md``): exit 0 when
the sampled-data certificate at ``TS`` reaches ``--decay-tracking``; the gains file
records ``period``.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from ftc import FTCError
from ftc.control.gains import save_gains
from ftc.errors import EXIT_DESIGN, EXIT_OK
from ftc.files.outdir import same_file
from ftc.model.params import load_params


def _vector(text: str, name: str) -> np.ndarray:
    try:
        vals = [float(v) for v in text.replace(";", ",").split(",") if v.strip()]
    except ValueError:
        raise FTCError(f"{name} {text!r}: expected comma-separated numbers") from None
    if not vals or not np.all(np.isfinite(vals)):
        raise FTCError(f"{name} {text!r}: expected finite comma-separated numbers")
    return np.array(vals)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the options of ``ftc design``."""
    from ftc.synthesis.design import DEFAULTS

    parser.add_argument(
        "--outputs",
        choices=("full", "partial"),
        default="full",
        help="full: C = I4 (default); partial: C = [I3 0], omega_l not measured",
    )
    parser.add_argument("--out", metavar="GAINS", help="write the gains file (JSON) here")
    parser.add_argument("--params", metavar="FILE", help="TOML file of the design plant")
    parser.add_argument(
        "--method",
        choices=("lmi", "paper"),
        default="lmi",
        help="lmi: separated certified design (default); paper: Theorem 1 reconstructed",
    )
    parser.add_argument(
        "--decay-tracking",
        type=float,
        default=DEFAULTS["decay_tracking"],
        metavar="RATE",
        help="required decay rate of the tracking loop [1/s] (default %(default)s)",
    )
    parser.add_argument(
        "--decay-observer",
        type=float,
        default=DEFAULTS["decay_observer"],
        metavar="RATE",
        help="required decay rate of the observer/fault-estimation loop [1/s] "
        "(default %(default)s)",
    )
    parser.add_argument(
        "--sigma", type=float, default=DEFAULTS["sigma"], help="sigma of (7) (default 2)"
    )
    parser.add_argument(
        "--gamma", type=float, default=DEFAULTS["Gamma"], help="learning rate Gamma (default 1)"
    )
    parser.add_argument(
        "--kd",
        metavar="K1,..,Km",
        help="fixed derivative gain K_D (full outputs only; default 0)",
    )
    parser.add_argument(
        "--h-int",
        metavar="H1,..,Hm",
        help="integral channel H_int (default: the link angle, 0,0,1,0)",
    )
    parser.add_argument(
        "--partial-method",
        choices=("derivative", "structural"),
        default="derivative",
        help="partial outputs: derivative = omega_l through the D term on theta_l "
        "(default); structural = block-diagonal Lyapunov variable (infeasible here, "
        "reported with the reason)",
    )
    parser.add_argument(
        "--observer-design",
        choices=("matched", "eta"),
        default="matched",
        help="matched: N close to -sigma I and a fast, low-noise fault channel (default); "
        "eta: minimum-gain observer in the eta coordinates",
    )
    parser.add_argument(
        "--fault-bandwidth",
        type=float,
        default=DEFAULTS["fault_bandwidth"],
        metavar="RATE",
        help="rate of the fault-estimation channel, matched design [1/s] (default %(default)g)",
    )
    parser.add_argument(
        "--kappa",
        type=float,
        default=DEFAULTS["kappa"],
        help="bound on the Lyapunov variables' condition number (default %(default)g)",
    )
    parser.add_argument(
        "--max-gain",
        type=float,
        default=DEFAULTS["max_gain"],
        help="refuse designs with a larger gain entry (default %(default)g)",
    )
    parser.add_argument(
        "--box",
        metavar="SPEC",
        help="design over a box of plants (TOML file or inline, as ftc certify --box): "
        "tracking LMI over the ratio polytope, certified by the robust certificate",
    )
    parser.add_argument(
        "--polytope",
        choices=("hull", "box"),
        default="hull",
        help="with --box: ratio polytope of the design and its certificate (default hull)",
    )
    parser.add_argument(
        "--min-decay",
        type=float,
        default=None,
        metavar="RATE",
        help="with --box: decay rate [1/s] the error loop must reach on every plant of the "
        "box (default 0.3)",
    )
    add_period_options(
        parser,
        "design for this control period [s]: discrete tracking LMI at TS, the observer's "
        "fault channel limited for it (docs/sampled.md); the gains file records the period",
    )
    parser.add_argument(
        "--margin",
        type=float,
        default=DEFAULTS["design_margin"],
        help="design for (1 + margin) times the required rates (default %(default)s)",
    )


def add_period_options(parser: Any, help_period: str) -> None:
    """``--period TS`` and ``--dt DT`` (seconds) on a parser or argument group, shared by
    ``ftc design`` and ``ftc certify``."""
    parser.add_argument("--period", type=float, metavar="TS", help=help_period)
    parser.add_argument(
        "--dt", type=float, default=1e-3, help="with --period: physics step [s] (default 1e-3)"
    )


def _write(gains: Any, args: argparse.Namespace, ok: bool) -> int:
    """Write the gains file when ``--out`` is given; the exit status of the verdict."""
    if args.out:
        save_gains(gains, args.out)
        print(f"gains written to {args.out}")
    return EXIT_OK if ok else EXIT_DESIGN


def _observer_settings(args: argparse.Namespace) -> dict[str, Any]:
    """The settings ``--method lmi`` and ``--box`` pass alike to the design."""
    return {
        "decay_observer": args.decay_observer,
        "design_margin": args.margin,
        "sigma": args.sigma,
        "Gamma": args.gamma,
        "kappa": args.kappa,
        "max_gain": args.max_gain,
        "observer_design": args.observer_design,
        "fault_bandwidth": args.fault_bandwidth,
    }


def run(args: argparse.Namespace) -> int:
    from ftc.model.ts import build_ts_model
    from ftc.synthesis.certificate import certify
    from ftc.synthesis.design import design_gains

    if args.out and args.params and same_file(args.out, args.params):
        raise FTCError(f"--out {args.out} is the --params file {args.params}; choose another file")
    if args.period is not None:
        return run_period(args)
    if args.box is not None:
        return run_box(args)
    if args.min_decay is not None:
        raise FTCError("--min-decay applies to --box designs only")
    params = load_params(args.params)
    ts = build_ts_model(params, args.outputs)
    m = ts.C.shape[0]
    t0 = time.perf_counter()
    if args.method == "paper":
        from ftc.synthesis.theorem1 import design_theorem1

        if args.kd or args.h_int:
            raise FTCError("--kd and --h-int do not apply to --method paper")
        gains = design_theorem1(ts, sigma=args.sigma, Gamma=args.gamma, params=params)
        min_decay, min_obs = 0.0, 0.0
    else:
        kd = None if args.kd is None else _vector(args.kd, "--kd").reshape(1, -1)
        h_int = None if args.h_int is None else _vector(args.h_int, "--h-int").reshape(-1, m)
        if kd is not None and kd.shape[1] != m:
            raise FTCError(f"--kd has {kd.shape[1]} entries, C has {m} outputs")
        gains = design_gains(
            ts,
            decay_tracking=args.decay_tracking,
            H_int=h_int,
            KD=kd,
            partial=args.partial_method,
            params=params,
            **_observer_settings(args),
        )
        min_decay, min_obs = args.decay_tracking, args.decay_observer
    t_design = time.perf_counter() - t0
    cert = certify(ts, gains, min_decay=min_decay)
    ok = cert.certified and (cert.estimation_decay or 0.0) >= min_obs
    gains.provenance["certificate"] = cert.summary()
    print(f"design ({args.method}, outputs={args.outputs}) in {t_design:.3f} s")
    for key, val in gains.provenance.get("max_abs_gain", {}).items():
        print(f"  max |{key}| = {val:.4g}")
    print(cert.table())
    if cert.certified and not ok:
        print(
            f"verdict: not certified: estimation decay {cert.estimation_decay:.4f} 1/s "
            f"< required {min_obs:g} 1/s"
        )
    return _write(gains, args, ok)


def run_box(args: argparse.Namespace) -> int:
    """``ftc design --box SPEC``: :func:`ftc.synthesis.robust_design.design_box`."""
    from ftc.config.box import load_box
    from ftc.model.ts import build_ts_model
    from ftc.synthesis.robust_design import TARGET_DECAY, design_box, design_table

    if args.method != "lmi":
        raise FTCError("--box designs with --method lmi only")
    for flag, val in (("--kd", args.kd), ("--h-int", args.h_int)):
        if val is not None:
            raise FTCError(
                f"{flag} does not apply to --box (the box design sets the tracking gains)"
            )
    if args.partial_method != "derivative":
        raise FTCError("--box designs partial outputs with --partial-method derivative only")
    target = TARGET_DECAY if args.min_decay is None else args.min_decay
    if not (np.isfinite(target) and target > 0):
        raise FTCError(f"--min-decay {args.min_decay!r} must be a positive decay rate [1/s]")
    if args.out:
        for flag, src in (("--params", args.params), ("--box", args.box)):
            if src and "=" not in src and same_file(args.out, src):
                raise FTCError(f"--out {args.out} is the {flag} file {src}; choose another file")
    box = load_box(args.box)
    params = load_params(args.params)
    ts = build_ts_model(params, args.outputs)
    res = design_box(
        ts, box, params, min_decay=target, polytope=args.polytope, **_observer_settings(args)
    )
    print(design_table(res, target))
    if res.gains is not None and args.out:
        save_gains(res.gains, args.out)
        print(f"gains written to {args.out}")
    return EXIT_OK if res.target_met else EXIT_DESIGN


def run_period(args: argparse.Namespace) -> int:
    """``ftc design --period TS``: :func:`ftc.synthesis.discrete_design.design_for_period`."""
    from ftc.model.ts import build_ts_model
    from ftc.synthesis.certificate import certify
    from ftc.synthesis.sampled import Timing

    for flag, val in (("--box", args.box), ("--kd", args.kd), ("--min-decay", args.min_decay)):
        if val is not None:
            raise FTCError(f"{flag} does not apply to a design for a period (--period)")
    if args.method != "lmi":
        raise FTCError("--period designs with --method lmi only")
    if args.partial_method != "derivative":
        raise FTCError("--period designs partial outputs with --partial-method derivative only")
    Timing(args.period, args.dt)  # a bad period is refused before any LMI
    from ftc.synthesis.discrete_design import design_for_period

    params = load_params(args.params)
    ts = build_ts_model(params, args.outputs)
    m = ts.C.shape[0]
    h_int = None if args.h_int is None else _vector(args.h_int, "--h-int").reshape(-1, m)
    t0 = time.perf_counter()
    gains, cert = design_for_period(
        ts,
        args.period,
        args.dt,
        decay_tracking=args.decay_tracking,
        H_int=h_int,
        partial=args.partial_method,
        params=params,
        **_observer_settings(args),
    )
    t_design = time.perf_counter() - t0
    cont = certify(ts, gains)
    gains.provenance["certificate"] = cont.summary()
    fb = gains.settings["period_design"]["fault_bandwidth"]
    print(
        f"design for a period of {args.period:g} s (outputs={args.outputs}) in {t_design:.3f} s; "
        f"fault bandwidth {fb:g} 1/s"
    )
    rate = "none" if cont.decay_rate is None else f"{cont.decay_rate:.4f} 1/s"
    print(f"continuous certificate of these gains: {rate}")
    print(cert.table())
    ok = cert.certified and (cert.decay_rate or 0.0) >= args.decay_tracking
    if cert.certified and not ok:
        print(
            f"verdict: not met: sampled rate {cert.decay_rate:.4f} 1/s < required "
            f"{args.decay_tracking:g} 1/s"
        )
    return _write(gains, args, ok)
