"""An envelope search end to end: gains once, points through the campaign executors and
store, the boundaries into ``envelope.json``.

The output directory is claimed like a campaign's (:func:`ftc.files.outdir.claim`, command
``envelope``) and holds the campaign store's files (:mod:`ftc.campaign.store`:
``campaign.json``, the manifest with the envelope's fingerprint, and ``results.jsonl``, one
row per evaluated point, its quantities under ``factors``), then at the end, each written
atomically, the figure ``envelope.png`` (:func:`ftc.io.envelope_figure.envelope_figure`),
the page ``report.html`` (:mod:`ftc.io.html.envelope`) and ``envelope.json``, last. Every
round's points run as batch tasks (:class:`ftc.campaign.executors.BatchTask`, one per
worker) on the campaign executors, and
each finished batch's rows are appended (fsync) before the next round. ``resume`` replays
the search (:func:`ftc.envelope.search.search`) against the stored rows: a point already
stored is read back, never run again.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from ftc import FTCError
from ftc.campaign.executors import BatchTask, Executor, UnitInfo, make_executor
from ftc.campaign.run import gains_digest, simulated
from ftc.campaign.store import ResultStore, iter_rows
from ftc.config.box import ParamBox
from ftc.control.gains import Gains
from ftc.envelope.certificate import check_certificate
from ftc.envelope.saturation import check_saturation
from ftc.envelope.search import Point, SearchOutcome, Verdict, search
from ftc.envelope.spec import EnvelopeSpec, describe, point_scenario
from ftc.files.atomic import write_json_atomic
from ftc.files.outdir import Owner, claim
from ftc.io.envelope_figure import envelope_figure
from ftc.io.html.envelope import write_envelope_html
from ftc.io.report import json_safe
from ftc.progress import RunProgress
from ftc.provenance import stamp
from ftc.suite.gains import GainsResolver

__all__ = ["ENVELOPE", "EnvelopeOutcome", "run_envelope"]

#: Makes the progress display of one round (label, runs, simulated seconds), as campaigns do.
Progress = Callable[[str, int, float], RunProgress]

ENVELOPE = "envelope.json"
#: What an envelope writes into its directory (what ``--overwrite`` removes).
ENVELOPE_FILES = ("campaign.json", "results.jsonl", "envelope.png", "report.html", ENVELOPE)


@dataclass
class EnvelopeOutcome:
    """The report written (``envelope.json``'s content) and the runs made by this call."""

    report: dict[str, Any]
    ran: int
    reused: int


class PointRunner:
    """``evaluate`` of the search: stored points read back, the others run and stored."""

    def __init__(
        self,
        spec: EnvelopeSpec,
        gains: Gains,
        store: ResultStore,
        ex: Executor,
        progress: Progress | None = None,
    ) -> None:
        self.spec, self.gains, self.store, self.ex = spec, gains, store, ex
        self.progress, self.round = progress, 0
        self.paths = [q.path for q in spec.quantities]
        self.rows: dict[Point, dict[str, Any]] = {}
        for row in iter_rows(store.out):
            f = row.get("factors") or {}
            if all(p in f for p in self.paths):
                self.rows[tuple(float(f[p]) for p in self.paths)] = row
        self.next_unit = max(store.done, default=-1) + 1
        self.next_batch = 1 + max((int(r.get("batch", 0)) for r in self.rows.values()), default=-1)
        self.ran = self.reused = 0

    def verdict(self, row: dict[str, Any]) -> Verdict:
        crit = row.get("criteria") or []
        out = []
        for c in crit:
            m = c.get("margin")
            m = (math.inf if c["passed"] else -math.inf) if m is None else float(m)
            out.append((bool(c["passed"]) and not row.get("diverged"), m))
        if len(out) != len(self.spec.criteria):
            return [(False, -math.inf)] * len(self.spec.criteria)
        return out

    def __call__(self, points: list[Point]) -> dict[Point, Verdict]:
        missing = [p for p in points if p not in self.rows]
        self.reused += len(points) - len(missing)
        if missing:
            per = max(1, math.ceil(len(missing) / max(1, self.ex.slots)))
            tasks = []
            for j in range(0, len(missing), per):
                chunk = missing[j : j + per]
                units, scen = [], []
                for p in chunk:
                    values = dict(zip(self.paths, p, strict=True))
                    s = point_scenario(self.spec, values)
                    u = self.next_unit
                    self.next_unit += 1
                    units.append(UnitInfo(u, u, self.gains.name, s.seed, None, {}, values))
                    scen.append(s)
                tasks.append(
                    BatchTask(self.next_batch, tuple(units), tuple(scen), (self.gains,) * len(scen))
                )
                self.next_batch += 1
            self.round += 1
            per_run = self.spec.base.steps * self.spec.base.dt
            shown = (
                None
                if self.progress is None
                else self.progress(f"round {self.round}", len(missing), len(missing) * per_run)
            )
            try:
                live = shown if shown is not None and shown.enabled else None
                for res in self.ex.run(tasks, live):
                    self.store.append(res.rows)
                    for row in res.rows:
                        f = row["factors"]
                        self.rows[tuple(float(f[q]) for q in self.paths)] = row
                    if shown is not None:
                        shown.add(len(res.rows), *simulated(res.rows, per_run))
            finally:
                if shown is not None:
                    shown.close()
            self.ran += len(missing)
        return {p: self.verdict(self.rows[p]) for p in points}


def envelope_owner(spec: EnvelopeSpec, fp: str) -> Owner:
    """What an envelope writes into its output directory (:func:`ftc.files.outdir.claim`)."""
    label = f"envelope of {spec.base.name}, fingerprint {fp[:12]}"
    return Owner("envelope", fp, label, ENVELOPE_FILES, ())


def lines_of(spec: EnvelopeSpec) -> list[tuple[float, ...]]:
    """The fixed values of each line: ``[()]``, or the grid of the first quantity."""
    if len(spec.quantities) == 1:
        return [()]
    q = spec.quantities[0]
    n = spec.grid - 1
    values = [q.lo + (q.hi - q.lo) * i / n for i in range(n)] + [q.hi]
    return [(v,) for v in values]


def run_envelope(
    spec: EnvelopeSpec,
    out: Path,
    *,
    workers: int = 1,
    scheduler: str | None = None,
    resume: bool = False,
    overwrite: bool = False,
    max_rounds: int | None = None,
    box: ParamBox | None = None,
    stream: IO[str] | None = None,
    progress: Progress | None = None,
) -> EnvelopeOutcome:
    """Search the envelope ``spec`` into ``out``; see the module docstring.

    ``max_rounds`` stops the search after that many rounds (the report then says
    ``complete: false``; ``resume`` continues it); ``box``: also check the robust
    certificate over it (:func:`ftc.envelope.certificate.check_certificate`); ``progress``
    makes each round's progress display (:class:`ftc.progress.RunProgress`; None: none),
    counted per finished batch as a campaign's is.
    """
    stream = stream or sys.stdout
    t0 = time.perf_counter()
    gains = GainsResolver()(spec.base)  # once, before any simulation (a design: here)
    fp = spec.fingerprint(gains_digest(gains))
    ex = make_executor(workers, scheduler)
    try:
        outdir = claim(Path(out), envelope_owner(spec, fp), overwrite=overwrite)
    except BaseException:
        ex.close()
        raise
    manifest = {**stamp(), "fingerprint": fp, "name": spec.base.name, "envelope": spec.to_json()}
    try:
        store = ResultStore(Path(out), fp, manifest, resume, overwrite)
    except BaseException:
        ex.close()
        outdir.release()
        raise
    with outdir, store, ex:
        runner = PointRunner(spec, gains, store, ex, progress)
        if runner.rows:
            print(f"envelope: resuming, {len(runner.rows)} points already stored", file=stream)
        q = spec.searched
        print(
            f"envelope {spec.base.name}: {q.path} in [{q.lo:g}, {q.hi:g}] to {spec.resolution:g}, "
            f"{len(spec.criteria)} criteria, {spec.points} points per bracket per round on "
            f"{ex.describe()} -> {out}",
            file=stream,
            flush=True,
        )
        try:
            found = search(
                lines_of(spec), q.lo, q.hi, len(spec.criteria), spec.resolution, spec.points,
                runner, max_rounds,
            )  # fmt: skip
        except (KeyboardInterrupt, FTCError, OSError):
            print(
                f"\nenvelope: stopped with {len(store.done)} points stored in {out}; "
                "--resume continues",
                file=stream,
                flush=True,
            )
            raise
        report = build_report(spec, gains, fp, found, runner, time.perf_counter() - t0, box)
        plain = json_safe(report)
        envelope_figure(plain, Path(out) / "envelope.png")
        write_envelope_html(Path(out), plain)  # before envelope.json, the last file
        write_json_atomic(Path(out) / ENVELOPE, plain)
    return EnvelopeOutcome(report, runner.ran, runner.reused)


def build_report(
    spec: EnvelopeSpec,
    gains: Gains,
    fp: str,
    found: SearchOutcome,
    runner: PointRunner,
    wall: float,
    box: ParamBox | None = None,
) -> dict[str, Any]:
    """``envelope.json`` (schema in ``docs/envelope.md``)."""
    results = []
    n_bound = 0
    for r in found.results:
        c = spec.criteria[r.criterion]
        entry: dict[str, Any] = {
            "criterion": describe(c),
            "metric": c.metric,
            "status": r.status,
            "boundaries": [
                {
                    "lo": b.a,
                    "hi": b.b,
                    "passes": "below" if b.passed_a else "above",
                    "margin_lo": b.margin_a,
                    "margin_hi": b.margin_b,
                }
                for b in r.brackets
            ],
        }
        if r.line:
            entry["at"] = {spec.quantities[0].path: r.line[0]}
        n_bound += len(r.brackets)
        results.append(entry)
    total = len(runner.rows)
    keyed = [
        (p, point_scenario(spec, dict(zip(runner.paths, p, strict=True))), row)
        for p, row in runner.rows.items()
    ]
    cert = check_certificate(spec.base, gains, [(s, row) for _, s, row in keyed], box)
    sat, status = check_saturation(spec.base, gains, keyed, [describe(c) for c in spec.criteria])
    if sat is not None:
        cert["saturation"] = sat
        cert["consistent"] = cert["consistent"] and sat["consistent"]
    evaluated = []
    for p, row in sorted(runner.rows.items()):
        evaluated.append(point_row(p, row, len(spec.criteria)))
        if p in status:
            evaluated[-1]["saturation"] = status[p]
    return {
        **stamp(),
        "fingerprint": fp,
        "gains": {"name": gains.name, "digest": gains_digest(gains)},
        **spec.to_json(),
        "complete": found.complete,
        "rounds": found.rounds,
        "evaluated": found.points,
        "runs": total,
        "runs_per_boundary": (total / n_bound) if n_bound else None,
        "wall_time_s": round(wall, 3),
        "certificate": cert,
        "results": results,
        "points": evaluated,
    }


def point_row(p: Point, row: dict[str, Any], n_criteria: int) -> dict[str, Any]:
    """One evaluated point of ``envelope.json``: its quantities' values (in ``vary``'s
    order), and per criterion the verdict and signed margins (absolute, relative; null for
    an infinite margin, as in report.json); a diverged run fails every criterion."""
    crit = list(row.get("criteria") or [])
    crit += [{}] * (n_criteria - len(crit))
    dead = bool(row.get("diverged"))
    return {
        "values": list(p),
        "diverged": dead,
        "passed": [bool(c.get("passed")) and not dead for c in crit[:n_criteria]],
        "margin": [c.get("margin") for c in crit[:n_criteria]],
        "margin_rel": [c.get("margin_rel") for c in crit[:n_criteria]],
    }
