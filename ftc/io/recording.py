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


def series_layout(
    traj: Mapping[str, np.ndarray], mismatch_series: Mapping[str, np.ndarray] | None = None
) -> dict[str, list[tuple[str, np.ndarray]]]:
    """Entity path -> list of (series name, column) that a recording holds.

    Trajectory columns follow :data:`TRAJECTORY_ENTITIES` (missing columns are left out);
    any other column goes to ``/other/<name>``. Mismatch series ``"a/b/<name>"`` go to the
    entity ``/mismatch/a/b`` as series ``<name>``.
    """
    layout: dict[str, list[tuple[str, np.ndarray]]] = {}
    used = {"t"}
    for entity, members in TRAJECTORY_ENTITIES.items():
        cols = [(name, traj[col]) for name, col in members if col in traj]
        used.update(col for _, col in members)
        if cols:
            layout[entity] = cols
    for col in traj:
        if col not in used:
            layout[f"/other/{_path_part(col)}"] = [(col, traj[col])]
    for key, values in (mismatch_series or {}).items():
        head, _, name = key.rpartition("/")
        entity = "/mismatch" + (f"/{head}" if head else "")
        layout.setdefault(entity, []).append((name or key, values))
    return layout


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


def _geom_archetype(m: mujoco.MjModel, g: int) -> Any | None:
    """The Rerun archetype drawing geom ``g`` in its own frame (None if unsupported)."""
    typ = mujoco.mjtGeom(int(m.geom_type[g]))
    size = np.asarray(m.geom_size[g], dtype=float)
    color = [_rgba8(m.geom_rgba[g])]
    if typ == mujoco.mjtGeom.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=color, fill_mode="solid")
    if typ == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[size], colors=color, fill_mode="solid")
    if typ == mujoco.mjtGeom.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], colors=color, fill_mode="solid")
    if typ == mujoco.mjtGeom.mjGEOM_CYLINDER:  # MuJoCo and Rerun: centred, along +z
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=color,
                              fill_mode="solid")  # fmt: skip
    if typ == mujoco.mjtGeom.mjGEOM_CAPSULE:  # Rerun's capsule starts at the origin
        return rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]],
                             translations=[[0.0, 0.0, -size[1]]], colors=color)  # fmt: skip
    return None


def _geom_name(m: mujoco.MjModel, g: int) -> str:
    name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
    return _path_part(name) if name else f"geom_{g}"


def _log_robot_static(rec: rr.RecordingStream, m: mujoco.MjModel) -> list[str]:
    """Static geometry of the world body and the robot bodies; returns skipped geoms."""
    rec.log("/robot", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    skipped = []
    bodies = {0: "/robot/base"}
    for body, entity in ROBOT_BODIES.items():
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
        if bid < 0:
            raise FTCError(f"the MuJoCo model has no body named {body!r}")
        bodies[bid] = entity
    for g in range(m.ngeom):
        parent = bodies.get(int(m.geom_bodyid[g]))
        if parent is None:
            continue
        arch = _geom_archetype(m, g)
        name = _geom_name(m, g)
        if arch is None:
            skipped.append(name)
            continue
        path = f"{parent}/{name}"
        rec.log(
            path,
            rr.Transform3D(
                translation=[float(v) for v in m.geom_pos[g]],
                quaternion=rr.Quaternion(xyzw=_xyzw(m.geom_quat[g])),
            ),
            static=True,
        )
        rec.log(path, arch, static=True)
    return skipped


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


def sector_events(traj: Mapping[str, np.ndarray]) -> list[tuple[float, str, str]]:
    """Events where ``in_sector`` changes (NaN rows, e.g. after divergence, are skipped)."""
    ins = traj.get("in_sector")
    if ins is None:
        return []
    ins = np.asarray(ins, dtype=float)
    t = np.asarray(traj["t"], dtype=float) if "t" in traj else np.arange(ins.size, dtype=float)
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


def _level(level: str) -> str:
    lv = str(level).strip().upper()
    return _LEVELS.get(lv, lv)


def _info_markdown(meta: RunMeta, n_rows: int, t_ns: np.ndarray, skipped: list[str]) -> str:
    import json

    lines = [f"# {meta.scenario}", "", f"Recorded by ftc {__version__}.", ""]
    dur = (t_ns[-1] - t_ns[0]) / 1e9 if n_rows else 0.0
    dt = meta.dt if meta.dt is not None else (dur / (n_rows - 1) if n_rows > 1 else None)
    lines += [f"- rows: {n_rows}", f"- dt: {dt} s", f"- duration: {dur} s"]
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


def recording_provenance() -> dict[str, str]:
    """The ``/__properties/ftc`` property: who wrote the file and the viewer it needs."""
    v = versions()
    return {"ftc": v["ftc"], "rerun_sdk": v["rerun-sdk"], "viewer": viewer_requirement()}


def default_blueprint(layout: Iterable[str]) -> rrb.Blueprint:
    """Viewer layout: the robot beside tabs of plots (states, fault/control, mismatch)."""
    entities = set(layout)

    def plots(paths: list[str]) -> list[rrb.TimeSeriesView]:
        return [rrb.TimeSeriesView(origin=p, name=p.strip("/")) for p in paths if p in entities]

    states = plots([f"/states/{s}" for s in STATE])
    signals = plots(["/fault", "/control", "/memberships", "/premise", "/disturbance"])
    mismatch = plots(sorted(p for p in entities if p.startswith("/mismatch")))
    tabs = [rrb.Grid(*states, name="states")] if states else []
    if signals:
        tabs.append(rrb.Grid(*signals, name="fault & control"))
    if mismatch:
        tabs.append(rrb.Grid(*mismatch, name="model mismatch"))
    left = rrb.Vertical(
        rrb.Spatial3DView(origin="/robot", name="robot"),
        rrb.TextLogView(origin="/events", name="events"),
        rrb.TextDocumentView(origin="/run/info", name="run"),
        row_shares=[3, 1, 1],
    )
    return rrb.Blueprint(rrb.Horizontal(left, rrb.Tabs(*tabs), column_shares=[1, 2]))


# --------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------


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

    Returns
    -------
    pathlib.Path
        The final path.

    Raises
    ------
    FTCError
        Inconsistent column shapes, no time information, or a robot body missing from the
        model. Nothing is written then.
    """
    meta = RunMeta.coerce(meta)
    path = Path(path)
    T = _length({**traj, **(mismatch_series or {})})
    if T < 1:
        raise FTCError("the trajectory has no rows")
    t_ns = time_ns(traj, meta.dt)
    layout = series_layout(traj, mismatch_series)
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
            rr.send_blueprint(
                default_blueprint(layout), make_active=False, make_default=True, recording=rec
            )
        # strict (this thread only): a rerun usage error raises instead of being logged
        # as a warning and silently leaving an entity out
        with catch_and_log_exceptions(strict=True):
            rec.send_recording_name(meta.scenario)
            # drop_untyped_nones given (its default) so the str-valued ** cannot fill it
            prov = rr.AnyValues(drop_untyped_nones=True, **recording_provenance())
            rec.send_property("ftc", prov)
            _send_all(rec, traj, layout, drive, model, t_ns, events, meta, progress)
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


def _send_all(
    rec: rr.RecordingStream,
    traj: Mapping[str, np.ndarray],
    layout: dict[str, list[tuple[str, np.ndarray]]],
    drive: dict[str, str],
    model: mujoco.MjModel,
    t_ns: np.ndarray,
    events: list[tuple[float, str, str]],
    meta: RunMeta,
    progress: Callable[[str], None] | None,
) -> None:
    def done(entity: str) -> None:
        if progress is not None:
            progress(entity)

    time_col = rr.TimeColumn(TIMELINE, duration=t_ns.astype("timedelta64[ns]"))
    skipped = _log_robot_static(rec, model)
    rec.log(
        "/run/info",
        rr.TextDocument(_info_markdown(meta, len(t_ns), t_ns, skipped), media_type="text/markdown"),
        static=True,
    )
    done("/run/info")
    for entity, col in drive.items():
        if col not in traj:
            continue
        angle = np.asarray(traj[col], dtype=float)
        ok = np.isfinite(angle)
        body = next(b for b, e in ROBOT_BODIES.items() if e == entity)
        tr, q = body_poses(model, body, angle[ok])
        idx = (
            time_col
            if ok.all()
            else rr.TimeColumn(TIMELINE, duration=t_ns[ok].astype("timedelta64[ns]"))
        )
        if ok.any():
            # the translation is left out when it is identically zero (hinge at the origin)
            cols = rr.Transform3D.columns(
                translation=tr if np.any(tr != 0.0) else None, quaternion=q
            )
            rec.send_columns(entity, indexes=[idx], columns=cols)
        done(entity)
    for entity, members in layout.items():
        names = [name for name, _ in members]
        if len(members) == 1:
            values = np.asarray(members[0][1], dtype=np.float64)
        else:
            values = np.column_stack([np.asarray(v, dtype=np.float64) for _, v in members])
        rec.log(entity, rr.SeriesLines(names=names), static=True)
        rec.send_columns(entity, indexes=[time_col], columns=rr.Scalars.columns(scalars=values))
        done(entity)
    if events:
        ev_ns = np.rint(np.array([e[0] for e in events]) * 1e9).astype(np.int64)
        rec.send_columns(
            "/events",
            indexes=[rr.TimeColumn(TIMELINE, duration=ev_ns.astype("timedelta64[ns]"))],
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
