"""Running campaign batches: the batch task, and serial, process-pool and Dask executors.

A :class:`BatchTask` carries everything a worker needs for one batch (the scenarios, the
resolved gains, the per-unit sample data), so a worker never reads campaign or gains files
and never designs gains: :func:`run_task` is a pure function of its task. The engine is
deterministic, so a batch gives bit-identical rows wherever it runs.

Executors yield :class:`BatchResult` objects as batches finish, with a bounded number of
batches in flight (memory stays flat in the number of scenarios):

* :class:`SerialExecutor` runs in this process (``--workers 1``);
* :class:`ProcessExecutor` runs on a ``concurrent.futures.ProcessPoolExecutor`` (forkserver
  processes, one MuJoCo thread and one BLAS thread each). A worker process that dies
  (killed, out of memory) breaks the pool; the pool is rebuilt and the batches that were in
  flight run again (at most :data:`MAX_ATTEMPTS` times each);
* :class:`DaskExecutor` submits each batch as a task to a Dask distributed scheduler.
  Dask itself reruns the tasks of a lost worker; a task that still fails (``KilledWorker``
  after the scheduler's allowed failures) is resubmitted under a new key, at most
  :data:`MAX_ATTEMPTS` times.

Given a progress display (:class:`ftc.progress.RunProgress`), an executor also shows the
simulated seconds of the batches in flight as they advance
(:meth:`ftc.progress.RunProgress.set_partial`, fed by a :class:`ftc.progress.LiveSeconds`
in each batch every engine window): the serial executor
straight from the engine's callback; the process pool through a shared-memory array of
doubles, one slot per batch in flight (the worker writes its batch's seconds so far, the
client reads them every :data:`LIVE_POLL_S` seconds while it waits); Dask batches count only
when their results arrive. The runs themselves are counted by whoever stores the results.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import resource
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

from ftc import FTCError, InternalError, OutputError
from ftc.campaign.scheduler import CONNECT_TIMEOUT
from ftc.campaign.scheduler import connect as connect_scheduler
from ftc.config.criteria import evaluate_criteria
from ftc.config.scenario import Scenario
from ftc.control.gains import Gains
from ftc.progress import LiveSeconds

if TYPE_CHECKING:
    from ftc.campaign.certified import DecaySpec
    from ftc.progress import RunProgress

#: How often one batch may be started before the campaign gives up on it.
MAX_ATTEMPTS = 3

#: Environment that keeps each worker process on one thread (BLAS, OpenMP).
SINGLE_THREAD_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
}


@dataclass(frozen=True)
class UnitInfo:
    """What a result row says about its unit besides the run's outcome."""

    unit: int
    sample: int
    gains: str
    seed: int
    family: str | None
    values: dict[str, float]
    factors: dict[str, float]
    #: Certified-box campaigns: ``"inside"`` or ``"outside"`` the box (None otherwise).
    region: str | None = None


@dataclass(frozen=True)
class BatchTask:
    """One batch: scenarios (sharing dt, duration, outputs), their gains and unit data."""

    batch: int
    units: tuple[UnitInfo, ...]
    scenarios: tuple[Scenario, ...]
    gains: tuple[Gains, ...]
    #: Certified-box campaigns: measure each run's decay from its recorded tracking error
    #: (:func:`ftc.campaign.certified.decay_metrics`); None: metrics only, nothing recorded.
    decay: DecaySpec | None = None


@dataclass
class BatchResult:
    """The rows of one finished batch, and where and how long it ran."""

    batch: int
    rows: list[dict[str, Any]]
    wall_s: float
    pid: int
    steps: int
    rss_mb: float = 0.0  # peak resident memory of the process that ran it, so far


def _row(
    info: UnitInfo,
    s: Scenario,
    metrics: dict[str, float],
    diverged_at: float,
    batch: int,
    error: str | None = None,
) -> dict[str, Any]:
    crit = evaluate_criteria(s.criteria, metrics, {})
    diverged = not math.isnan(diverged_at)
    passed = error is None and not diverged and all(c["passed"] for c in crit)
    return {
        "unit": info.unit,
        "batch": batch,
        "sample": info.sample,
        "gains": info.gains,
        "seed": info.seed,
        "family": info.family,
        **({"region": info.region} if info.region is not None else {}),
        "factors": info.factors,
        "plant": s.params.to_dict(),
        "metrics": metrics,
        "criteria": [{k: v for k, v in c.items() if k != "note"} for c in crit],
        "passed": passed,
        "diverged": diverged,
        "diverged_at": diverged_at,
        "error": error,
    }


def _simulate(
    scenarios: list[Scenario],
    gains: list[Gains],
    decay: DecaySpec | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[list[dict], list[float]]:
    from ftc.sim.engine import run_batch
    from ftc.suite.batch import prepare

    inp, _, _ = prepare(scenarios, gains=gains)
    if decay is None:
        out = run_batch(inp, record=False, progress=progress)
        return out.metrics, [float(v) for v in out.diverged_at]
    from ftc.campaign.certified import decay_metrics

    out = run_batch(
        inp, record=True, record_every=scenarios[0].record_every, progress=progress
    )
    assert out.trajectory is not None
    metrics = [
        {**m, **decay_metrics(decay, b, out.trajectory, g.C, s, m)}
        for b, (m, s, g) in enumerate(zip(out.metrics, scenarios, gains, strict=True))
    ]
    return metrics, [float(v) for v in out.diverged_at]


def run_task(task: BatchTask, live: Callable[[float], None] | None = None) -> BatchResult:
    """Run one batch and build its result rows (the function every executor calls).

    A diverging run is stopped and marked by the engine; the rest of the batch goes on. If
    the batch raises anyway (an engine error on one scenario), each scenario is run alone
    so that only the culprit is recorded as an error row, and the campaign continues.
    ``live(sim)`` is told the batch's simulated seconds so far at every engine window
    (:class:`ftc.progress.LiveSeconds`; not while the culprit is sought).
    """
    import time

    t0 = time.perf_counter()
    scen, gains = list(task.scenarios), list(task.gains)
    tracker = None if live is None or not scen else LiveSeconds(scen[0].dt, live)
    try:
        metrics, div = _simulate(scen, gains, task.decay, tracker)
        rows = [
            _row(i, s, m, d, task.batch)
            for i, s, m, d in zip(task.units, scen, metrics, div, strict=True)
        ]
    except Exception:  # isolate the failing scenario, below
        rows = []
        for b, (info, s, g) in enumerate(zip(task.units, scen, gains, strict=True)):
            one = task.decay
            if one is not None:
                one = replace(one, gain_eq=(one.gain_eq[b],))
            try:
                (m,), (d,) = _simulate([s], [g], one)
                rows.append(_row(info, s, m, d, task.batch))
            except Exception as exc:  # recorded as an error row
                msg = " ".join(f"{type(exc).__name__}: {exc}".split())
                tb = traceback.extract_tb(exc.__traceback__)
                where = f" at {tb[-1].filename}:{tb[-1].lineno}" if tb else ""
                rows.append(_row(info, s, {}, math.nan, task.batch, error=msg + where))
    steps = sum(s.steps for s in scen)
    wall = time.perf_counter() - t0
    return BatchResult(task.batch, rows, wall, os.getpid(), steps, peak_rss_mb())


def peak_rss_mb() -> float:
    """Peak resident memory of this process [MiB]: ``VmHWM`` (reset by exec, unlike
    ``ru_maxrss``, which a process started by fork + exec inherits from its parent)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


# --------------------------------------------------------------------------------------
# Executors
# --------------------------------------------------------------------------------------


class Executor:
    """Runs batch tasks and yields their results as they finish (any order)."""

    #: How many workers (slots) the executor runs on.
    slots: int = 1

    def run(
        self, tasks: Iterable[BatchTask], progress: RunProgress | None = None
    ) -> Iterator[BatchResult]:
        """Run ``tasks`` (consumed lazily) and yield each result as its batch finishes;
        show the simulated seconds of the batches in flight on ``progress`` (its partial
        seconds, :meth:`ftc.progress.RunProgress.set_partial`: set to those of the batches
        still in flight, quietly, before each result is yielded, so the caller's count of
        the result's runs replaces the batch's partial seconds)."""
        raise NotImplementedError

    def start(self) -> None:
        """Start the workers now, before the first batch (the process pool: its processes
        start and load the compiled engine while the client designs the gains)."""

    def close(self) -> None:
        """Release the workers (idempotent)."""

    def abort(self) -> None:
        """Stop at once (an exception or Ctrl-C in the client): batches in flight are lost,
        the stored ones are kept."""
        self.close()

    def describe(self) -> str:
        """Where the batches run, for the first progress line."""
        return type(self).__name__

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


class SerialExecutor(Executor):
    """Every batch in this process, one after the other."""

    def run(
        self, tasks: Iterable[BatchTask], progress: RunProgress | None = None
    ) -> Iterator[BatchResult]:
        for t in tasks:
            if progress is None:
                yield run_task(t)
                continue
            res = run_task(t, progress.set_partial)
            progress.set_partial(0.0, show=False)
            yield res

    def describe(self) -> str:
        return "1 worker (this process)"


#: Seconds between two checks of the client process where it cannot be waited on.
PARENT_POLL_S = 0.5

#: Seconds between two looks of the client at the pool's batches in flight (progress).
LIVE_POLL_S = 0.5

#: A pool worker's shared array of the simulated seconds of the batches in flight.
_LIVE: Any = None


def _worker_init(client_pid: int | None = None, live: Any = None) -> None:
    """Initialise a pool worker: one thread, exit when the client process is gone, keep
    the shared array ``live`` its batches write their simulated seconds to, and load the
    compiled engine (:func:`warm_engine`)."""
    global _LIVE
    os.environ.update(SINGLE_THREAD_ENV)
    _LIVE = live
    if client_pid is not None:
        watch_client(client_pid)
    warm_engine()


def warm_engine() -> None:
    """Load the compiled engine (:func:`ftc.sim.kernel.compiled`, from numba's cache) now
    rather than in the first batch, when numba is there. A failure is left to the first
    batch that needs the engine, which reports it."""
    try:
        from ftc.sim import kernel

        if kernel.available():
            kernel.compiled()
    except Exception:  # reported by the batch that meets it again
        pass


def _started() -> None:
    """The task :meth:`ProcessExecutor.start` submits: nothing (its workers' initialiser
    does the work)."""


def run_in_slot(task: BatchTask, slot: int) -> BatchResult:
    """:func:`run_task` in a pool worker, writing the batch's simulated seconds so far into
    slot ``slot`` of the worker's shared array (one writer per slot: the client hands a slot
    to one batch in flight at a time)."""
    live = _LIVE
    if live is None:
        return run_task(task)

    def report(sim: float) -> None:
        live[slot] = sim

    return run_task(task, report)


def watch_client(client_pid: int) -> None:
    """Make this (worker) process exit when the process ``client_pid`` ends, however it ends
    (a SIGKILL included), so a killed campaign leaves no worker behind.

    A forkserver worker's parent is the fork server, not the client, and the fork server
    and the resource tracker each live until every worker has closed its end of their pipes:
    so the workers watch the client themselves, and the fork server and the tracker exit
    after them. On Linux, ``PR_SET_PDEATHSIG`` (SIGKILL) also ends the worker with its
    parent when that is the fork server, and a thread waits on a pidfd of the client; where
    there is no pidfd, the thread polls every :data:`PARENT_POLL_S` seconds whether the
    client still exists and whether this process was re-parented.
    """
    import signal
    import threading

    parent = os.getppid()
    if parent != client_pid and sys.platform.startswith("linux"):
        try:  # the fork server dies: so does this worker
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG = 1
        except (OSError, AttributeError):
            pass
        if os.getppid() != parent:  # it died before prctl took effect
            os._exit(1)
    try:
        pidfd: int | None = os.pidfd_open(client_pid)
    except ProcessLookupError:  # the client is already gone
        os._exit(1)
    except (AttributeError, OSError):  # no pidfd on this platform or kernel
        pidfd = None

    def wait_for_client() -> None:
        if pidfd is not None:
            import select

            select.select([pidfd], [], [])  # readable once the client has exited
            os._exit(1)
        while True:
            time.sleep(PARENT_POLL_S)
            try:
                os.kill(client_pid, 0)
            except ProcessLookupError:
                os._exit(1)
            except PermissionError:  # the pid was reused by another user's process
                os._exit(1)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=wait_for_client, name="ftc-watch-client", daemon=True).start()


#: What the process pool's fork server imports once for all its workers: the client's main
#: module (which each worker would otherwise run again, as ``multiprocessing`` does for
#: ``spawn``), the engine's modules and :mod:`ftc.campaign.warm` (the compiled engine
#: loaded), so a worker forked from the server starts ready.
FORKSERVER_PRELOAD = [
    "__main__", "ftc.campaign.executors", "ftc.suite.batch", "ftc.sim.engine", "ftc.campaign.warm"
]


class ProcessExecutor(Executor):
    """Batches on a pool of worker processes (forkserver), ``window`` in flight."""

    def __init__(self, workers: int, window: int | None = None) -> None:
        self.slots = workers
        self.window = window or 2 * workers
        self._pool: ProcessPoolExecutor | None = None
        self._starting: threading.Thread | None = None  # start() in the background
        self._live: Any = None  # the current pool's shared array, a slot per batch in flight
        self.restarts = 0

    def _new_pool(self) -> ProcessPoolExecutor:
        for k, v in SINGLE_THREAD_ENV.items():  # inherited by the forkserver and workers
            os.environ.setdefault(k, v)
        method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
        ctx = mp.get_context(method)
        if method == "forkserver":  # imported once by the server, inherited by each worker
            ctx.set_forkserver_preload(FORKSERVER_PRELOAD)
        # a new array with each pool: no worker of a broken pool can write into this one
        self._live = ctx.Array("d", self.window, lock=False)  # one writer per slot
        return ProcessPoolExecutor(
            self.slots,
            mp_context=ctx,
            initializer=_worker_init,
            initargs=(os.getpid(), self._live),
        )

    def start(self) -> None:
        """Start the pool's processes now, in a background thread (starting the fork
        server and the workers takes a second or two, which the client spends designing
        the gains): a first submission starts all of them. :meth:`run`, :meth:`close`
        and :meth:`abort` wait for it."""
        if self._pool is not None or self._starting is not None:
            return

        def start() -> None:
            pool = self._new_pool()
            self._pool = pool
            try:
                pool.submit(_started)
            except BrokenProcessPool:  # run() rebuilds the pool and reports what it must
                pass

        self._starting = threading.Thread(target=start, name="ftc-pool-start", daemon=True)
        self._starting.start()

    def _started_pool(self) -> None:
        """Wait for :meth:`start`'s thread, if any."""
        if self._starting is not None:
            self._starting.join()
            self._starting = None

    def run(
        self, tasks: Iterable[BatchTask], progress: RunProgress | None = None
    ) -> Iterator[BatchResult]:
        pending = iter(tasks)
        inflight: dict[Future, BatchTask] = {}
        slot_of: dict[Future, int] = {}  # the shared-array slot of each batch in flight
        attempts: dict[int, int] = {}
        retry: list[BatchTask] = []
        self._started_pool()
        self._pool = self._pool or self._new_pool()
        timeout = None if progress is None else LIVE_POLL_S

        def partial() -> float:
            """Simulated seconds of the batches in flight, as their workers last wrote."""
            return float(sum(self._live[i] for i in slot_of.values()))

        def fill() -> bool:
            """Submit up to the window; False when the pool turned out to be broken."""
            while len(inflight) < self.window:
                t = retry.pop() if retry else next(pending, None)
                if t is None:
                    return True
                attempts[t.batch] = attempts.get(t.batch, 0) + 1
                if attempts[t.batch] > MAX_ATTEMPTS:  # the environment killed it: exit 4
                    raise OutputError(
                        f"batch {t.batch}: its worker process died {MAX_ATTEMPTS} times (killed, "
                        "out of memory, or failed to start); the finished batches are kept "
                        "(--resume continues)"
                    )
                if self._pool is None:
                    raise RuntimeError("ProcessExecutor.run after close() or abort()")
                try:
                    if progress is None:
                        fut = self._pool.submit(run_task, t)
                    else:
                        free = sorted(set(range(self.window)) - set(slot_of.values()))
                        self._live[free[0]] = 0.0  # no batch of it in flight: no writer
                        fut = self._pool.submit(run_in_slot, t, free[0])
                        slot_of[fut] = free[0]
                    inflight[fut] = t
                except BrokenProcessPool:  # a worker died before this submission
                    retry.append(t)
                    return False
            return True

        ok = fill()
        while inflight or not ok:
            broken = not ok
            if inflight:
                done, _ = wait(list(inflight), timeout=timeout, return_when=FIRST_COMPLETED)
                for fut in done:
                    t = inflight.pop(fut)
                    slot_of.pop(fut, None)
                    try:
                        res = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        retry.append(t)
                        continue
                    if progress is not None:  # the caller's count replaces its partial
                        progress.set_partial(partial(), show=False)
                    yield res
            if broken:  # a worker died: every batch still in flight is lost with the pool
                retry.extend(inflight.values())
                inflight.clear()
                slot_of.clear()
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = self._new_pool()
                self.restarts += 1
            ok = fill()
            if progress is not None:
                progress.set_partial(partial())

    def close(self) -> None:
        self._started_pool()
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def abort(self) -> None:
        self._started_pool()
        pool, self._pool = self._pool, None
        if pool is None:
            return
        procs = list(getattr(pool, "_processes", {}).values())  # no public handle on them
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:  # our own worker processes, by handle
            if proc.is_alive():
                proc.terminate()
        for proc in procs:
            proc.join(timeout=5)

    def describe(self) -> str:
        return f"{self.slots} worker processes"


class DaskExecutor(Executor):
    """Batches as tasks on a Dask distributed cluster (``distributed.Client(address)``)."""

    def __init__(
        self, address: str, window: int | None = None, timeout: float = CONNECT_TIMEOUT
    ) -> None:
        try:
            from distributed import Client
        except ImportError:
            raise OutputError("--scheduler needs the 'distributed' package") from None
        # syntax, a probe of the peer's Dask handshake, then the client: one deadline
        self.client: Client | None = connect_scheduler(address, timeout)
        self.address = address
        info = self.client.scheduler_info()
        threads = sum(w.get("nthreads", 1) for w in info.get("workers", {}).values())
        self.slots = max(1, threads)
        self._window = window
        self.resubmitted = 0
        self.prefix = "ftc-campaign"

    def run(
        self, tasks: Iterable[BatchTask], progress: RunProgress | None = None
    ) -> Iterator[BatchResult]:
        """As :meth:`Executor.run`, but a batch's simulated seconds are shown only when its
        results arrive (``progress`` is not used: nothing reports from inside Dask tasks)."""
        from distributed import as_completed

        pending = iter(tasks)
        attempts: dict[int, int] = {}
        by_key: dict[str, BatchTask] = {}
        window = self._window or max(4, 2 * self.slots)
        client = self.client
        if client is None:
            raise RuntimeError("DaskExecutor.run after close()")
        ac = as_completed()

        def submit(t: BatchTask) -> None:
            attempts[t.batch] = attempts.get(t.batch, 0) + 1
            if attempts[t.batch] > MAX_ATTEMPTS:
                raise OutputError(
                    f"batch {t.batch} failed on the Dask cluster {MAX_ATTEMPTS} times; the "
                    "finished batches are kept (--resume continues)"
                )
            key = f"{self.prefix}-b{t.batch}-a{attempts[t.batch]}"
            fut = client.submit(run_task, t, key=key, pure=False)
            by_key[key] = t
            ac.add(fut)

        def fill() -> None:
            while len(by_key) < window:
                t = next(pending, None)
                if t is None:
                    return
                submit(t)

        fill()
        for fut in ac:
            t = by_key.pop(fut.key)
            try:
                res = fut.result()
            except Exception as exc:  # KilledWorker, lost data, ...: resubmit
                if isinstance(exc, FTCError | InternalError | KeyboardInterrupt):
                    raise
                self.resubmitted += 1
                fut.release()
                submit(t)
                continue
            fut.release()
            yield res
            fill()

    def close(self) -> None:
        client = getattr(self, "client", None)
        if client is not None:
            client.close()
            self.client = None

    def describe(self) -> str:
        return f"Dask scheduler {self.address} ({self.slots} worker threads)"


def make_executor(
    workers: int | None, scheduler: str | None, timeout: float = CONNECT_TIMEOUT
) -> Executor:
    """The executor for ``--workers`` / ``--scheduler`` (``timeout``: seconds to connect to
    the scheduler, :func:`ftc.campaign.scheduler.connect`)."""
    if scheduler:
        return DaskExecutor(scheduler, timeout=timeout)
    n = workers if workers is not None else (os.cpu_count() or 1)
    if n < 1:
        raise FTCError(f"--workers={n} must be >= 1")
    return SerialExecutor() if n == 1 else ProcessExecutor(n)


ProgressFn = Callable[[BatchResult], None]
