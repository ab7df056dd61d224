"""What a recording plots and how the viewer lays it out.

:func:`series_layout` maps a trajectory table and its model-mismatch series to entities
of named series (:class:`Line`: key, values, unit), adding the errors of
:data:`ERROR_ENTITIES` and the log10 copies of the mismatch; :func:`series_colours` gives
each series of a plot its own colour; :func:`default_blueprint` is the viewer layout stored
in the file (see ``docs/recording.md`` for every entity path).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from rerun.blueprint.encodings import TextLogColumn

from ftc.sim.trajectory import STATE

#: Entity path -> (series name, trajectory column), for the trajectory table.
TRAJECTORY_ENTITIES: dict[str, tuple[tuple[str, str], ...]] = {
    **{
        f"/states/{s}": (("plant", s), ("reference", f"ref_{s}"), ("estimate", f"est_{s}"),
                         ("measured", f"y_{s}"))  # fmt: skip
        for s in STATE
    },
    "/fault": (("f", "f"), ("fhat", "fhat")),
    "/control": (("u", "u"), ("u_f", "u_f"), ("u_c", "u_c"), ("u_act", "u_act")),
    "/memberships": (("mu_1", "mu_1"), ("mu_2", "mu_2")),
    "/premise": (("xi", "xi"), ("in_sector", "in_sector")),
    "/disturbance": (("d", "d"),),
}

#: Units of the trajectory's signals, shown in every series name as ``"<name> [<unit>]"``.
UNITS: dict[str, str] = {
    "theta_m": "rad", "omega_m": "rad/s", "theta_l": "rad", "omega_l": "rad/s",
    "f": "V", "fhat": "V", "u": "V", "u_f": "V", "u_c": "V", "u_act": "V",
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
    "plant": SKY, "reference": ORANGE, "estimate": PURPLE, "measured": GREEN,
    "f": VERMILLION, "fhat": SKY, "fhat - f": PURPLE,
    "u": GREY, "u_f": ORANGE, "u_c": GREEN, "u_act": SKY,
    "mu_1": ORANGE, "mu_2": SKY, "xi": ORANGE, "in_sector": GREEN, "d": GREY,
    "theta_m": VERMILLION, "omega_m": YELLOW, "theta_l": SKY, "omega_l": GREEN,
}  # fmt: skip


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
    return UNITS.get(column.removeprefix("ref_").removeprefix("est_").removeprefix("y_"), "")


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
            layout[f"/other/{path_part(col)}"] = [Line(col, traj[col])]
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


def path_part(name: str) -> str:
    return rr.escape_entity_path_part(name)



#: Titles of the plots (entity -> view name); units are in the series names.
TITLES = {
    "/errors/tracking/angles": "tracking error: plant - reference (angles)",
    "/errors/tracking/rates": "tracking error: plant - reference (rates)",
    "/errors/estimation/angles": "estimation error: estimate - plant (angles)",
    "/errors/estimation/rates": "estimation error: estimate - plant (rates)",
    "/errors/fault": "fault estimation error: fhat - f",
    "/fault": "fault f and its estimate fhat",
    "/control": "control: nominal u, FTC u_f, sent u_c, actuator u_act",
    "/memberships": "memberships",
    "/premise": "premise xi = sin(theta_l)/theta_l",
    "/disturbance": "disturbance d",
}


def _title(entity: str) -> str:
    if entity in TITLES:
        return TITLES[entity]
    if entity.startswith("/states/"):
        return f"{entity.removeprefix('/states/')}: plant, reference (5), estimate (7), measured"
    if entity.startswith(LOG10_ROOT + "/mismatch"):
        rest = entity.removeprefix(LOG10_ROOT + "/mismatch/")
        model = "design model" if rest.startswith("design/") else "plant model"
        kind = rest.rpartition("/")[2]
        what = "x_shadow - x" if kind == "shadow" else "one-step residual"
        return f"{model}: log10 |{what}| (0 at {math.log10(LOG10_FLOOR):g})"
    return entity.strip("/")


#: The events table shows time, level and text (every event is on ``/events``).
_EVENT_COLUMNS = rrb.archetypes.TextLogColumns(
    text_log_columns=[
        TextLogColumn(kind=kind, visible=kind != "EntityPath")
        for kind in ("EntityPath", "LogLevel", "Body")
    ]
)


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
            rrb.TextLogView(origin="/events", name="events", columns=_EVENT_COLUMNS),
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



def log10_ranges(layout: Mapping[str, list[Line]]) -> dict[str, tuple[float, float]]:
    """y ranges of the log10 plots: from the floor to one decade above the largest value."""
    out = {}
    for entity, lines in layout.items():
        if entity.startswith(LOG10_ROOT):
            vals = np.concatenate([x.values for x in lines])
            top = np.nanmax(vals) if np.isfinite(vals).any() else 0.0
            out[entity] = (math.log10(LOG10_FLOOR) - 0.5, float(max(math.ceil(top) + 1, -14)))
    return out
