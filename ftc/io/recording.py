"""Rerun recordings (.rrd) of a run, written headlessly, in columns, atomically.

:func:`write_recording` turns one run's trajectory table (:mod:`ftc.sim.trajectory`), its
metadata and its model-mismatch series (:mod:`ftc.sim.mismatch`) into one ``.rrd`` file that
the Rerun viewer opens offline (``rerun FILE.rrd``). Nothing is logged step by step: every
series goes in with one ``send_columns`` call on a single ``time`` timeline of integer
nanoseconds (``t = k dt`` rounded to the nanosecond, so no stamp is truncated).

Entity paths (stable; see ``docs/recording.md`` for units and meaning)::

    /robot                      view coordinates (MuJoCo world: right-handed, z up)
    /robot/base/<geom>          static geoms of the world body (the motor housing)
    /robot/rotor, /robot/link   rotation about the joint axis (+y) by theta_m / theta_l
    /robot/<body>/<geom>        each body's geoms (type, size, pose, colour from MuJoCo)
    /states/<state>             plant, reference, estimate     (state in theta_m, omega_m,
                                                                theta_l, omega_l)
    /fault                      f, fhat                        [V]
    /control                    u, u_f, u_act                  [V]
    /memberships                mu_1, mu_2                     [-]
    /premise                    xi, in_sector                  [-]
    /disturbance                d                              [-]
    /mismatch/shadow            theta_m, omega_m, theta_l, omega_l  x_shadow - x
    /mismatch/residual          same, one-step prediction residuals
    /mismatch/design/shadow     same against the nominal design model
    /mismatch/design/residual
    /other/<column>             any further trajectory column
    /events                     text log: fault onset / end, divergence, sector crossings
    /run/info                   text document: scenario, dt, parameters, R, summary

An entity holding several series has one scalar per series in each row (a multi-instance
``Scalars``); the static ``SeriesLines`` names them, in the order listed. One entity per
group costs one row id and one time stamp per row for the group instead of per series
(``docs/recording.md`` gives the time saved). Scalars are stored as float64 (read back
exactly); the robot's rotations are stored as float32 quaternions (about 1e-7 rad).

Atomicity: rerun encodes the recording into memory (``rr.binary_stream``; closing the
stream writes the footer); ftc then writes those bytes to a hidden temporary name in the
destination directory (``.<name>.<pid>.<random>.rrd-partial``), fsyncs it, checks its size
and renames it onto the final name with :func:`os.replace` (:func:`ftc.files.atomic.atomic_write`).
A write error (e.g. ENOSPC, disk full) is an :class:`OSError` naming the final path, never
a message in rerun's log; on any exception, including KeyboardInterrupt, the temporary
file is removed and nothing appears under the final name. A process killed with SIGKILL
while the bytes are being written cannot clean up: its temporary file stays behind (never
under the final name); :func:`stale_temporaries` finds such leftovers.
"""

from __future__ import annotations

import math
import os
import uuid
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from rerun.error_utils import catch_and_log_exceptions

from ftc import FTCError, __version__
from ftc.files.atomic import write_bytes_atomic
from ftc.model.params import Params
from ftc.provenance import versions, viewer_requirement
from ftc.sim.trajectory import COLUMNS, STATE

#: Name of the one timeline (a duration, integer nanoseconds).
TIMELINE = "time"

#: Suffix of temporary files; the full name is ``.<name>.<pid>.<hex>`` + this.
TEMP_SUFFIX = ".rrd-partial"

#: Entity path -> (series name, trajectory column), for the trajectory table.
TRAJECTORY_ENTITIES: dict[str, tuple[tuple[str, str], ...]] = {
    **{
        f"/states/{s}": (("plant", s), ("reference", f"ref_{s}"), ("estimate", f"est_{s}"))
        for s in STATE
    },
    "/fault": (("f", "f"), ("fhat", "fhat")),
    "/control": (("u", "u"), ("u_f", "u_f"), ("u_act", "u_act")),
    "/memberships": (("mu_1", "mu_1"), ("mu_2", "mu_2")),
    "/premise": (("xi", "xi"), ("in_sector", "in_sector")),
    "/disturbance": (("d", "d"),),
}

#: Bodies drawn in the 3D view, with the entity they are drawn under.
ROBOT_BODIES = {"rotor": "/robot/rotor", "link": "/robot/link"}
#: The translucent reference robot: the same bodies driven by the reference model's angles.
REFERENCE_ROBOT = "/robot/reference"
#: The reference robot's geoms are drawn this much larger in every size [m] (a sleeve
#: around the plant's geoms: where the plant pokes out, it does not track).
REFERENCE_INFLATE = 0.0015
#: Colour of the reference robot (the reference's colour in the plots), translucent.
REFERENCE_RGBA = (230, 159, 0, 90)

#: Units of the trajectory's signals, shown in every series name as ``"<name> [<unit>]"``.
UNITS: dict[str, str] = {
    "theta_m": "rad", "omega_m": "rad/s", "theta_l": "rad", "omega_l": "rad/s",
    "f": "V", "fhat": "V", "u": "V", "u_f": "V", "u_act": "V",
    "mu_1": "-", "mu_2": "-", "xi": "-", "in_sector": "-", "d": "-",
}  # fmt: skip

#: Errors drawn as errors: entity -> (series name, minuend column, subtrahend column).
ERROR_ENTITIES: dict[str, tuple[tuple[str, str, str], ...]] = {
    "/errors/tracking/angles": (("theta_m", "theta_m", "ref_theta_m"),
                                ("theta_l", "theta_l", "ref_theta_l")),
    "/errors/tracking/rates": (("omega_m", "omega_m", "ref_omega_m"),
                               ("omega_l", "omega_l", "ref_omega_l")),
    "/errors/estimation/angles": (("theta_m", "est_theta_m", "theta_m"),
                                  ("theta_l", "est_theta_l", "theta_l")),
    "/errors/estimation/rates": (("omega_m", "est_omega_m", "omega_m"),
                                 ("omega_l", "est_omega_l", "omega_l")),
    "/errors/fault": (("fhat - f", "fhat", "f"),),
}  # fmt: skip

#: Root of the log10 copies of the model-mismatch entities (``/log10/mismatch/...``).
LOG10_ROOT = "/log10"
#: ``log10 max(|e|, LOG10_FLOOR)``: an exact zero is drawn at log10 of this.
LOG10_FLOOR = 1e-20

#: Okabe-Ito colours (distinguishable with colour-blindness), readable on a dark background.
SKY, ORANGE, GREEN, VERMILLION = (86, 180, 233), (230, 159, 0), (0, 158, 115), (213, 94, 0)
PURPLE, YELLOW, BLUE, GREY = (204, 121, 167), (240, 228, 66), (0, 114, 178), (190, 190, 190)
PALETTE = (SKY, ORANGE, GREEN, VERMILLION, PURPLE, YELLOW, BLUE, GREY)
#: Line widths [UI points] by series name (default 1.5): the plant drawn widest and first,
#: so that the reference and the estimate drawn over it leave it visible.
WIDTHS = {"plant": 3.0, "reference": 2.0, "estimate": 1.0}
#: Colour of a series by its name (a name not listed, or taken in its plot, gets the next
#: free colour of :data:`PALETTE`): never two series of one plot in one colour.
COLOURS: dict[str, tuple[int, int, int]] = {
    "plant": SKY, "reference": ORANGE, "estimate": PURPLE,
    "f": VERMILLION, "fhat": SKY, "fhat - f": PURPLE,
    "u": GREY, "u_f": ORANGE, "u_act": SKY,
    "mu_1": ORANGE, "mu_2": SKY, "xi": ORANGE, "in_sector": GREEN, "d": GREY,
    "theta_m": VERMILLION, "omega_m": YELLOW, "theta_l": SKY, "omega_l": GREEN,
}  # fmt: skip

_LEVELS = {
    "WARNING": "WARN",
    "FATAL": "CRITICAL",
    "ERR": "ERROR",
}


@dataclass
class RunMeta:
    """What a recording says about its run besides the trajectory.

    Attributes
    ----------
    scenario
        Scenario name (also the recording's name in the viewer).
    dt
        Control step [s]; taken from the ``t`` column when omitted.
    params
        Plant parameters (used to compile the MuJoCo model for the 3D view when no model
        is given).
    design_params
        Parameters the controller was designed on.
    R
        Disturbance distribution matrix (4 x q).
    events
        ``(t, level, text)`` triples: level is INFO, WARN, ERROR, DEBUG, ...
    derive_sector_events
        Add "left / back in the sector" events from the ``in_sector`` column. ``None``
        (default): only when no given event mentions the sector.
    summary
        JSON-ready summary (e.g. the mismatch summary) shown in ``/run/info``.
    info
        Further key/value pairs shown in ``/run/info``.
    recording_id
        Rerun recording id (a fresh UUID when omitted).
    fault_windows
        ``(start, end, label)`` of every window in which a fault acts (the paper fault:
        two), drawn as the ``/phases/fault`` lane.
    voltage_limit
        Actuator voltage limit [V] (inf: none); ``|u_act| >= voltage_limit`` is drawn as
        saturated in the ``/phases/saturation`` lane.
    """

    scenario: str = "run"
    dt: float | None = None
    params: Params | None = None
    design_params: Params | None = None
    R: np.ndarray | None = None
    events: list[tuple[float, str, str]] = field(default_factory=list)
    derive_sector_events: bool | None = None
    summary: dict[str, Any] | None = None
    info: dict[str, Any] = field(default_factory=dict)
    recording_id: str | None = None
    fault_windows: list[tuple[float, float, str]] = field(default_factory=list)
    voltage_limit: float = math.inf

    @classmethod
    def coerce(cls, meta: RunMeta | Mapping[str, Any] | None) -> RunMeta:
        """A :class:`RunMeta` from itself, a mapping of its fields, or None."""
        if meta is None:
            return cls()
        if isinstance(meta, RunMeta):
            return meta
        known = set(cls.__dataclass_fields__)
        unknown = [k for k in meta if k not in known]
        if unknown:
            raise FTCError(f"unknown recording metadata key(s): {', '.join(map(str, unknown))}")
        return cls(**dict(meta))


# --------------------------------------------------------------------------------------
# Time and series layout
# --------------------------------------------------------------------------------------


def time_ns(traj: Mapping[str, np.ndarray], dt: float | None) -> np.ndarray:
    """Integer nanosecond stamps of the rows: ``round(t * 1e9)`` (or ``k dt`` without t)."""
    T = _length(traj)
    t = traj.get("t")
    if t is not None:
        t = np.asarray(t, dtype=float)
        if np.isfinite(t).all():
            return np.rint(t * 1e9).astype(np.int64)
    if dt is None or not (math.isfinite(dt) and dt > 0):
        raise FTCError("the trajectory has no finite 't' column and no dt was given")
    return np.rint(np.arange(T) * (dt * 1e9)).astype(np.int64)


def _length(traj: Mapping[str, np.ndarray]) -> int:
    lengths = {k: np.shape(v) for k, v in traj.items()}
    if not lengths:
        raise FTCError("the trajectory table is empty")
    shapes = set(lengths.values())
    if len(shapes) != 1 or len(next(iter(shapes))) != 1:
        detail = ", ".join(f"{k}{s}" for k, s in list(lengths.items())[:6])
        raise FTCError(f"trajectory columns must all have one shape (T,), got {detail}")
    return next(iter(shapes))[0]


@dataclass(frozen=True)
class Line:
    """One series of a plot: its key (the name without unit), values (T,) and unit."""

    key: str
    values: np.ndarray
    unit: str = ""

    @property
    def name(self) -> str:
        """The name the viewer shows: ``"<key> [<unit>]"`` (just the key without unit)."""
        return f"{self.key} [{self.unit}]" if self.unit else self.key


def _unit(column: str) -> str:
    return UNITS.get(column.removeprefix("ref_").removeprefix("est_"), "")


def log10_magnitude(values: np.ndarray) -> np.ndarray:
    """``log10 max(|v|, LOG10_FLOOR)`` (NaN stays NaN): round-off (1e-16) reads as -16."""
    v = np.abs(np.asarray(values, dtype=np.float64))
    with np.errstate(invalid="ignore"):
        return np.where(np.isnan(v), np.nan, np.log10(np.maximum(v, LOG10_FLOOR)))


def series_layout(
    traj: Mapping[str, np.ndarray],
    mismatch_series: Mapping[str, np.ndarray] | None = None,
    raw_mismatch: bool = True,
) -> dict[str, list[Line]]:
    """Entity path -> the series (:class:`Line`) that a recording holds.

    Trajectory columns follow :data:`TRAJECTORY_ENTITIES` (missing columns are left out),
    then the errors of :data:`ERROR_ENTITIES` (when both of their columns are present);
    any other column goes to ``/other/<name>``. Mismatch series ``"a/b/<name>"`` go to the
    entity ``/mismatch/a/b`` as series ``<name>`` (unless not ``raw_mismatch``), and their
    :func:`log10_magnitude` to ``/log10/mismatch/a/b``.
    """
    layout: dict[str, list[Line]] = {}
    used = {"t"}
    for entity, members in TRAJECTORY_ENTITIES.items():
        cols = [Line(name, traj[col], _unit(col)) for name, col in members if col in traj]
        used.update(col for _, col in members)
        if cols:
            layout[entity] = cols
    for entity, diffs in ERROR_ENTITIES.items():
        lines = [
            Line(name, np.asarray(traj[a], dtype=np.float64) - np.asarray(traj[b], np.float64),
                 _unit(b))
            for name, a, b in diffs
            if a in traj and b in traj
        ]  # fmt: skip
        if lines:
            layout[entity] = lines
    for col in traj:
        if col not in used:
            layout[f"/other/{_path_part(col)}"] = [Line(col, traj[col])]
    mismatch: dict[str, list[Line]] = {}
    for key, values in (mismatch_series or {}).items():
        head, _, name = key.rpartition("/")
        entity = "/mismatch" + (f"/{head}" if head else "")
        mismatch.setdefault(entity, []).append(Line(name or key, values, _unit(name)))
    if raw_mismatch:
        layout.update(mismatch)
    for entity, lines in mismatch.items():
        layout[LOG10_ROOT + entity] = [
            Line(x.key, log10_magnitude(x.values), f"log10 {x.unit}".strip()) for x in lines
        ]
    return layout


def series_colours(keys: Iterable[str]) -> list[tuple[int, int, int]]:
    """Colours of the series of one plot: :data:`COLOURS` by key, else (or when taken by
    an earlier series of the plot) the first free colour of :data:`PALETTE`."""
    out: list[tuple[int, int, int]] = []
    for key in keys:
        c = COLOURS.get(key)
        if c is None or c in out:
            free = [p for p in PALETTE if p not in out]
            c = free[0] if free else PALETTE[len(out) % len(PALETTE)]
        out.append(c)
    return out


def _path_part(name: str) -> str:
    return rr.escape_entity_path_part(name)


# --------------------------------------------------------------------------------------
# Robot geometry
# --------------------------------------------------------------------------------------


def _xyzw(wxyz: np.ndarray) -> list[float]:
    w, x, y, z = (float(v) for v in wxyz)
    return [x, y, z, w]


def _rgba8(rgba: np.ndarray) -> list[int]:
    return [int(round(255 * min(max(float(c), 0.0), 1.0))) for c in rgba]


def _geom_archetype(
    m: mujoco.MjModel, g: int, inflate: float = 0.0, rgba: tuple[int, ...] | None = None
) -> Any | None:
    """The Rerun archetype drawing geom ``g`` in its own frame, solid (None if unsupported).

    ``inflate`` [m] is added to every radius and half-size (the reference robot's sleeve);
    ``rgba`` replaces the model's colour.
    """
    typ = mujoco.mjtGeom(int(m.geom_type[g]))
    size = np.asarray(m.geom_size[g], dtype=float) + inflate
    color = [list(rgba) if rgba is not None else _rgba8(m.geom_rgba[g])]
    solid = rr.components.FillMode.Solid
    if typ == mujoco.mjtGeom.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=color, fill_mode=solid)
    if typ == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[size], colors=color, fill_mode=solid)
    if typ == mujoco.mjtGeom.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], colors=color, fill_mode=solid)
    if typ == mujoco.mjtGeom.mjGEOM_CYLINDER:  # MuJoCo and Rerun: centred, along +z
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=color,
                              fill_mode=solid)  # fmt: skip
    if typ == mujoco.mjtGeom.mjGEOM_CAPSULE:  # Rerun's capsule starts at the origin
        half = size[1] - inflate  # the length of the segment stays; the radius grows
        return rr.Capsules3D(lengths=[2 * half], radii=[size[0]],
                             translations=[[0.0, 0.0, -half]], colors=color,
                             fill_mode=solid)  # fmt: skip
    return None


def _geom_name(m: mujoco.MjModel, g: int) -> str:
    name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
    return _path_part(name) if name else f"geom_{g}"


def _robot_bodies(m: mujoco.MjModel) -> dict[int, str]:
    """Body id -> entity of the drawn bodies (the world body's geoms under ``/robot/base``)."""
    bodies = {0: "/robot/base"}
    for body, entity in ROBOT_BODIES.items():
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
        if bid < 0:
            raise FTCError(f"the MuJoCo model has no body named {body!r}")
        bodies[bid] = entity
    return bodies


def _log_geom(rec: rr.RecordingStream, m: mujoco.MjModel, g: int, path: str, arch: Any) -> None:
    rec.log(
        path,
        rr.Transform3D(
            translation=[float(v) for v in m.geom_pos[g]],
            quaternion=rr.Quaternion(xyzw=_xyzw(m.geom_quat[g])),
        ),
        static=True,
    )
    rec.log(path, arch, static=True)


def _log_robot_static(rec: rr.RecordingStream, m: mujoco.MjModel, reference: bool) -> list[str]:
    """Static geometry of the world body, the robot bodies and (with ``reference``) the
    reference robot's translucent, inflated copies of them; returns skipped geoms."""
    rec.log("/robot", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    skipped = []
    for g in range(m.ngeom):
        parent = _robot_bodies(m).get(int(m.geom_bodyid[g]))
        if parent is None:
            continue
        arch = _geom_archetype(m, g)
        name = _geom_name(m, g)
        if arch is None:
            skipped.append(name)
            continue
        _log_geom(rec, m, g, f"{parent}/{name}", arch)
        if reference and parent != "/robot/base":
            ghost = _geom_archetype(m, g, REFERENCE_INFLATE, REFERENCE_RGBA)
            body = parent.removeprefix("/robot/")
            _log_geom(rec, m, g, f"{REFERENCE_ROBOT}/{body}/{name}", ghost)
    _log_angle_scale(rec, m)
    return skipped


def link_reach(m: mujoco.MjModel) -> float:
    """Distance [m] from the link's hinge to the farthest point of its geoms."""
    bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "link")
    geoms = np.flatnonzero(m.geom_bodyid == bid)
    anchor = m.jnt_pos[m.body_jntadr[bid]]
    return float(max(np.linalg.norm(m.geom_pos[g] - anchor) + m.geom_rbound[g] for g in geoms))


#: The angle scale drawn behind the link's tip: its half-range and tick spacing [rad].
SCALE_RANGE, SCALE_TICK = 0.3, 0.1


def _log_angle_scale(rec: rr.RecordingStream, m: mujoco.MjModel) -> None:
    """``/robot/scale``: an arc just beyond the link's tip with ticks every 0.1 rad of
    ``theta_l`` (0 = hanging down), so that its +-0.15 rad swing reads off the 3D view.

    A rotation by ``theta`` about +y takes the hanging direction ``-z`` to
    ``(-sin theta, 0, -cos theta)``."""
    r = link_reach(m) + 0.003
    y = -0.006  # in front of the link (the eye looks along +y)
    phi = np.linspace(-SCALE_RANGE, SCALE_RANGE, 121)
    arc = np.stack([-r * np.sin(phi), np.full_like(phi, y), -r * np.cos(phi)], axis=1)
    ticks = np.arange(-SCALE_RANGE, SCALE_RANGE + 1e-9, SCALE_TICK)
    strips = [arc]
    for a in ticks:
        d = np.array([-np.sin(a), 0.0, -np.cos(a)])
        strips.append(np.stack([d * r + [0, y, 0], d * (r + 0.002) + [0, y, 0]]))
    rec.log(
        "/robot/scale",
        rr.LineStrips3D(strips, radii=0.0002, colors=[GREY]),
        static=True,
    )
    shown = ticks[[0, -1]]
    labels = [f"{a:+.1f} rad" for a in shown]
    pos = [[-(r + 0.005) * np.sin(a), y, -(r + 0.005) * np.cos(a)] for a in shown]
    rec.log(
        "/robot/scale/labels",
        rr.Points3D(pos, radii=0.0001, colors=[GREY], labels=labels, show_labels=True),
        static=True,
    )


def robot_eye(m: mujoco.MjModel) -> tuple[list[float], list[float]]:
    """Eye position and look target framing the robot and the angle scale.

    The rotor and the link at rest (``qpos0``: geom centres +- bounding radii) and the
    scale's arc with its labels fill a box (the base plate behind them is left out: it
    may be cut); the eye looks at the box's centre from the front (-y: the hinge axis
    points away from it), slightly from above and the side, far enough for the box to fit
    the view with a margin.
    """
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    moving = np.isin(m.geom_bodyid, [b for b in _robot_bodies(m) if b != 0])
    pos, rad = d.geom_xpos[moving], m.geom_rbound[moving][:, None]
    r = link_reach(m) + 0.008  # the scale's labels
    lo = np.minimum((pos - rad).min(axis=0), [-r, 0.0, -r])
    hi = np.maximum((pos + rad).max(axis=0), [r, 0.0, 0.0])
    centre = 0.5 * (lo + hi)
    half = 0.5 * float(max(hi[0] - lo[0], hi[2] - lo[2]))
    eye = centre + half * np.array([0.35, -2.0, 0.35])
    return [float(v) for v in eye], [float(v) for v in centre]


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions (..., 4) in (w, x, y, z) order."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors (..., 3) by unit quaternions (..., 4) (w, x, y, z)."""
    qv = np.concatenate([np.zeros((*v.shape[:-1], 1)), v], axis=-1)
    conj = q * np.array([1.0, -1.0, -1.0, -1.0])
    return _quat_mul(_quat_mul(q, qv), conj)[..., 1:]


def body_poses(m: mujoco.MjModel, body: str, angle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pose of a one-hinge body relative to its parent for joint angles ``angle`` (T,).

    Returns translations (T, 3) and quaternions (T, 4) in Rerun's (x, y, z, w) order:
    ``body_pos + body_quat * (a - R(axis, angle) a)`` and ``body_quat * q(axis, angle)``
    with the hinge anchor ``a`` and axis from the compiled model.
    """
    bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
    if bid < 0:
        raise FTCError(f"the MuJoCo model has no body named {body!r}")
    if m.body_jntnum[bid] != 1 or m.jnt_type[m.body_jntadr[bid]] != mujoco.mjtJoint.mjJNT_HINGE:
        raise FTCError(f"body {body!r} must have exactly one hinge joint to be drawn")
    j = int(m.body_jntadr[bid])
    axis = np.asarray(m.jnt_axis[j], dtype=float)
    anchor = np.asarray(m.jnt_pos[j], dtype=float)
    half = 0.5 * np.asarray(angle, dtype=float)
    q = np.empty((half.size, 4))  # (x, y, z, w)
    s_half = np.sin(half)
    q[:, 0], q[:, 1], q[:, 2] = (s_half * axis[i] for i in range(3))
    q[:, 3] = np.cos(half)
    q0 = np.asarray(m.body_quat[bid], dtype=float)
    pos = np.asarray(m.body_pos[bid], dtype=float)
    if not anchor.any() and np.array_equal(q0, [1.0, 0.0, 0.0, 0.0]):
        return np.broadcast_to(pos, (half.size, 3)), q  # the common case, no products
    qj = q[:, [3, 0, 1, 2]]
    qb = np.broadcast_to(q0, qj.shape)
    tr = pos + _rotate(qb, anchor - _rotate(qj, np.broadcast_to(anchor, (half.size, 3))))
    q = _quat_mul(qb, qj)
    return tr, q[:, [1, 2, 3, 0]]


def joint_column(m: mujoco.MjModel, body: str) -> str:
    """Name of the (single) joint of a body: the trajectory column that drives it."""
    bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
    name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, int(m.body_jntadr[bid]))
    if not name:
        raise FTCError(f"the joint of body {body!r} has no name")
    return name


# --------------------------------------------------------------------------------------
# Events, info, blueprint
# --------------------------------------------------------------------------------------


def _times(traj: Mapping[str, np.ndarray], n: int) -> np.ndarray:
    return np.asarray(traj["t"], dtype=float) if "t" in traj else np.arange(n, dtype=float)


def sector_events(traj: Mapping[str, np.ndarray]) -> list[tuple[float, str, str]]:
    """Events where ``in_sector`` changes (NaN rows, e.g. after divergence, are skipped)."""
    ins = traj.get("in_sector")
    if ins is None:
        return []
    ins = np.asarray(ins, dtype=float)
    t = _times(traj, ins.size)
    ok = np.isfinite(ins[1:]) & np.isfinite(ins[:-1])
    ks = np.flatnonzero(ok & (ins[1:] != ins[:-1])) + 1
    out = []
    for k in ks:
        left = ins[k] == 0
        text = "left the sector |theta_l| <= pi/2" if left else "back in the sector"
        out.append((float(t[k]), "WARN" if left else "INFO", text))
    if ins.size and ins[0] == 0:
        out.insert(0, (float(t[0]), "WARN", "starts outside the sector |theta_l| <= pi/2"))
    return out


def saturated(traj: Mapping[str, np.ndarray], limit: float) -> np.ndarray | None:
    """Rows where the actuator input sits at its voltage limit, ``|u_act| >= limit``
    (the actuator clips ``u_act`` to exactly the limit); None without limit or ``u_act``."""
    u = traj.get("u_act")
    if u is None or not math.isfinite(limit):
        return None
    with np.errstate(invalid="ignore"):
        return np.abs(np.asarray(u, dtype=float)) >= limit


def saturation_events(traj: Mapping[str, np.ndarray], limit: float) -> list[tuple[float, str, str]]:
    """Events where ``u_act`` reaches or leaves its voltage limit ``limit`` [V]."""
    sat = saturated(traj, limit)
    if sat is None:
        return []
    t = _times(traj, sat.size)
    edges = np.flatnonzero(sat[1:] != sat[:-1]) + 1
    if sat.size and sat[0]:
        edges = np.r_[0, edges]
    return [
        (float(t[k]), "WARN", f"actuator saturated: |u_act| = {limit:g} V")
        if sat[k]
        else (float(t[k]), "INFO", "actuator out of saturation")
        for k in edges
    ]


def phase_lanes(
    traj: Mapping[str, np.ndarray], meta: RunMeta
) -> dict[str, list[tuple[float, str]]]:
    """State lanes ``/phases/<lane>``: ``(t, state)`` at the run's start and every change.

    ``fault`` from ``meta.fault_windows`` (the labels of the windows active, ``none``
    between them), ``sector`` from ``in_sector``, ``saturation`` from ``u_act`` and
    ``meta.voltage_limit``, ``run`` (``diverged`` from the first row whose link angle is
    not finite) when the run diverged.
    """
    n = _length(traj)
    t = _times(traj, n)
    t0, lanes = float(t[0]), {}
    if meta.fault_windows:
        edges = {float(x) for a, b, _ in meta.fault_windows for x in (a, b)}
        cuts = sorted({t0} | {x for x in edges if t0 <= x <= float(t[-1])})
        lane, last = [], None
        for c in cuts:
            on = [lbl for a, b, lbl in meta.fault_windows if a <= c < b]
            state = " + ".join(dict.fromkeys(on)) or "none"
            if state != last:
                lane.append((c, state))
                last = state
        lanes["fault"] = lane

    def from_mask(mask: np.ndarray, tt: np.ndarray, yes: str, no: str) -> list[tuple[float, str]]:
        ks = np.r_[0, np.flatnonzero(mask[1:] != mask[:-1]) + 1]
        return [(float(tt[k]), yes if mask[k] else no) for k in ks]

    ins = traj.get("in_sector")
    if ins is not None:
        ins = np.asarray(ins, dtype=float)
        ok = np.isfinite(ins)  # NaN rows (after divergence) are neither in nor out
        if ok.any():
            lanes["sector"] = from_mask(ins[ok] != 0, t[ok], "inside", "outside")
    sat = saturated(traj, meta.voltage_limit)
    if sat is not None:
        lanes["saturation"] = from_mask(sat, t, "saturated", "free")
    angle = traj.get("theta_l")
    if angle is not None and not np.isfinite(np.asarray(angle, dtype=float)).all():
        bad = ~np.isfinite(np.asarray(angle, dtype=float))
        lanes["run"] = from_mask(np.maximum.accumulate(bad), t, "diverged", "running")
    return lanes


#: State colours of the phase lanes (any other state: grey).
PHASE_COLOURS = {
    "none": (80, 80, 80), "inside": (0, 110, 80), "outside": VERMILLION,
    "free": (80, 80, 80), "saturated": YELLOW, "running": (0, 110, 80), "diverged": VERMILLION,
}  # fmt: skip


def _level(level: str) -> str:
    lv = str(level).strip().upper()
    return _LEVELS.get(lv, lv)


def _info_markdown(
    meta: RunMeta, n_rows: int, t_ns: np.ndarray, skipped: list[str], every: int, table_rows: int
) -> str:
    import json

    lines = [f"# {meta.scenario}", "", f"Recorded by ftc {__version__}.", ""]
    dur = (t_ns[-1] - t_ns[0]) / 1e9 if n_rows else 0.0
    dt = meta.dt if meta.dt is not None else (dur / (table_rows - 1) if table_rows > 1 else None)
    lines += [f"- rows: {n_rows}", f"- dt: {dt} s", f"- duration: {dur} s"]
    if every > 1:
        apart = f", {every * dt:g} s apart" if dt is not None else ""
        lines.append(
            f"- viewing recording: every {every}th of the trajectory's {table_rows} rows "
            f"(and the last){apart}; the trajectory table (.parquet) holds them all; "
            "`ftc validate --full-rate-recordings` records every row"
        )
    lines += [
        "- 3D: the solid robot is the MuJoCo plant; the translucent orange sleeve around it"
        " is the reference model (5) (where the plant pokes out, it does not track); the arc"
        f" marks theta_l every {SCALE_TICK:g} rad",
        "- errors tab: plant - reference, estimate - plant, fhat - f; model mismatch tab:"
        f" log10 |error| (an exact 0 at {math.log10(LOG10_FLOOR):g})",
    ]
    for key, value in meta.info.items():
        lines.append(f"- {key}: {value}")
    if skipped:
        lines.append(f"- geoms not drawn (unsupported type): {', '.join(skipped)}")
    for title, p in (("Plant parameters", meta.params), ("Design parameters", meta.design_params)):
        if p is not None:
            lines += ["", f"## {title}", "", "| name | value |", "| --- | --- |"]
            lines += [f"| {k} | {v!r} |" for k, v in p.to_dict().items()]
    if meta.R is not None:
        lines += ["", "## R", "", "```", np.array2string(np.asarray(meta.R)), "```"]
    if meta.summary is not None:
        text = json.dumps(meta.summary, indent=1, default=str)
        lines += ["", "## Summary", "", "```json", text, "```"]
    return "\n".join(lines) + "\n"


def recording_provenance(every: int = 1, table_rows: int | None = None) -> dict[str, str]:
    """The ``/__properties/ftc`` property: who wrote the file, the viewer it needs and
    (``every``, ``table_rows``) which rows of the trajectory it holds."""
    v = versions()
    out = {"ftc": v["ftc"], "rerun_sdk": v["rerun-sdk"], "viewer": viewer_requirement()}
    out["every"] = str(every)
    if table_rows is not None:
        out["table_rows"] = str(table_rows)
    return out


#: Titles of the plots (entity -> view name); units are in the series names.
TITLES = {
    "/errors/tracking/angles": "tracking error: plant - reference (angles)",
    "/errors/tracking/rates": "tracking error: plant - reference (rates)",
    "/errors/estimation/angles": "estimation error: estimate - plant (angles)",
    "/errors/estimation/rates": "estimation error: estimate - plant (rates)",
    "/errors/fault": "fault estimation error: fhat - f",
    "/fault": "fault f and its estimate fhat",
    "/control": "control: nominal u, FTC u_f, actuator u_act",
    "/memberships": "memberships",
    "/premise": "premise xi = sin(theta_l)/theta_l",
    "/disturbance": "disturbance d",
}


def _title(entity: str) -> str:
    if entity in TITLES:
        return TITLES[entity]
    if entity.startswith("/states/"):
        return f"{entity.removeprefix('/states/')}: plant, reference (5), estimate (7)"
    if entity.startswith(LOG10_ROOT + "/mismatch"):
        rest = entity.removeprefix(LOG10_ROOT + "/mismatch/")
        model = "design model" if rest.startswith("design/") else "plant model"
        kind = rest.rpartition("/")[2]
        what = "x_shadow - x" if kind == "shadow" else "one-step residual"
        return f"{model}: log10 |{what}| (0 at {math.log10(LOG10_FLOOR):g})"
    return entity.strip("/")


def default_blueprint(
    layout: Iterable[str],
    eye: tuple[list[float], list[float]] | None = None,
    phases: Iterable[str] = (),
    y_ranges: Mapping[str, tuple[float, float]] | None = None,
) -> rrb.Blueprint:
    """Viewer layout: the robot (framed by ``eye``: position, look target), the events and
    the run's information on the left; tabs of plots on the right: *errors* (the phase
    lanes above the tracking, estimation and fault-estimation errors), *states*, *fault &
    control*, *model mismatch* (log10). Every plot's time axis is linked to the others.
    """
    entities = set(layout)
    y_ranges = y_ranges or {}
    axis_x = rrb.TimeAxis(link="LinkToGlobal")

    def plots(paths: Iterable[str]) -> list[rrb.TimeSeriesView]:
        return [
            rrb.TimeSeriesView(
                origin=p,
                name=_title(p),
                axis_x=axis_x,
                axis_y=rrb.ScalarAxis(range=y_ranges[p]) if p in y_ranges else None,
                plot_legend=rrb.PlotLegend(visible=True),
            )
            for p in paths
            if p in entities
        ]

    tabs: list[rrb.Container] = []
    errors = plots(ERROR_ENTITIES)
    lanes = [rrb.StateTimelineView(origin="/phases", name="phases", time_view=axis_x)]
    if errors:
        grid = rrb.Grid(*errors, grid_columns=2)
        tabs.append(rrb.Vertical(*lanes, grid, row_shares=[1, 3], name="errors")
                    if phases else rrb.Vertical(grid, name="errors"))  # fmt: skip
    states = plots(f"/states/{s}" for s in STATE)
    if states:
        tabs.append(rrb.Grid(*states, grid_columns=2, name="states"))
    signals = plots(["/fault", "/control", "/memberships", "/premise", "/disturbance"])
    if signals:
        tabs.append(rrb.Grid(*signals, grid_columns=2, name="fault & control"))
    mismatch = plots(sorted(p for p in entities if p.startswith(LOG10_ROOT + "/mismatch")))
    if mismatch:
        tabs.append(rrb.Grid(*mismatch, grid_columns=2, name="model mismatch (log10)"))
    others = plots(sorted(p for p in entities if p.startswith("/other/")))
    if others:
        tabs.append(rrb.Grid(*others, name="other"))
    position, target = eye if eye is not None else (None, None)
    robot = rrb.Spatial3DView(
        origin="/robot",
        name="robot: plant (solid), reference (translucent)",
        eye_controls=rrb.EyeControls3D(position=position, look_target=target, eye_up=[0, 0, 1])
        if eye is not None
        else None,
        line_grid=rrb.LineGrid3D(visible=False),
    )
    left = rrb.Vertical(
        robot,
        rrb.Tabs(
            rrb.TextLogView(origin="/events", name="events"),
            rrb.TextDocumentView(origin="/run/info", name="run"),
        ),
        row_shares=[3, 2],
    )
    right = rrb.Tabs(*tabs) if tabs else rrb.Vertical()
    return rrb.Blueprint(
        rrb.Horizontal(left, right, column_shares=[2, 3]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="expanded"),
    )


# --------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------

#: Viewing recordings hold rows at least this far apart [s] (``viewing_every``).
VIEWING_STEP = 0.01


def viewing_every(dt: float, step: float = VIEWING_STEP) -> int:
    """Every how many rows of a trajectory with row spacing ``dt`` a viewing recording
    keeps: ``round(step / dt)`` (1 when the rows are already ``step`` apart or more)."""
    if not (math.isfinite(dt) and dt > 0):
        return 1
    return max(1, int(round(step / dt)))


def viewing_rows(n: int, every: int) -> np.ndarray:
    """Rows ``0, every, 2 every, ...`` of ``n``, and the last row (the run's end)."""
    if every <= 1 or n <= 1:
        return np.arange(n)
    return np.unique(np.r_[np.arange(0, n, every), n - 1])


def temporary_name(path: Path) -> Path:
    """A fresh hidden temporary name beside ``path`` (same directory, same file system)."""
    return path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:12]}{TEMP_SUFFIX}")


def stale_temporaries(directory: str | Path) -> list[Path]:
    """Temporary files of interrupted recordings (e.g. a SIGKILLed writer) in a directory."""
    d = Path(directory)
    return sorted(p for p in d.glob(f".*{TEMP_SUFFIX}") if p.is_file())


def write_recording(
    path: str | Path,
    traj: Mapping[str, np.ndarray],
    meta: RunMeta | Mapping[str, Any] | None = None,
    mismatch_series: Mapping[str, np.ndarray] | None = None,
    model: mujoco.MjModel | None = None,
    *,
    blueprint: bool = True,
    progress: Callable[[str], None] | None = None,
    every: int = 1,
) -> Path:
    """Write one run as a Rerun recording, atomically.

    Parameters
    ----------
    path
        Destination ``.rrd`` file; its directory is created if needed. An existing file is
        replaced (atomically) only when the new recording is complete.
    traj
        Trajectory table of one run: columns of :data:`ftc.sim.trajectory.COLUMNS` (any subset;
        further columns go to ``/other``), each of shape ``(T,)``.
    meta
        Run metadata (:class:`RunMeta` or a mapping of its fields).
    mismatch_series
        Series from :func:`ftc.sim.mismatch.mismatch_stats`, each of shape ``(T,)``.
    model
        Compiled MuJoCo model for the 3D view; compiled from ``meta.params`` (Table 1 by
        default) when omitted. Its bodies ``rotor`` and ``link`` are drawn.
    blueprint
        Store a default viewer layout in the file.
    progress
        Called with each entity path once its data has been handed to the writer (for
        progress reports; an exception raised there aborts the write cleanly).
    every
        Keep rows ``0, every, 2 every, ...`` and the last one (:func:`viewing_rows`) of the
        trajectory and the mismatch series: a viewing recording. 1 (default): every row.
        Events and phase lanes keep the full-rate times.

    Returns
    -------
    pathlib.Path
        The final path.

    Raises
    ------
    FTCError
        Inconsistent column shapes, no time information, ``every < 1``, or a robot body
        missing from the model. Nothing is written then.
    """
    meta = RunMeta.coerce(meta)
    path = Path(path)
    T = _length({**traj, **(mismatch_series or {})})
    if T < 1:
        raise FTCError("the trajectory has no rows")
    if isinstance(every, bool) or not isinstance(every, int | np.integer) or every < 1:
        raise FTCError(f"every={every!r} must be an integer >= 1")
    full_ns = time_ns(traj, meta.dt)
    if "t" not in traj or not np.isfinite(np.asarray(traj["t"], dtype=float)).all():
        traj = {**traj, "t": full_ns / 1e9}  # phases and events need times
    rows = viewing_rows(T, int(every))
    t_ns = full_ns[rows]
    view = {k: np.asarray(v)[rows] for k, v in traj.items()}
    view_mm = {k: np.asarray(v)[rows] for k, v in (mismatch_series or {}).items()}
    # a viewing recording shows the mismatch as log10 only (the statistics are exact in
    # report.json, the series in a full-rate recording)
    layout = series_layout(view, view_mm, raw_mismatch=every == 1)
    if model is None:
        from ftc.model.plant import load_model

        model = load_model(meta.params)
    drive = {entity: joint_column(model, body) for body, entity in ROBOT_BODIES.items()}
    events = [
        (float(t), _level(lv), str(text)) for t, lv, text in meta.events if math.isfinite(float(t))
    ]
    derive = meta.derive_sector_events
    if derive is None:
        derive = not any("sector" in text.lower() for _, _, text in events)
    if derive:
        events += sector_events(traj)
    events.sort(key=lambda e: e[0])
    phases = phase_lanes(traj, meta)
    y_ranges = _log10_ranges(layout)

    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(
        "ftc", recording_id=meta.recording_id or str(uuid.uuid4()), send_properties=True
    )
    # Encoded into memory, written by ftc: rerun's file sink writes from its own thread and
    # only logs a write error (a full disk gave a truncated file renamed into place, or a
    # sink thread that blocked the process for ever). ENOSPC is now an ordinary OSError.
    stream = rr.binary_stream(recording=rec)
    try:
        if blueprint:
            bp = default_blueprint(layout, robot_eye(model), phases, y_ranges)
            rr.send_blueprint(bp, make_active=True, make_default=True, recording=rec)
        # strict (this thread only): a rerun usage error raises instead of being logged
        # as a warning and silently leaving an entity out
        with catch_and_log_exceptions(strict=True):
            rec.send_recording_name(meta.scenario)
            # drop_untyped_nones given (its default) so the str-valued ** cannot fill it
            prov = rr.AnyValues(drop_untyped_nones=True, **recording_provenance(int(every), T))
            rec.send_property("ftc", prov)
            _send_all(rec, view, layout, drive, model, t_ns, events, phases, meta, progress,
                      (int(every), T))  # fmt: skip
        rec.disconnect()  # ends the stream: flushes and writes the footer
        parts: list[bytes] = []
        while chunk := stream.read(flush=not parts):
            parts.append(chunk)
    except BaseException:
        rec.disconnect()
        raise
    data = b"".join(parts)
    if not data:
        raise FTCError(f"{path}: rerun encoded no data for the recording")
    write_bytes_atomic(path, data, temporary=temporary_name(path))
    return path


def _log10_ranges(layout: Mapping[str, list[Line]]) -> dict[str, tuple[float, float]]:
    """y ranges of the log10 plots: from the floor to one decade above the largest value."""
    out = {}
    for entity, lines in layout.items():
        if entity.startswith(LOG10_ROOT):
            vals = np.concatenate([x.values for x in lines])
            top = np.nanmax(vals) if np.isfinite(vals).any() else 0.0
            out[entity] = (math.log10(LOG10_FLOOR) - 0.5, float(max(math.ceil(top) + 1, -14)))
    return out


def _ns_column(ns: np.ndarray) -> rr.TimeColumn:
    return rr.TimeColumn(TIMELINE, duration=np.asarray(ns, np.int64).astype("timedelta64[ns]"))


def _send_all(
    rec: rr.RecordingStream,
    traj: Mapping[str, np.ndarray],
    layout: dict[str, list[Line]],
    drive: dict[str, str],
    model: mujoco.MjModel,
    t_ns: np.ndarray,
    events: list[tuple[float, str, str]],
    phases: dict[str, list[tuple[float, str]]],
    meta: RunMeta,
    progress: Callable[[str], None] | None,
    sampling: tuple[int, int],
) -> None:
    def done(entity: str) -> None:
        if progress is not None:
            progress(entity)

    time_col = _ns_column(t_ns)
    reference = all(f"ref_{col}" in traj for col in drive.values())
    skipped = _log_robot_static(rec, model, reference)
    info = _info_markdown(meta, len(t_ns), t_ns, skipped, *sampling)
    rec.log("/run/info", rr.TextDocument(info, media_type="text/markdown"), static=True)
    done("/run/info")
    poses = [(entity, col) for entity, col in drive.items()]
    if reference:
        poses += [(f"{REFERENCE_ROBOT}/{e.removeprefix('/robot/')}", f"ref_{c}")
                  for e, c in drive.items()]  # fmt: skip
    bodies = {e: b for b, e in ROBOT_BODIES.items()}
    for entity, col in poses:
        if col not in traj:
            continue
        angle = np.asarray(traj[col], dtype=float)
        ok = np.isfinite(angle)
        body = bodies["/robot/" + entity.rpartition("/")[2]]
        tr, q = body_poses(model, body, angle[ok])
        if ok.any():
            # the translation is left out when it is identically zero (hinge at the origin)
            cols = rr.Transform3D.columns(
                translation=tr if np.any(tr != 0.0) else None, quaternion=q
            )
            idx = time_col if ok.all() else _ns_column(t_ns[ok])
            rec.send_columns(entity, indexes=[idx], columns=cols)
        done(entity)
    for entity, lines in layout.items():
        if len(lines) == 1:
            values = np.asarray(lines[0].values, dtype=np.float64)
        else:
            values = np.column_stack([np.asarray(x.values, dtype=np.float64) for x in lines])
        lines_style = rr.SeriesLines(
            names=[x.name for x in lines],
            colors=series_colours(x.key for x in lines),
            widths=[WIDTHS.get(x.key, 1.5) for x in lines],
        )
        rec.log(entity, lines_style, static=True)
        rec.send_columns(entity, indexes=[time_col], columns=rr.Scalars.columns(scalars=values))
        done(entity)
    for lane, changes in phases.items():
        entity = f"/phases/{lane}"
        states = list(dict.fromkeys(s for _, s in changes))
        rec.log(
            entity,
            rr.StateConfiguration(
                values=states, colors=[PHASE_COLOURS.get(s, VERMILLION if s != "none" else GREY)
                                       for s in states]  # fmt: skip
            ),
            static=True,
        )
        ns = np.rint(np.array([c[0] for c in changes]) * 1e9).astype(np.int64)
        rec.send_columns(entity, indexes=[_ns_column(ns)],
                         columns=rr.StateChange.columns(state=[c[1] for c in changes]))  # fmt: skip
        done(entity)
    if events:
        ev_ns = np.rint(np.array([e[0] for e in events]) * 1e9).astype(np.int64)
        rec.send_columns(
            "/events",
            indexes=[_ns_column(ev_ns)],
            columns=rr.TextLog.columns(text=[e[2] for e in events], level=[e[1] for e in events]),
        )
        done("/events")


__all__ = [
    "COLUMNS",
    "ROBOT_BODIES",
    "TIMELINE",
    "TRAJECTORY_ENTITIES",
    "RunMeta",
    "body_poses",
    "default_blueprint",
    "sector_events",
    "series_layout",
    "stale_temporaries",
    "time_ns",
    "write_recording",
]
