"""Parameter boxes for the robust certificate: relative factors on Table 1 parameters.

A box spec is a TOML file or the same keys inline (``ftc certify G --box "all = 0.2"``).
Each key names a parameter of :class:`ftc.model.params.Params` and gives its range as
factors of the nominal value:

* a number ``r`` (``0 <= r < 1``): the factors ``[1 - r, 1 + r]`` (``k = 0.2`` is
  ``k`` within +-20 %);
* a pair ``[lo, hi]`` with ``0 < lo <= hi``: the factors themselves (``m = [0.9, 1.5]``).

``all = r`` applies to every Table 1 parameter (``Jm, Jl, h, m, k, Bv, Ktau``; ``g``, not in
Table 1, only when named), and named keys override it. ``description`` is a free string.
Every corner of the box must be a valid plant (positive inertias, ``Jl > m h^2``), which is
checked here, before any LMI. See ``docs/design.md``, "Robust certificate over a parameter
box".
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from itertools import product
from pathlib import Path
from typing import Any

from ftc import FTCError
from ftc.config import checks
from ftc.files.reading import path_kind, read_toml
from ftc.model.params import DESCRIPTIONS, Params

#: The polytopes a box maps to in the robust certificate (``ftc certify --box --polytope``):
#: the box of the loop's ratios, or the hull of the ratios at the box's corners
#: (docs/design.md, "Robust certificate over a parameter box").
POLYTOPES = ("box", "hull")

#: The parameters printed in Table 1 (``all`` covers these; ``g`` only when named).
TABLE1 = ("Jm", "Jl", "h", "m", "k", "Bv", "Ktau")


@dataclass(frozen=True)
class ParamBox:
    """Ranges of relative factors on physical parameters (1.0 where not given).

    Attributes
    ----------
    factors
        Parameter name -> ``(lo, hi)`` factor of its nominal value.
    description
        Free text from the spec.
    source
        Where the spec came from (a file name or ``"inline"``).
    """

    factors: dict[str, tuple[float, float]]
    description: str = ""
    source: str = "inline"
    spec: dict[str, Any] = field(default_factory=dict, repr=False)

    def scaled(self, s: float) -> ParamBox:
        """The box with every half-width in log scale multiplied by ``s`` (``s = 1``: this
        box; ``s = 0``: the nominal point). Used for the bisection on the box's size."""
        out = {}
        for name, (lo, hi) in self.factors.items():
            out[name] = (lo**s, hi**s)
        return ParamBox(out, f"{self.description} (scale {s:g})", self.source, self.spec)

    def corners(self, nominal: Params) -> list[Params]:
        """Every corner of the box around ``nominal`` (``2^d`` for ``d`` non-degenerate
        parameters)."""
        names = [n for n, (lo, hi) in self.factors.items() if hi > lo]
        ranges = [self.factors[n] for n in names]
        return [nominal.scaled(dict(zip(names, c, strict=True))) for c in product(*ranges)]

    def label(self) -> str:
        """Short human-readable description, e.g. ``Jm x[0.8, 1.2], k x[0.8, 1.2]``."""
        parts = [f"{n} x[{lo:g}, {hi:g}]" for n, (lo, hi) in self.factors.items() if hi > lo]
        return ", ".join(parts) if parts else "the nominal point"

    def to_json(self) -> dict[str, Any]:
        return {
            "factors": {n: [lo, hi] for n, (lo, hi) in self.factors.items()},
            "description": self.description,
            "source": self.source,
        }


def _range(where: str, v: Any) -> tuple[float, float]:
    if isinstance(v, list):
        if len(v) != 2:
            raise FTCError(f"{where}={v!r}: expected [lo, hi] factors (two numbers)")
        lo = checks.number(f"{where}[0]", v[0], positive=True)
        hi = checks.number(f"{where}[1]", v[1], positive=True)
        if lo > hi:
            raise FTCError(f"{where}={v!r}: lo must be <= hi")
        if not (1e-3 <= lo and hi <= 1e3):
            raise FTCError(f"{where}={v!r}: factors must lie within [1e-3, 1e3]")
        return float(lo), float(hi)
    r = checks.number(where, v, nonnegative=True)
    if r >= 1:
        raise FTCError(f"{where}={v!r}: a relative half-width must be < 1 (or give [lo, hi])")
    return 1.0 - float(r), 1.0 + float(r)


def parse_box(data: dict[str, Any], source: str = "inline") -> ParamBox:
    """Build a :class:`ParamBox` from a parsed spec (see the module docstring)."""
    where = "--box" if source == "inline" else source
    checks.table(where, data, {"all", "description", *DESCRIPTIONS})
    factors: dict[str, tuple[float, float]] = {}
    if "all" in data:
        rng = _range(f"{where + ': ' if where else ''}all", data["all"])
        factors.update({n: rng for n in TABLE1})
    for name in DESCRIPTIONS:
        if name in data:
            factors[name] = _range(f"{where + ': ' if where else ''}{name}", data[name])
    desc = checks.text("description", data.get("description", ""))
    if not factors:
        raise FTCError(f"{source}: the box names no parameter (e.g. all = 0.2, k = [0.8, 1.2])")
    return ParamBox(factors, desc, source, dict(data))


def load_box(spec: str) -> ParamBox:
    """A box from a TOML file, or from inline TOML keys (``"all = 0.2, k = [0.5, 1.5]"``)."""
    kind = path_kind(spec) if "=" not in spec else "inline"
    if kind == "inline":
        try:
            data = tomllib.loads(f"box = {{{spec}}}")["box"]
        except tomllib.TOMLDecodeError as exc:
            raise FTCError(f"--box {spec!r}: neither a file nor inline TOML keys ({exc})") from None
        return parse_box(data, "inline")
    return parse_box(read_toml(Path(spec), "box file"), str(spec))


def check_corners(box: ParamBox, nominal: Params) -> list[Params]:
    """The box's corners around ``nominal``, each a valid plant (else a one-line error)."""
    try:
        return box.corners(nominal)
    except FTCError as exc:
        raise FTCError(f"box {box.label()}: a corner is not a valid plant: {exc}") from None
