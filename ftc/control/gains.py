"""The gains file: every matrix of the observer (7) and of the PID-FTTC law (8).

A gains file is JSON (schema in ``docs/gains.md``). Vertex-dependent matrices are stacked on
a leading vertex axis. The integral action is ``x_I' = H_int e_yr`` (``n_I`` channels,
``n_I <= p``) and enters (8) as ``K_I x_I``; the paper's form ``K_I int e_yr`` with a
vertex-independent K_I is the special case ``H_int = K_I``, ``K_I = 1``.

Besides the matrices a file carries ``name``, ``settings`` (what the gains were made for and
with: ``outputs``, ``model`` = ``"table1"`` or ``"printed"``, ``params`` of the design plant,
the design method and its settings) and ``provenance`` (``method``, ``solver``, ``status``,
``solve_time_s``, ``versions`` of the numerical libraries, ``created``, ``max_abs_gain`` and
the ``certificate`` summary); :data:`PROVENANCE_KEYS` lists the keys a design writes. Both are
free-form JSON objects: loading checks that they are objects, not their contents.

An optional ``anti_windup`` matrix ``E_aw`` (``nI x p``) is the static back-calculation
gain of the integral state under a voltage limit, ``x_I' = H_int e_yr + E_aw (u_c - u_f)``
with ``u_c = sat_V(u_f)`` (``docs/closed_loop.md``, "Actuator limits"); the paper has no
limit and no such term. Absent, :func:`anti_windup_gain` derives the classical choice from
``KI`` and :data:`TRACKING_TIME`.

An optional ``period`` [s] says the gains were designed for that control period
(``ftc design --period``, :mod:`ftc.synthesis.discrete_design`); absent, they are a
continuous design. The paper is continuous and has no such field.

The paper's printed gains (section 4.2) ship as :func:`paper_gains`. Departures from the
paper: K_I2 is not printed, K_I1 is used for both vertices; since then K_I1 = K_I2 the four
integrators of x_t = int e_t collapse exactly into one, x_I = K_I1 int e_yr.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ftc import FTCError
from ftc.files.atomic import write_json_atomic
from ftc.files.names import printable
from ftc.files.reading import read_json
from ftc.model.params import params_from_mapping

#: Matrix fields, with their shape in terms of (h vertices, n states, m outputs, p inputs,
#: nI integral channels).
MATRIX_SHAPES: dict[str, tuple[str, ...]] = {
    "C": ("m", "n"),
    "T1": ("n", "n"),
    "T2": ("n", "m"),
    "N": ("h", "n", "n"),
    "L": ("h", "n", "m"),
    "G": ("h", "n", "p"),
    "Phi": ("h", "p", "m"),
    "Gamma": ("p", "p"),
    "KP": ("h", "p", "m"),
    "KI": ("h", "p", "nI"),
    "KD": ("h", "p", "m"),
    "Kf": ("h", "p", "p"),
    "H_int": ("nI", "m"),
}
SCALAR_FIELDS = ("sigma",)
#: Optional matrix fields, with their shape: absent from a file means None.
OPTIONAL_SHAPES: dict[str, tuple[str, ...]] = {"anti_windup": ("nI", "p")}
#: Tracking time constant T_t [s] of the default back-calculation gain
#: (:func:`anti_windup_gain`): the integral's excess behind the limit decays as exp(-t/T_t).
TRACKING_TIME = 0.1
#: Largest magnitude of a gains entry (and of ``sigma``): the shipped and designed gains
#: stay below 100; beyond this the loop's products overflow long before they mean anything.
MAX_ENTRY = 1e9
#: What ``settings.model`` may say (``docs/gains.md``).
SETTINGS_MODELS = ("printed", "table1")

#: Provenance keys written by :func:`ftc.synthesis.design.design_gains` and
#: :func:`ftc.synthesis.theorem1.design_theorem1` (documented in ``docs/gains.md``).
PROVENANCE_KEYS = (
    "method",
    "solver",
    "status",
    "solve_time_s",
    "versions",
    "created",
    "max_abs_gain",
    "certificate",
)


@dataclass(frozen=True)
class Gains:
    """Observer (7) and controller (8) gains for an ``h``-vertex T-S model.

    Observer: ``z' = sum mu_i (N_i z + G_i u_f + L_i y + G_i fhat)`` (corrected form) or
    ``B_i fhat`` (printed form), ``xhat = z + T2 y``,
    ``fhat' = Gamma sum mu_i Phi_i (e_y' + sigma e_y)``.
    Controller: ``u_f = u + sum mu_j (KP_j e_yr + KI_j x_I + KD_j e_yr' - Kf_j fhat)``,
    ``x_I' = H_int e_yr`` (``+ anti_windup (u_c - u_f)`` under a voltage limit, see
    :func:`anti_windup_gain`; None: the default gain).
    """

    C: np.ndarray
    T1: np.ndarray
    T2: np.ndarray
    N: np.ndarray
    L: np.ndarray
    G: np.ndarray
    Phi: np.ndarray
    Gamma: np.ndarray
    sigma: float
    KP: np.ndarray
    KI: np.ndarray
    KD: np.ndarray
    Kf: np.ndarray
    H_int: np.ndarray
    name: str = "unnamed"
    anti_windup: np.ndarray | None = None
    #: Control period [s] the gains were designed for (None: a continuous design).
    period: float | None = None
    settings: dict[str, Any] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_gains(self)

    @property
    def outputs(self) -> str:
        """``"full"`` when C = I4, ``"partial"`` when C = [I3 0], else ``"custom"``."""
        if self.C.shape == (4, 4) and np.array_equal(self.C, np.eye(4)):
            return "full"
        if self.C.shape == (3, 4) and np.array_equal(self.C, np.eye(4)[:3]):
            return "partial"
        return "custom"

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"name": self.name}
        for key in MATRIX_SHAPES:
            out[key] = np.asarray(getattr(self, key)).tolist()
        out["sigma"] = float(self.sigma)
        if self.anti_windup is not None:
            out["anti_windup"] = np.asarray(self.anti_windup).tolist()
        if self.period is not None:
            out["period"] = float(self.period)
        out["settings"] = self.settings
        out["provenance"] = self.provenance
        return out


def check_gains(g: Gains) -> None:
    """Check shapes (consistent h, n, m, p, nI; none empty), entries (finite, at most
    :data:`MAX_ENTRY` in magnitude, not subnormal), ``sigma`` and nI <= p."""
    dims: dict[str, int] = {}
    fields = {**MATRIX_SHAPES, **OPTIONAL_SHAPES}
    for key, names in fields.items():
        if getattr(g, key) is None:
            continue
        arr = np.asarray(getattr(g, key))
        if arr.ndim != len(names):
            raise FTCError(
                f"gains field {key!r} has {arr.ndim} dimensions, expected {len(names)} "
                f"({' x '.join(names)})"
            )
        for axis, (dim, size) in enumerate(zip(names, arr.shape, strict=True)):
            if size == 0:
                raise FTCError(f"gains field {key!r} is empty on axis {axis} ({dim})")
            if dims.setdefault(dim, size) != size:
                raise FTCError(
                    f"gains field {key!r} has size {size} on axis {axis} ({dim}), "
                    f"but other fields give {dim} = {dims[dim]}"
                )
        if not np.all(np.isfinite(arr)):
            raise FTCError(f"gains field {key!r} contains a non-finite value")
        big = np.abs(arr)
        if big.max() > MAX_ENTRY:
            raise FTCError(
                f"gains field {key!r} has an entry of magnitude {big.max():.3g}, more than "
                f"{MAX_ENTRY:.0e}"
            )
        if np.any((big > 0) & (big < np.finfo(float).tiny)):
            raise FTCError(f"gains field {key!r} contains a subnormal value (below 2.2e-308)")
    s = g.sigma
    if not (
        isinstance(s, int | float)
        and not isinstance(s, bool)
        and math.isfinite(s)
        and np.finfo(float).tiny <= s <= MAX_ENTRY
    ):
        raise FTCError(
            f"gains field 'sigma'={s!r} must be a positive finite number (at most "
            f"{MAX_ENTRY:.0e}, not subnormal)"
        )
    if dims["nI"] > dims["p"]:
        raise FTCError(f"gains have {dims['nI']} integral channels but only {dims['p']} input(s)")
    t = g.period
    if t is not None and (
        isinstance(t, bool) or not isinstance(t, int | float) or not (0 < t <= 10.0)
    ):
        raise FTCError(f"gains field 'period'={t!r} must be a control period in (0, 10] s")


def gains_from_json(data: Any, source: str = "gains") -> Gains:
    """Build :class:`Gains` from parsed JSON, naming any missing or malformed key."""
    if not isinstance(data, dict):
        raise FTCError(f"{source}: expected a JSON object at the top level")
    missing = [k for k in (*MATRIX_SHAPES, *SCALAR_FIELDS) if k not in data]
    if missing:
        raise FTCError(f"{source}: missing key {missing[0]!r}")
    known = {*MATRIX_SHAPES, *OPTIONAL_SHAPES, *SCALAR_FIELDS, "name", "period", "settings",
             "provenance"}  # fmt: skip
    unknown = [k for k in data if k not in known]
    if unknown:
        raise FTCError(f"{source}: unknown key {unknown[0]!r}")
    kwargs: dict[str, Any] = {key: _numeric_array(source, key, data[key]) for key in MATRIX_SHAPES}
    for key in OPTIONAL_SHAPES:
        if key in data:
            kwargs[key] = _numeric_array(source, key, data[key])
    for key in ("settings", "provenance"):
        if key in data and not isinstance(data[key], dict):
            raise FTCError(f"{source}: key {key!r} must be a JSON object")
    _check_settings(source, data.get("settings", {}))
    sigma = data["sigma"]
    if isinstance(sigma, bool) or not isinstance(sigma, int | float):
        raise FTCError(f"{source}: key 'sigma'={sigma!r} is not a number")
    period = data.get("period")
    if period is not None and (isinstance(period, bool) or not isinstance(period, int | float)):
        raise FTCError(f"{source}: key 'period'={period!r} is not a number")
    if not isinstance(data.get("name", ""), str):
        raise FTCError(f"{source}: key 'name'={data['name']!r} must be a string")
    try:
        return Gains(
            sigma=_float(source, "sigma", sigma),
            name=str(data.get("name", Path(source).stem)),
            period=None if period is None else _float(source, "period", period),
            settings=dict(data.get("settings", {})),
            provenance=dict(data.get("provenance", {})),
            **kwargs,
        )
    except FTCError as exc:
        raise FTCError(f"{source}: {exc}") from None


def _float(source: str, key: str, x: int | float) -> float:
    try:
        return float(x)
    except OverflowError:  # a JSON integer beyond the float range
        raise FTCError(f"{source}: key {key!r} holds an integer beyond the float range") from None


def _numeric_array(source: str, key: str, value: Any) -> np.ndarray:
    """A rectangular nested list of JSON numbers as a float array.

    Booleans and strings are refused (``np.array`` would read ``true`` and ``"1.0"`` as
    1.0), and so are ragged rows; the number of dimensions is checked by
    :func:`check_gains`.
    """
    bad = f"{source}: key {key!r} is not a numeric array"
    shape: list[int] = []
    probe = value
    while isinstance(probe, list):
        shape.append(len(probe))
        if not probe:
            break
        probe = probe[0]
    level: list[Any] = [value]
    for size in shape:
        nxt: list[Any] = []
        for row in level:
            if not isinstance(row, list) or len(row) != size:
                raise FTCError(f"{bad} (rows of unequal length, or a number where a row belongs)")
            nxt.extend(row)
        level = nxt
    for x in level:
        if isinstance(x, bool) or not isinstance(x, int | float):
            raise FTCError(f"{bad}: it holds {x!r}, not a number")
    return np.array([_float(source, key, x) for x in level], dtype=float).reshape(shape)


def _check_settings(source: str, settings: Any) -> None:
    """The ``settings`` keys the tools act on: ``model`` and ``params`` (``docs/gains.md``)."""
    if not isinstance(settings, dict):
        return
    model = settings.get("model")
    if model is not None and model not in SETTINGS_MODELS:
        options = " or ".join(map(repr, SETTINGS_MODELS))
        raise FTCError(f"{source}: key 'settings.model'={model!r}: expected {options}")
    if "params" in settings:
        if not isinstance(settings["params"], dict):
            raise FTCError(f"{source}: key 'settings.params' must be a JSON object of parameters")
        try:
            params_from_mapping(settings["params"])
        except FTCError as exc:
            raise FTCError(f"{source}: key 'settings.params': {exc}") from None


def anti_windup_gain(g: Gains, tracking_time: float = TRACKING_TIME) -> np.ndarray:
    """The back-calculation gain ``E_aw`` (nI x p) of ``x_I' = H_int e_yr + E_aw (u_c - u_f)``.

    The gains file's ``anti_windup`` when it has one; otherwise the classical static
    back-calculation (Astrom and Hagglund): the integral's share of the command, ``K_I x_I``,
    tracks the saturation excess ``u_c - u_f`` with time constant ``T_t``,
    ``K_I E_aw = I / T_t``, so ``E_aw = pinv(mean_j KI_j) / T_t`` (the vertex mean of
    ``KI``; with the paper's ``KI_j = 1``, ``E_aw = 1 / T_t``). Not in the paper, which has
    no voltage limit.
    """
    if g.anti_windup is not None:
        return np.asarray(g.anti_windup, dtype=float)
    return np.linalg.pinv(np.asarray(g.KI).mean(axis=0)) / tracking_time


def period_note(g: Gains, period: float) -> str | None:
    """The warning for gains designed for one control period and run or certified at
    another (None when they match or the gains are a continuous design): not an error,
    the sampled-data certificate at ``period`` says whether they still hold."""
    if g.period is None or abs(g.period - period) <= 1e-12 * max(1.0, period):
        return None
    return (
        f"gains {g.name} were designed for a control period of {g.period:g} s, used here "
        f"at {period:g} s"
    )


def max_abs_gains(g: Gains) -> dict[str, float]:
    """Largest absolute entry of every matrix field (a quick look at gain sizes)."""
    return {key: float(np.abs(np.asarray(getattr(g, key))).max()) for key in MATRIX_SHAPES}


def load_gains(path: str | Path) -> Gains:
    """Load and check a gains file; the keyword ``paper`` gives :func:`paper_gains`."""
    if str(path) == "paper":
        return paper_gains()
    p = Path(path)
    data = read_json(p, "gains file")  # a regular file, UTF-8, JSON, not deeply nested
    return gains_from_json(data, source=printable(p))


def check_gains_file(where: str, path: str | Path) -> None:
    """Load the gains file a scenario or campaign names, so that a bad one is refused while
    the naming file is checked (the message names ``where``, the key, and the gains file)."""
    try:
        load_gains(path)
    except FTCError as exc:
        raise FTCError(f"{where}: {exc}") from None


def save_gains(gains: Gains, path: str | Path) -> None:
    """Write a gains file atomically."""
    write_json_atomic(path, gains.to_json())


def paper_gains() -> Gains:
    """The observer and controller gains printed in section 4.2 (C = I4).

    ``Kf`` is printed as scalars K_f1 = 4.7715, K_f2 = 4.4014; ``K_I2`` is not printed and
    ``K_I1`` stands for both vertices (see the module docstring).
    """
    n1 = np.diag([-1.9962, -1.9959, -1.9962, -1.9962])
    n2 = np.diag([-1.9959, -1.9958, -1.9959, -1.9959])
    l1 = np.array(
        [
            [0.9981, 0.5000, 0.0, 0.0],
            [-24.3000, 0.3730, 24.3000, 0.0],
            [0.0, 0.0, 0.9981, 0.5000],
            [0.9750, 0.0, -1.1400, 0.9981],
        ]
    )
    l2 = np.array(
        [
            [0.9980, 0.5000, 0.0, 0.0],
            [-24.3000, 0.3729, 24.3000, 0.0],
            [0.0, 0.0, 0.9980, 0.5000],
            [0.9750, 0.0, -1.0800, 0.9980],
        ]
    )
    g = np.array([[0.0], [10.8], [0.0], [0.0]])
    ki = np.array([[-0.0196, 0.0179, 0.0225, 0.0234]])
    return Gains(
        C=np.eye(4),
        T1=0.5 * np.eye(4),
        T2=0.5 * np.eye(4),
        N=np.stack([n1, n2]),
        L=np.stack([l1, l2]),
        G=np.stack([g, g]),
        Phi=np.array([[[0.0, 17.4156, 0.0, 0.0]], [[0.0, 17.7594, 0.0, 0.0]]]),
        Gamma=np.array([[1.0]]),
        sigma=2.0,
        KP=np.array([[[3.3281, 0.8310, -1.5013, 3.0854]], [[3.3004, 0.8133, -1.4455, 2.9962]]]),
        KI=np.ones((2, 1, 1)),
        KD=np.array([[[-0.1793, -0.0042, 0.0432, -0.0033]], [[-0.1781, -0.0039, 0.0432, -0.0029]]]),
        Kf=np.array([[[4.7715]], [[4.4014]]]),
        H_int=ki,
        name="paper",
        settings={
            "outputs": "full",
            "model": "printed",
            "note": "printed in section 4.2; K_I2 := K_I1",
        },
        provenance={"method": "printed", "source": "Elouni et al., section 4.2"},
    )
