"""``ftc model``: the T-S model of section 4.1 built from physical parameters.

With ``--json`` it prints one JSON object::

    {"params": {...}, "premise": {"lo": .., "hi": ..},
     "vertices": [{"A": [[..]], "B": [[..]], "R": [[..]]}, ...], "C": [[..]]}

vertex 1 being xi at its upper bound, as in the paper. Without it, a readable summary:
the parameters, the premise and its sector, every vertex (A_i, B_i, R_i and the open-loop
eigenvalues of A_i), C, and a check of the MuJoCo plant compiled from the same
parameters (its linearisation at rest against vertex 1, :mod:`ftc.model.linearise`).

Parameters come from Table 1, then ``--params FILE`` (TOML), then ``--set NAME=VALUE``
(each value is read as a TOML number, so ``nan`` and ``inf`` are rejected exactly as in
the file). ``--printed`` shows the matrices as printed in the paper instead.
"""

from __future__ import annotations

import argparse
import json
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from ftc import FTCError
from ftc.model.linearise import REST_VERTEX, linearise_at_rest, vertex_mismatch
from ftc.model.params import DESCRIPTIONS, Params, load_params, params_from_mapping
from ftc.model.plant import DEFAULT_MJCF, PlantSettings, load_model
from ftc.model.ts import TSModel, build_ts_model, printed_ts_model


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the options of ``ftc model``."""
    parser.add_argument(
        "--params",
        metavar="FILE",
        help="TOML file of physical parameters (top-level 'Jm = ...' keys or a [params] "
        "table); fields not given keep their Table 1 value",
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        metavar="NAME=VALUE",
        action="append",
        default=[],
        help="override one parameter after --params (repeatable), e.g. --set m=0.2448",
    )
    parser.add_argument(
        "--outputs",
        choices=("full", "partial"),
        default="full",
        help="output matrix: full = I4 (what the printed gains use, default), "
        "partial = [I3 0] (the printed C)",
    )
    parser.add_argument(
        "--printed",
        action="store_true",
        help="show the vertex matrices exactly as printed in section 4.1 (3-digit "
        "rounding) instead of building them from the parameters",
    )
    parser.add_argument(
        "--mjcf",
        metavar="FILE",
        help=f"MJCF model of the plant to check against vertex 1 (default {DEFAULT_MJCF.name})",
    )
    parser.add_argument("--json", action="store_true", help="print the model as one JSON object")


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """Turn ``NAME=VALUE`` strings into a mapping, each value parsed as a TOML value.

    Parameters
    ----------
    items
        Strings as given on the command line.

    Returns
    -------
    dict
        Parameter name -> parsed value (validated later, like a TOML file's values).

    Raises
    ------
    FTCError
        If an item has no ``=``, an empty name, or a value that is not valid TOML.
    """
    out: dict[str, Any] = {}
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise FTCError(f"--set {item!r}: expected NAME=VALUE, e.g. --set m=0.2448")
        try:
            out[name] = tomllib.loads(f"v = {value.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            raise FTCError(f"--set {item!r}: {value.strip()!r} is not a number") from None
    return out


def resolve_params(path: str | None, overrides: list[str]) -> Params:
    """Table 1, then the TOML file ``path``, then the ``--set`` overrides (all validated)."""
    params = load_params(path)
    extra = parse_overrides(overrides)
    if extra:
        try:
            params = params_from_mapping(extra, base=params)
        except FTCError as exc:
            raise FTCError(f"--set: {exc}") from None
    return params


def model_payload(params: Params, ts: TSModel) -> dict[str, Any]:
    """The JSON object printed by ``ftc model --json``.

    Parameters
    ----------
    params
        Physical parameters the model was built from.
    ts
        The T-S model; ``ts.A[0]`` is vertex 1 (xi at its upper bound).

    Returns
    -------
    dict
        ``{"params", "premise": {"lo", "hi"}, "vertices": [{"A", "B", "R"}, ...], "C"}``.
    """
    return {
        "params": params.to_dict(),
        "premise": {"lo": float(ts.lo), "hi": float(ts.hi)},
        "vertices": [
            {"A": ts.A[i].tolist(), "B": ts.B[i].tolist(), "R": ts.R[i].tolist()}
            for i in range(ts.n_vertices)
        ],
        "C": ts.C.tolist(),
    }


def _fmt(v: float) -> str:
    return f"{v: .5g}"


def _matrix(name: str, M: np.ndarray, indent: str = "  ") -> list[str]:
    cells = [[_fmt(v) for v in row] for row in np.atleast_2d(M)]
    width = max(len(c) for row in cells for c in row)
    lines = []
    for r, row in enumerate(cells):
        label = f"{name} =" if r == 0 else ""
        lines.append(f"{indent}{label:<8}[ " + "  ".join(c.rjust(width) for c in row) + " ]")
    return lines


def eigenvalue_text(M: np.ndarray) -> str:
    """Eigenvalues of ``M``, conjugate pairs written once as ``a +/- bj``, fastest first."""
    parts = []
    for v in sorted(np.linalg.eigvals(M), key=lambda v: (v.real, -v.imag)):
        if abs(v.imag) <= 1e-12 * max(1.0, abs(v)):
            parts.append(f"{v.real:.4g}")
        elif v.imag > 0:
            parts.append(f"{v.real:.4g} +/- {v.imag:.4g}j")
    return ", ".join(parts)


def summary(params: Params, ts: TSModel, source: str, plant_check: str) -> str:
    """Readable description of the model (what ``ftc model`` prints without --json)."""
    lines = ["T-S model of the single-link flexible joint robot (paper section 4.1, (123))"]
    lines.append(f"parameters: {source}")
    default = Params().to_dict()
    for name, value in params.to_dict().items():
        mark = "" if value == default[name] else f"   (Table 1: {default[name]:g})"
        lines.append(f"  {name:<5} {value:<12.6g} {DESCRIPTIONS[name]}{mark}")
    lines.append(f"  m*g*h = {params.mgh:.6g} N m,  J_l - m*h^2 = {params.Jl_com:.6g} kg m^2")
    a, b = ts.premise.sector
    lines.append(
        f"premise: xi = {ts.premise.name} on x{ts.premise.index + 1} in [{a:.6g}, {b:.6g}]"
        f"  ->  xi in [lo, hi] = [{ts.lo:.6g}, {ts.hi:.6g}]"
    )
    lines.append("  mu_1 = (xi - lo)/(hi - lo) (vertex 1: xi = hi),  mu_2 = 1 - mu_1")
    for i in range(ts.n_vertices):
        xi_i = ts.hi if i == 0 else ts.lo
        lines.append(f"vertex {i + 1} (xi = {xi_i:.6g}):")
        lines += _matrix(f"A_{i + 1}", ts.A[i])
        lines += _matrix(f"B_{i + 1}", ts.B[i].T)
        lines[-1] += "^T"
        lines += _matrix(f"R_{i + 1}", ts.R[i].T)
        lines[-1] += "^T"
        lines.append(f"  open-loop eigenvalues of A_{i + 1}: {eigenvalue_text(ts.A[i])}")
    outputs = "full, I4" if ts.C.shape[0] == 4 else "partial, [I3 0]: omega_l not measured"
    lines.append(f"output matrix C ({outputs}):")
    lines += _matrix("C", ts.C)
    lines.append(plant_check)
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Build the model, check the plant compiles from the same parameters, print it."""
    if args.printed and (args.params or args.overrides):
        raise FTCError("--printed shows the paper's fixed matrices; it takes no --params/--set")
    params = resolve_params(args.params, args.overrides)
    if args.printed:
        ts = printed_ts_model(outputs=args.outputs)
        source = "Table 1; matrices as printed in section 4.1 (not rebuilt from them)"
    else:
        ts = build_ts_model(params, outputs=args.outputs)
        parts = ["Table 1"]
        if args.params:
            parts.append(f"overridden by {args.params}")
        if args.overrides:
            parts.append("--set " + " ".join(args.overrides))
        source = ", ".join(parts)
    mjcf = Path(args.mjcf) if args.mjcf else DEFAULT_MJCF
    model = load_model(params, PlantSettings(), mjcf=mjcf)
    if args.json:
        print(json.dumps(model_payload(params, ts)))
        return 0
    err = vertex_mismatch(linearise_at_rest(model), ts)[REST_VERTEX]
    plant_check = (
        f"MuJoCo plant {mjcf} (same parameters): its linearisation at rest differs from "
        f"(A_{REST_VERTEX + 1}, B_{REST_VERTEX + 1}) above by at most {err:.2g}"
    )
    print(summary(params, ts, source, plant_check))
    return 0
