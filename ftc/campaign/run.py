"""Running a campaign end to end: resolve gains, plan, execute, store, summarise.

:func:`run_campaign` is what ``ftc campaign`` calls. The client (this process) resolves
every gains set once (the certified design is designed here, on the nominal design
model), checks Assumption 4 for each, fingerprints the campaign, opens the result store
(resuming if asked), then hands the batches that are not complete yet to an executor and
appends each finished batch's rows as it arrives. Tasks are built lazily, so neither the
client nor the workers hold more than a window of batches.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from ftc import FTCError, InternalError
from ftc.campaign.certified import (
    BoxCertificate,
    certificate_digest,
    decay_spec,
    judge,
    obtain_certificate,
)
from ftc.campaign.executors import BatchResult, BatchTask, Executor, UnitInfo, make_executor
from ftc.campaign.scheduler import CONNECT_TIMEOUT
from ftc.campaign.store import ResultStore, iter_rows, write_table
from ftc.config.campaign import Campaign
from ftc.control.gains import Gains
from ftc.control.laws import LoopMatrices
from ftc.files.outdir import CAMPAIGN_FILES, CAMPAIGN_PATTERNS, Owner, claim
from ftc.progress import RunProgress
from ftc.provenance import created, stamp
from ftc.suite.batch import design_model


def simulated(rows: list[dict[str, Any]], per_run: float) -> tuple[float, float]:
    """Simulated seconds of a batch's result rows, and the seconds its diverged runs did
    not simulate (each run ``per_run`` long, or up to ``diverged_at``)."""
    sim = skipped = 0.0
    for r in rows:
        t = r.get("diverged_at")
        done = per_run if t is None or t != t else min(float(t), per_run)  # NaN: completed
        sim += done
        skipped += per_run - done
    return sim, skipped


def resolve_gain_sets(camp: Campaign) -> list[Gains]:
    """The gains of every gains set, resolved once, Assumption 4 checked for each."""
    # here, not at the top: a program importing this module (a worker process re-runs its
    # main module) need not import the LMI solvers (cvxpy: 1.4 s) unless it designs
    from ftc.suite.gains import GainsResolver

    resolve = GainsResolver()
    out = []
    for g, gs in enumerate(camp.gains):
        s = camp.scenario_of(camp.sample(0), g)
        try:
            gains = resolve(s)
            LoopMatrices.stack(
                [design_model(s, gains)], [gains], [s.controller.observer]
            ).check_assumption4()
        except FTCError as exc:  # its kind kept: an infeasible design stays exit 3
            raise type(exc)(f"gains set {gs.label!r}: {exc}") from None
        out.append(gains)
    return out


def gains_digest(g: Gains) -> str:
    """SHA-256 of the gains' matrices and settings (not the provenance: its time stamps and
    solver timings differ between two designs of the same gains)."""
    data = {k: v for k, v in g.to_json().items() if k != "provenance"}
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def make_task(
    camp: Campaign, j: int, gains: list[Gains], cert: BoxCertificate | None = None
) -> BatchTask:
    """Batch ``j``: its scenarios (built from the seed), gains and unit data; with a box
    certificate also what its workers need to measure the decay
    (:func:`ftc.campaign.certified.decay_spec`)."""
    units, scen, gl = [], [], []
    cache: dict[int, Any] = {}
    for u in camp.batch_units(j):
        s, g = camp.unit(u)
        smp = cache.get(s) or cache.setdefault(s, camp.sample(s))
        units.append(
            UnitInfo(
                u, s, camp.gains[g].label, smp.seed, smp.family, smp.values, smp.factors,
                smp.region,
            )
        )  # fmt: skip
        scen.append(camp.scenario_of(smp, g))
        gl.append(gains[g])
    decay = None if cert is None else decay_spec(camp, cert, gl[0], scen)
    return BatchTask(j, tuple(units), tuple(scen), tuple(gl), decay)


@dataclass
class CampaignOutcome:
    """What a finished campaign produced."""

    out: Path
    summary: dict[str, Any]
    ran_batches: int
    skipped_units: int
    wall_s: float
    #: Wall time [s] of each phase: gains (resolve/design), simulate (the batches),
    #: summary (table, summary, plots), record (worst cases re-run and recorded).
    phases: dict[str, float] = field(default_factory=dict)
    #: Scenario-steps simulated in this call, and the largest worker's peak memory [MiB].
    steps: int = 0
    worker_rss_mb: float = 0.0


def manifest_of(camp: Campaign, fp: str, gains: list[Gains]) -> dict[str, Any]:
    """The ``campaign.json`` manifest (see :mod:`ftc.campaign.store`)."""
    prov = stamp()
    return {
        "tool": prov["tool"],
        "fingerprint": fp,
        "name": camp.name,
        "source": camp.source,
        "created": prov["created"],
        "samples": camp.n_samples,
        "gains": [
            {"label": gs.label, "name": g.name, "digest": gains_digest(g)}
            for gs, g in zip(camp.gains, gains, strict=True)
        ],
        "units": camp.n_units,
        "batch_size": camp.batch_size,
        "batches": camp.n_batches,
        "unit_order": "unit = sample * len(gains) + gains index; batch j = units "
        "[j * batch_size, (j + 1) * batch_size)",
        "versions": prov["versions"],
        "spec": camp.spec_json(),
    }


def campaign_owner(camp: Campaign, fp: str) -> Owner:
    """What a campaign writes into its output directory (:func:`ftc.files.outdir.claim`)."""
    label = f"campaign {camp.name}, fingerprint {fp[:12]}"
    return Owner("campaign", fp, label, CAMPAIGN_FILES, CAMPAIGN_PATTERNS)


def run_campaign(
    camp: Campaign,
    out: Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    connect_timeout: float = CONNECT_TIMEOUT,
    executor: Executor | None = None,
    resume: bool = False,
    overwrite: bool = False,
    recordings: bool = True,
    plots: bool = True,
    stream: IO[str] | None = None,
    progress: Callable[[str, int, float], RunProgress] | None = None,
    on_batch: Callable[[BatchResult], None] | None = None,
) -> CampaignOutcome:
    """Run (or resume) a campaign into ``out`` and write its summary.

    Parameters
    ----------
    camp
        The campaign (:func:`ftc.config.campaign.load_campaign`).
    out
        Output directory (see :mod:`ftc.campaign.store` for its files).
    workers, scheduler
        Local worker processes (default: one per core; 1 runs in this process) or the
        address of a Dask scheduler. Ignored when ``executor`` is given.
    connect_timeout
        Seconds the connection to the scheduler may take (:func:`ftc.campaign.scheduler.connect`);
        nothing is written to ``out`` before the scheduler is confirmed.
    resume, overwrite
        Continue the campaign already in ``out`` / discard a previous one there.
    recordings, plots
        Re-run the worst cases with a recording / draw the sensitivity plots.
    stream
        Where the campaign's messages go (stdout by default).
    progress
        Makes a progress display (:class:`ftc.progress.RunProgress`) from what it is for
        (``""`` for the batches, ``"recording"`` for the worst cases), the runs to do and
        their simulated seconds. The batches' display counts each batch's runs as its
        rows are stored (a diverged run counts its simulated time up to its divergence),
        and in between shows the simulated seconds of the batches in flight as the
        executor reports them (:meth:`ftc.campaign.executors.Executor.run`); the
        recordings' display advances within each group of re-runs. None: no progress.
    on_batch
        Called with every finished batch after its rows are stored (tests use it to kill
        workers mid-campaign).
    """
    from ftc.campaign.summary import build_summary, plot_sensitivity, record_cases, write_summary
    from ftc.io.html import write_campaign_html

    t0 = time.perf_counter()
    phases: dict[str, float] = {}
    steps, rss = 0, 0.0
    stream = stream or sys.stdout
    # the executor first: an unreachable scheduler fails before --out is touched, and a
    # process pool's workers start (and load the engine) while the gains are designed
    ex = executor or make_executor(workers, scheduler, connect_timeout)
    try:
        ex.start()
        gains = resolve_gain_sets(camp)
        cert = None if camp.certificate is None else obtain_certificate(camp, gains[0])
    except BaseException:
        ex.abort()  # nothing of the campaign's is running yet
        raise
    phases["gains"] = time.perf_counter() - t0
    digests = [gains_digest(g) for g in gains]
    if cert is not None:  # a resumed campaign must check the same certificate
        digests.append(certificate_digest(cert))
    fp = camp.fingerprint(digests)
    out = Path(out)
    ran = 0
    try:  # then the directory: locked, and no other run's outputs in it (ftc.files.outdir)
        outdir = claim(out, campaign_owner(camp, fp), overwrite=overwrite)
    except BaseException:
        ex.close()
        raise
    try:
        store = ResultStore(out, fp, manifest_of(camp, fp, gains), resume, overwrite)
    except BaseException:
        ex.close()
        outdir.release()
        raise
    with outdir:
        with store:
            already = len(store.done & set(range(camp.n_units)))
            todo = [
                j
                for j in range(camp.n_batches)
                if any(u not in store.done for u in camp.batch_units(j))
            ]
            if store.n_torn:
                torn = out / "results.jsonl"
                print(f"campaign: dropped a torn last line of {torn}", file=stream)
            if already:
                print(
                    f"campaign: resuming, {already} of {camp.n_units} runs already stored",
                    file=stream,
                )
            t_sim = time.perf_counter()
            if not todo:
                ex.close()
            else:
                print(
                    f"campaign {camp.name}: {camp.n_units - already} runs in {len(todo)} batches "
                    f"of <= {camp.batch_size} on {ex.describe()} -> {out}",
                    file=stream,
                    flush=True,
                )
                per_run = camp.base.steps * camp.base.dt
                todo_runs = camp.n_units - already
                shown = None if progress is None else progress("", todo_runs, todo_runs * per_run)

                def tasks() -> Iterator[BatchTask]:
                    for j in todo:
                        yield make_task(camp, j, gains, cert)

                try:
                    with ex:
                        live = shown if shown is not None and shown.enabled else None
                        for res in ex.run(tasks(), live):
                            new = store.append(res.rows)
                            ran += 1
                            steps += res.steps
                            rss = max(rss, res.rss_mb)
                            if shown is not None:
                                shown.add(new, *simulated(res.rows, per_run))
                            if on_batch is not None:
                                on_batch(res)
                except (KeyboardInterrupt, FTCError, OSError):  # OSError: a full disk
                    n = len(store.done & set(range(camp.n_units)))
                    print(
                        f"\ncampaign: stopped with {n} of {camp.n_units} runs stored in {out}; "
                        "--resume continues",
                        file=stream,
                        flush=True,
                    )
                    raise
                finally:
                    if shown is not None:
                        shown.close()
            phases["simulate"] = time.perf_counter() - t_sim
            t_sum = time.perf_counter()
            missing = camp.n_units - len(store.done & set(range(camp.n_units)))
            if missing:
                raise InternalError(
                    f"{missing} runs are missing after the campaign (--resume retries)"
                )
            write_table(out)
        summary, cols = build_summary(camp, out)
        if cert is not None:
            summary["certificate"] = judge(camp, cert, list(iter_rows(out)))
            summary["passed"] = summary["passed"] and summary["certificate"]["consistent"]
        summary["fingerprint"] = fp
        summary["files"] = {"results": "results.jsonl", "table": "results.parquet"}
        # plots and recordings are made again: none of a previous run's may stay beside them
        outdir.remove(CAMPAIGN_PATTERNS)
        if plots:
            made = plot_sensitivity(camp, cols, out / "plots")
            summary["plots"] = [f"plots/{f}" for f in made]
        phases["summary"] = time.perf_counter() - t_sum
        t_rec = time.perf_counter()
        summary["recorded"] = (
            record_cases(camp, summary, out, gains, progress=progress) if recordings else []
        )
        phases["record"] = time.perf_counter() - t_rec
        summary["wall_time_s"] = round(time.perf_counter() - t0, 3)
        summary["phases_s"] = {k: round(v, 3) for k, v in phases.items()}
        summary["created"] = created()
        write_campaign_html(out, summary)  # before summary.json, which is the last word
        write_summary(out / "summary.json", summary)
        wall = time.perf_counter() - t0
        return CampaignOutcome(out, summary, ran, already, wall, phases, steps, rss)
