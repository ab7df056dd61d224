"""``ftc validate``: load scenarios, run them on the MuJoCo plant, judge the results.

The steps are plain functions so that campaigns and tests reuse them:
:func:`collect_scenarios` (all input checked before any work), then the gains resolved
(:func:`ftc.suite.gains.resolve_gains`), :func:`run_suite` (simulate, then add
model-mismatch statistics) and :func:`judge` (criteria); :mod:`ftc.suite.outputs` writes
tables, recordings, report.json, JUnit XML and figures.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from ftc import FTCError
from ftc.config.criteria import evaluate_criteria
from ftc.config.scenario import Scenario, load_scenario
from ftc.control.gains import Gains
from ftc.control.timing import Timing
from ftc.files.names import printable
from ftc.files.reading import path_kind
from ftc.io.recording import saturation_events, sector_events
from ftc.model.params import Params
from ftc.model.plant import PlantSettings, load_model
from ftc.model.ts import TSModel
from ftc.progress import RunProgress
from ftc.resources import VALIDATION_DIR, shipped
from ftc.sim.mismatch import mismatch_stats
from ftc.sim.runsize import (
    Estimate,
    check,
    notify,
    recorded_rows,
    suite_memory,
    suite_time,
)
from ftc.suite.batch import RunResult, batch_key, fault_events, run_scenarios

DEFAULT_SUITE = VALIDATION_DIR / "paper"


def collect_scenarios(paths: list[str]) -> list[Scenario]:
    """Scenario files from paths (files, or directories of ``*.toml``), fully validated.

    A path that does not exist but names a shipped suite or scenario (``paper``,
    ``validation/soak``, ``soak/soak_design``) is read from the installed package
    (:func:`ftc.resources.shipped`), so the shipped suites run from any directory.

    Checked before any simulation, each error one line naming the file and the key: every
    file (:func:`ftc.config.scenario.load_scenario`), the names (unique) and the scenarios that
    relative criteria refer to, the size of the whole run (refused above the memory limit,
    :func:`ftc.sim.runsize.check`), every plant (compiled by MuJoCo) and the gains (designed or
    read). The warnings, and a note when the run is large, are printed once all passed.
    """
    files: list[Path] = []
    for raw in paths or [str(DEFAULT_SUITE)]:
        if not raw:
            raise FTCError("an empty scenario path: give a scenario file or a directory")
        p = Path(raw)
        kind = path_kind(p)
        if kind == "missing":
            p = shipped(raw) or p
            kind = path_kind(p)
        if kind == "dir":
            found = sorted(p.glob("*.toml"))
            if not found:
                raise FTCError(f"no scenario files (*.toml) in {printable(p)}")
            files.extend(found)
        elif kind == "missing":
            raise FTCError(f"scenario file not found: {printable(p)}")
        else:
            files.append(p)  # a device or FIFO is refused by the reader
    notes: list[str] = []
    scenarios = [load_scenario(f, notes) for f in files]
    by_name: dict[str, Scenario] = {}
    for s in scenarios:
        if s.name in by_name:
            raise FTCError(
                f"two scenarios are named {s.name!r} ({printable(by_name[s.name].source)} and "
                f"{printable(s.source)})"
            )
        by_name[s.name] = s
    for s in scenarios:
        for i, c in enumerate(s.criteria):
            if c.relative_to is not None and c.relative_to not in by_name:
                raise FTCError(
                    f"{printable(s.source)}: criteria[{i}].relative_to={c.relative_to!r} (on "
                    f"{c.metric}) is not among the scenarios being run"
                )
    big = max(scenarios, key=lambda s: s.steps // s.record_every)
    what = printable(big.source)
    if len(scenarios) > 1:
        what = f"{len(scenarios)} scenarios (the largest: {what})"
    size = check(estimate_suite(scenarios), what)
    for s in scenarios:
        try:
            load_model(s.params, PlantSettings(s.integrator, s.dt))
        except FTCError as exc:
            raise FTCError(f"{printable(s.source)}: plant: {exc}") from None
    notify([*notes, size])
    return scenarios


def judge(results: list[RunResult]) -> list[dict[str, Any]]:
    """Per-run report entries with every criterion's threshold, value and verdict."""
    by_name = {r.scenario.name: r.metrics for r in results}
    runs = []
    for r in results:
        s = r.scenario
        crit = evaluate_criteria(s.criteria, r.metrics, by_name)
        diverged = not math.isnan(r.diverged_at)
        runs.append(
            {
                "name": s.name,
                "description": s.description,
                "source": s.source,
                "settings": {
                    "duration": s.duration,
                    "dt": s.dt,
                    "seed": s.seed,
                    "integrator": s.integrator,
                    "outputs": s.outputs,
                    "controller": vars(s.controller),
                    "plant": s.params.to_dict(),
                    "design_params": s.design_params.to_dict(),
                    "window_start": s.window_start,
                },
                "gains": {"name": r.gains.name, "provenance": r.gains.provenance},
                "metrics": r.metrics,
                "criteria": crit,
                "diverged": diverged,
                "diverged_at": r.diverged_at,
                "diverged_cause": r.diverged_cause or None,
                "events": [list(e) for e in events_of(r)],
                "passed": (not diverged) and all(c["passed"] for c in crit),
            }
        )
    return runs


def events_of(r: RunResult) -> list[tuple[float, str, str]]:
    """Fault onset/end, divergence, sector crossings, actuator saturation and the
    limit-aware law's events (the fault exceeding the actuator's authority, a stuck actuator
    detected) of a run, time-ordered."""
    ev = list(fault_events(r.scenario)) + list(r.events)
    if not math.isnan(r.diverged_at):
        why = f" ({r.diverged_cause})" if r.diverged_cause else ""
        ev.append((r.diverged_at, "ERROR", f"run diverged: stopped{why}"))
    if r.trajectory is not None:
        ev.extend(sector_events(r.trajectory))
        ev.extend(saturation_events(r.trajectory, r.scenario.voltage_limit))
    return sorted(ev)


def run_suite(
    scenarios: list[Scenario], gains: list[Gains], progress: RunProgress | None = None
) -> tuple[list[RunResult], list[dict], list[dict]]:
    """Simulate every scenario with its gains (recording trajectories) and add the
    model-mismatch statistics (:func:`run_mismatch`); ``progress`` counts the runs.

    Returns the results (their metrics extended with ``mismatch.*``), and per run the
    mismatch series (for the recording) and summary (for report.json).
    """
    results = run_scenarios(scenarios, gains, record=True, progress=progress)
    series, summaries = [], []
    for r in results:
        ser, summ = run_mismatch(r)
        r.metrics.update(flatten_mismatch(summ))
        series.append(ser)
        summaries.append(summ)
    return results, series, summaries


def design_reference(r: RunResult) -> Params | TSModel | None:
    """The model the controller was built on, when it differs from the plant's."""
    if r.gains.settings.get("model") == "printed":
        return r.design_model
    s = r.scenario
    return s.design_params if s.design_params != s.params else None


def run_mismatch(r: RunResult) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Model-mismatch series and summary of one run (see :mod:`ftc.sim.mismatch`)."""
    s = r.scenario
    if s.record_every > 1:  # the shadow model needs every step's input
        return {}, {"skipped": f"trajectory decimated (record_every = {s.record_every})"}
    series, summary = mismatch_stats(
        r.recorded_trajectory(),
        s.params,
        s.dt,
        r.design_model.R[0],
        design_params=design_reference(r),
    )
    if not isinstance(summary, dict):  # one run's (T,) columns give one summary
        raise TypeError(f"{s.name}: mismatch_stats gave a batch summary for one run")
    return series, summary


def flatten_mismatch(summary: dict[str, Any]) -> dict[str, float]:
    """Metrics ``mismatch.[design.]{shadow,residual}_{rms,max}.<state>`` from a summary."""
    out: dict[str, float] = {}
    for prefix, block in (
        ("mismatch.", summary.get("model")),
        ("mismatch.design.", summary.get("design")),
    ):
        if not block:
            continue
        for kind in ("shadow", "residual"):
            for stat in ("rms", "max"):
                for state, v in (block.get(kind, {}).get(stat) or {}).items():
                    out[f"{prefix}{kind}_{stat}.{state}"] = math.nan if v is None else float(v)
    return out


def estimate_suite(scenarios: Iterable[Scenario]) -> Estimate:
    """Estimate of ``ftc validate`` on ``scenarios``, recordings and figures included.

    Scenarios sharing a :func:`ftc.suite.batch.batch_key` run as one batch
    (:func:`ftc.suite.batch.run_scenarios`), on the loop its timing and sensing hooks
    choose (:func:`ftc.sim.runsize.run_time`); every trajectory is kept until the outputs
    are written. The design of ``"design"`` gains (a few seconds) is not counted.
    """
    groups: dict[tuple[float, int, str, int, Timing], list[Scenario]] = {}
    rows: list[int] = []
    for s in scenarios:
        groups.setdefault(batch_key(s), []).append(s)
        rows.append(recorded_rows(s.steps, s.record_every))
    batch = max((len(g) for g in groups.values()), default=0)
    steps = max((k[1] for k in groups), default=0)
    times = [(k[1], len(g), k[4], any(s.sensing for s in g)) for k, g in groups.items()]
    return Estimate(len(rows), steps, suite_memory(rows, batch), suite_time(times, rows))
