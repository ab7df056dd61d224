"""Physical parameters of the single-link flexible joint robot (paper, Table 1).

Parameters are plain frozen data. They are validated when built, so that nothing
downstream ever sees an unknown name, a non-finite number or a non-positive inertia.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

from ftc import FTCError
from ftc.files.reading import read_toml as read_checked_toml

#: Meaning and unit of every parameter, in the order of Table 1 (g added).
DESCRIPTIONS: dict[str, str] = {
    "Jm": "motor (rotor) inertia [kg m^2]",
    "Jl": "link inertia about the joint axis [kg m^2]",
    "h": "distance from the axis to the link's centre of mass [m]",
    "m": "link mass [kg]",
    "k": "torsional spring constant [N m / rad]",
    "Bv": "viscous friction coefficient of the rotor [N m s / rad]",
    "Ktau": "amplifier gain [N m / V]",
    "g": "gravitational acceleration [m / s^2]",
}

#: Parameters that may be zero (a link without gravity, a rotor without friction).
NONNEGATIVE = frozenset({"Bv", "g", "h", "m"})

#: Range of the magnitude of a non-zero parameter value, in the units of
#: :data:`DESCRIPTIONS`: beyond it the plant's constants overflow or MuJoCo refuses the
#: model (its smallest mass or inertia is 1e-15), long after any physical robot.
MAGNITUDE = (1e-9, 1e9)


@dataclass(frozen=True)
class Params:
    """Physical parameters of equation (123), Table 1 values by default.

    Notes
    -----
    Table 1 labels ``Bv`` in N m/V; with (123) it multiplies omega_m, so its unit is
    N m s/rad. ``g`` is not printed; 9.81 reproduces the printed A_i.
    """

    Jm: float = 3.7e-3
    Jl: float = 9.3e-2
    h: float = 1.55e-2
    m: float = 2.04e-1
    k: float = 1.8e-1
    Bv: float = 4.6e-3
    Ktau: float = 8e-2
    g: float = 9.81

    def __post_init__(self) -> None:
        for f in fields(self):
            validate_value(f.name, getattr(self, f.name))
        if self.m * self.h**2 >= self.Jl:
            raise FTCError(
                f"parameter Jl={self.Jl!r} must exceed m*h^2={self.m * self.h**2:.6g} "
                "(the link's inertia about its own centre of mass would be negative)"
            )

    @property
    def mgh(self) -> float:
        """Gravity torque coefficient m*g*h [N m]."""
        return self.m * self.g * self.h

    @property
    def Jl_com(self) -> float:
        """Link inertia about its centre of mass, ``Jl - m h^2`` [kg m^2].

        ``Jl`` is about the joint axis (it divides the link equation of (123)); the MJCF
        inertial is about the centre of mass, hence the parallel-axis theorem
        (``docs/model.md``, section 3).
        """
        return self.Jl - self.m * self.h**2

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    def with_overrides(self, overrides: dict[str, Any]) -> Params:
        """Return a copy with the named fields replaced (names and values validated)."""
        check_names(overrides)
        return replace(self, **{k: _as_float(k, v) for k, v in overrides.items()})

    def scaled(self, factors: dict[str, float]) -> Params:
        """Return a copy with the named fields multiplied by the given factors."""
        check_names(factors)
        return replace(self, **{k: getattr(self, k) * _as_float(k, v) for k, v in factors.items()})


def check_names(values: dict[str, Any]) -> None:
    """Reject unknown parameter names with a message listing the known ones."""
    known = [f.name for f in fields(Params)]
    for name in values:
        if name not in known:
            raise FTCError(f"unknown parameter {name!r}; known parameters: {', '.join(known)}")


def _as_float(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise FTCError(f"parameter {name}={value!r} is not a number")
    try:
        return float(value)
    except OverflowError:
        raise FTCError(f"parameter {name}={value!r} is not finite") from None


def validate_value(name: str, value: Any) -> None:
    """Check one parameter value: a finite number, positive where physics needs it, and
    (when not zero) within :data:`MAGNITUDE`."""
    v = _as_float(name, value)
    if not math.isfinite(v):
        raise FTCError(f"parameter {name}={value!r} is not finite")
    if name in NONNEGATIVE:
        if v < 0:
            raise FTCError(f"parameter {name}={value!r} must be >= 0")
    elif v <= 0:
        raise FTCError(f"parameter {name}={value!r} must be > 0")
    lo, hi = MAGNITUDE
    if v != 0 and not lo <= v <= hi:
        zero = "0 or " if name in NONNEGATIVE else ""
        raise FTCError(f"parameter {name}={value!r} must be {zero}within [{lo:g}, {hi:g}]")


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, turning I/O and syntax errors, non-UTF-8 bytes, a path that is not
    a regular file and deep nesting into one-line :class:`FTCError`
    (:func:`ftc.files.reading.read_toml`)."""
    return read_checked_toml(path)


def params_from_mapping(values: dict[str, Any], base: Params | None = None) -> Params:
    """Build parameters from a mapping of overrides on top of ``base`` (Table 1)."""
    return (base or Params()).with_overrides(values)


def load_params(path: str | Path | None) -> Params:
    """Load parameters from a TOML file of ``name = value`` lines (or a ``[params]`` table).

    Fields not in the file keep their Table 1 value.
    """
    if path is None:
        return Params()
    data = read_toml(path)
    if "params" in data:
        if not isinstance(data["params"], dict):
            raise FTCError(f"{path}: 'params' must be a table ([params]), not a value")
        extra = [k for k in data if k != "params"]
        if extra:
            raise FTCError(f"{path}: unexpected top-level key {extra[0]!r} beside [params]")
        data = data["params"]
    try:
        return params_from_mapping(data)
    except FTCError as exc:
        raise FTCError(f"{path}: {exc}") from None
