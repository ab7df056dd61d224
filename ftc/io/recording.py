"""Rerun recordings (.rrd) of a run, written headlessly, in columns, atomically.

:func:`write_recording` turns one run's trajectory table (:mod:`ftc.sim.trajectory`), its
metadata and its model-mismatch series (:mod:`ftc.sim.mismatch`) into one ``.rrd`` file that
the Rerun viewer opens offline (``rerun FILE.rrd``). Nothing is logged step by step: every
series goes in with one ``send_columns`` call on a single ``time`` timeline of integer
nanoseconds (``t = k dt`` rounded to the nanosecond, so no stamp is truncated).

Entity paths (stable; see ``docs/recording.md`` for units, colours and meaning)::

    /robot                      view coordinates (MuJoCo world: right-handed, z up)
    /robot/base/<geom>          static geoms of the world body (the motor housing)
    /robot/rotor, /robot/link   rotation about the joint axis (+y) by theta_m / theta_l
    /robot/<body>/<geom>        each body's geoms, solid (type, size, pose, colour: MuJoCo)
    /robot/reference/...        the reference robot: translucent sleeve, ref_theta_m/_l
    /robot/scale                arc with ticks every 0.1 rad of theta_l
    /states/<state>             plant, reference, estimate     [rad] or [rad/s]
    /errors/tracking/angles     theta_m, theta_l: plant - reference   [rad]
    /errors/tracking/rates      omega_m, omega_l                      [rad/s]
    /errors/estimation/...      the same for estimate - plant
    /errors/fault               fhat - f                       [V]
    /fault                      f, fhat                        [V]
    /control                    u, u_f, u_c, u_act             [V]
    /memberships                mu_1, mu_2                     [-]
    /premise                    xi, in_sector                  [-]
    /disturbance                d                              [-]
    /mismatch/shadow            theta_m, omega_m, theta_l, omega_l  x_shadow - x
    /mismatch/residual          same, one-step prediction residuals
    /mismatch/design/shadow     same against the nominal design model
    /mismatch/design/residual   (the raw /mismatch series: full-rate recordings only)
    /log10/mismatch/...         log10 max(|e|, 1e-20) of each /mismatch series
    /phases/<lane>              state lanes: fault windows, sector, saturation, run
    /other/<column>             any further trajectory column
    /events                     text log: fault windows, divergence, sector, saturation
    /run/info                   text document: scenario, dt, parameters, R, summary

Series names carry their unit (``"plant [rad]"``); layout, units and colours are in
:mod:`ftc.io.recording_layout`, the 3D robot in :mod:`ftc.io.recording_robot`, events and
lanes in :mod:`ftc.io.recording_events`. With ``every > 1`` the recording is a viewing
recording: every ``every``-th row of the trajectory and the last.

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
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import rerun as rr
from rerun.error_utils import catch_and_log_exceptions

from ftc import FTCError, __version__
from ftc.files.atomic import write_bytes_atomic
from ftc.io.recording_events import (
    PHASE_COLOURS,
    phase_lanes,
    saturation_events,
    sector_events,
)
from ftc.io.recording_layout import (
    ERROR_ENTITIES,
    GREY,
    LOG10_FLOOR,
    TRAJECTORY_ENTITIES,
    VERMILLION,
    WIDTHS,
    Line,
    default_blueprint,
    log10_ranges,
    series_colours,
    series_layout,
)
from ftc.io.recording_robot import (
    REFERENCE_ROBOT,
    ROBOT_BODIES,
    SCALE_TICK,
    body_poses,
    joint_column,
    log_robot_static,
    robot_eye,
)
from ftc.model.params import Params
from ftc.provenance import versions, viewer_requirement
from ftc.sim.trajectory import COLUMNS

#: Name of the one timeline (a duration, integer nanoseconds).
TIMELINE = "time"

#: Suffix of temporary files; the full name is ``.<name>.<pid>.<hex>`` + this.
TEMP_SUFFIX = ".rrd-partial"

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
    phases = phase_lanes(traj, meta.fault_windows, meta.voltage_limit)
    y_ranges = log10_ranges(layout)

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
    skipped = log_robot_static(rec, model, reference)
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
    "ERROR_ENTITIES",
    "ROBOT_BODIES",
    "TIMELINE",
    "TRAJECTORY_ENTITIES",
    "RunMeta",
    "body_poses",
    "default_blueprint",
    "phase_lanes",
    "saturation_events",
    "sector_events",
    "series_layout",
    "stale_temporaries",
    "time_ns",
    "viewing_every",
    "viewing_rows",
    "write_recording",
]
