"""How large a run is before it starts: steps, memory and time estimates, and the limits.

``ftc validate`` keeps every scenario's trajectory (``B x T / record_every`` rows of
:data:`ftc.sim.trajectory.COLUMNS`, float64) until its tables, recordings and figures are
written; a campaign steps batches of ``batch_size`` runs on the workers without keeping
trajectories (its signals come in windows of :data:`ftc.sim.engine.CHUNK` steps) and re-runs
a few recorded cases at the end. :func:`estimate_suite` and :func:`estimate_campaign` turn
that into an estimate of peak memory and wall time, from the per-row and per-step costs
below (measured on the shipped scenarios; ``docs/scenarios.md`` says where); they are
estimates, good to a factor of about two.

The time of a batch is that of the loop that runs it (:func:`ftc.sim.engine.engine_path`):
the compiled kernel (:mod:`ftc.sim.kernel`) for the batches it supports, whose controller
costs once per control period, else the numpy loop (:func:`ftc.sim.engine.run_numpy`:
sensor faults, triggered faults, detection, the ``exact`` discretisation). The kernel's
constants were measured on 2026-12-17 by timing :func:`ftc.sim.engine.run_batch` on the
default suite shortened to 5 s (``bench/bench_runsize.py``; 2-core AMD EPYC VM shared with
other work, numba 0.68, best of 5, CPU time equal to wall time): per physics step 24.4 us
for one run and 59.9 us for its five (the controller at every step), 24.3 us and 56.8 us
with a control period of 10 steps; that is 15.5 us + B x (8.1 us + 0.8 us / N) for B runs
whose controller runs every N steps. The constants below are those figures times about
1.25, rounded up. The numpy loop's are from before the kernel (the controller at every
step).

Refused before any work (one-line :class:`ftc.FTCError`, the estimate in the message):

* a run of more than :data:`MAX_STEPS` steps, or whose ``duration / dt`` is not finite;
* a campaign of more than :data:`MAX_RUNS` runs;
* an estimated peak memory above :data:`MEMORY_FRACTION` of the machine's memory (the
  physical memory, or the cgroup limit when lower).

A legal run estimated above :data:`NOTE_BYTES` or :data:`NOTE_SECONDS` is announced by a
one-line note on stderr (:func:`notify`), as are the warnings found while checking input.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from ftc import FTCError
from ftc.control.timing import Timing

#: Most engine steps of one run (days of wall time; its estimate is in ``docs/scenarios.md``).
MAX_STEPS = 10**9
#: Most runs of one campaign (every sample is drawn once while the file is checked).
MAX_RUNS = 1_000_000
#: Share of the machine's memory a run may be estimated to use.
MEMORY_FRACTION = 0.5
#: A run estimated above either is announced by a note.
NOTE_BYTES = 2**30
NOTE_SECONDS = 60.0

#: Memory of a process that has loaded ftc, numpy, MuJoCo, cvxpy and rerun.
BASE_BYTES = 256 * 2**20
#: Per recorded row kept until the outputs are written: the trajectory (23 float64
#: columns) and the model-mismatch series.
HELD_BYTES_PER_ROW = 832
#: Per row of the run whose table (Parquet) and recording (Rerun) are being written.
WRITE_BYTES_PER_ROW = 1024
#: Per run in a batch, without trajectory: signal windows, MuJoCo data, engine state.
BATCH_BYTES_PER_RUN = 256 * 2**10
#: A campaign worker process at rest, and the client's columns per run of the summary.
WORKER_BYTES = 96 * 2**20
SUMMARY_BYTES_PER_RUN = 512
#: Wall time of one physics step of a batch of B runs on the compiled kernel, the
#: controller every N steps: STEP_SECONDS + B * (STEP_SECONDS_PER_RUN +
#: CONTROL_SECONDS_PER_RUN / N) (measured: 15.5 us + B x (8.1 us + 0.8 us / N)).
STEP_SECONDS = 2e-5
STEP_SECONDS_PER_RUN = 1e-5
CONTROL_SECONDS_PER_RUN = 1e-6
#: The same on the numpy loop (batches the kernel does not run): NUMPY_STEP_SECONDS +
#: B * NUMPY_STEP_SECONDS_PER_RUN, measured with the controller at every step.
NUMPY_STEP_SECONDS = 1.3e-4
NUMPY_STEP_SECONDS_PER_RUN = 8e-6
#: Per recorded row: model-mismatch statistics, the table and the recording.
ROW_SECONDS = 2e-5
#: Campaigns re-run their recorded cases this many at a time (ftc.campaign.summary).
RECORD_GROUP = 8


@dataclass(frozen=True)
class Estimate:
    """Estimated peak memory [bytes] and wall time [s] of some runs."""

    runs: int
    steps: int
    memory: float
    seconds: float

    def describe(self) -> str:
        """``"2 runs of 3600000 steps: about 310 MiB of memory and 9 min"``."""
        runs = f"{self.runs} run{'s' if self.runs != 1 else ''}"
        return (
            f"{runs} of up to {self.steps} steps: about {fmt_bytes(self.memory)} of memory "
            f"and {fmt_seconds(self.seconds)}"
        )


def fmt_bytes(n: float) -> str:
    """``1.5 GiB``, ``171 GiB``, ``335 TiB``."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"):
        if n < 1024 or unit == "EiB":
            return f"{n:.3g} {unit}"
        n /= 1024
    raise AssertionError("unreachable")


def fmt_seconds(s: float) -> str:
    """``40 s``, ``9 min``, ``3.2 h``, ``12 days``, ``3e+04 years``."""
    for unit, size in (("years", 365.25 * 86400), ("days", 86400), ("h", 3600), ("min", 60)):
        if s >= 2 * size:
            return f"{s / size:.3g} {unit}"
    return f"{s:.2g} s"


def memory_limit() -> float:
    """:data:`MEMORY_FRACTION` of the physical memory (or of the cgroup limit, if lower)."""
    return MEMORY_FRACTION * machine_memory()


def machine_memory() -> float:
    """Physical memory [bytes], or the cgroup v2 limit when lower (8 GiB if unknown)."""
    try:
        total = float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        total = 8.0 * 2**30
    try:
        with open("/sys/fs/cgroup/memory.max") as fh:
            raw = fh.read().strip()
        if raw.isdigit():
            total = min(total, float(raw))
    except OSError:
        pass
    return total


def run_time(steps: int, batch: int, timing: Timing | None = None, sensing: bool = False) -> float:
    """Wall time [s] of ``steps`` physics steps of a batch of ``batch`` runs at ``timing``
    (default: the controller at every step) with the engine's sensing hooks or not: on
    the compiled kernel when it runs such a batch (:func:`ftc.sim.kernel.supports`), else
    on the numpy loop."""
    from ftc.sim.kernel import supports

    timing = timing or Timing()
    if supports(sensing, timing.discretisation):
        return steps * (NUMPY_STEP_SECONDS + batch * NUMPY_STEP_SECONDS_PER_RUN)
    per_run = STEP_SECONDS_PER_RUN + CONTROL_SECONDS_PER_RUN / timing.period_steps
    return steps * (STEP_SECONDS + batch * per_run)


def recorded_rows(steps: int, record_every: int) -> int:
    """Rows a recorded run keeps: every ``record_every``-th of ``steps``."""
    return -(-steps // max(1, record_every))


def steps_of(duration: float, dt: float, record_every: int = 1) -> int:
    """The number of steps of a run, refused when not finite or above :data:`MAX_STEPS`
    (the message gives the estimate of the run, recorded, as ``ftc validate`` runs it)."""
    n = duration / dt
    if not math.isfinite(n) or n >= 2**62:
        raise FTCError(f"duration={duration!r} / dt={dt!r} is not a usable number of steps")
    steps = max(1, int(round(n)))
    if steps > MAX_STEPS:
        rows = recorded_rows(steps, record_every)
        seconds = suite_time([(steps, 1, None, False)], [rows])
        est = Estimate(1, steps, suite_memory([rows], 1), seconds)
        raise FTCError(
            f"duration={duration!r} / dt={dt!r} gives {steps:.3g} steps, more than the "
            f"{MAX_STEPS:.0e} a run may have ({est.describe()})"
        )
    return steps


def suite_memory(rows: list[int], batch: int) -> float:
    if not rows:
        return float(BASE_BYTES)
    return float(
        BASE_BYTES
        + sum(rows) * HELD_BYTES_PER_ROW
        + max(rows) * WRITE_BYTES_PER_ROW
        + batch * BATCH_BYTES_PER_RUN
    )


def suite_time(groups: Sequence[tuple[int, int, Timing | None, bool]], rows: list[int]) -> float:
    """Wall time [s] of batches ``(steps, runs, timing, sensing)`` (:func:`run_time`) and
    of ``rows`` recorded rows."""
    return sum(run_time(*g) for g in groups) + sum(rows) * ROW_SECONDS


def check(est: Estimate, what: str) -> str | None:
    """Refuse ``est`` above the memory limit; a note (or None) for a large legal run."""
    limit = memory_limit()
    if est.memory > limit:
        raise FTCError(
            f"{what}: {est.describe()} (estimated), more than the limit of "
            f"{fmt_bytes(limit)} ({MEMORY_FRACTION:.0%} of this machine's "
            f"{fmt_bytes(machine_memory())}); shorten the runs, raise dt or record_every, "
            "or run fewer at once"
        )
    if est.memory > NOTE_BYTES or est.seconds > NOTE_SECONDS:
        return f"note: {what}: {est.describe()} (estimated)"
    return None


def notify(lines: Iterable[str | None]) -> None:
    """Print notes and warnings (``"note: ..."``, ``"warning: ..."``), one line each, on the
    user's stderr (:func:`ftc.console.say`): ``ftc: note: ...``."""
    from ftc.console import say

    for line in lines:
        if line:
            say(f"ftc: {' '.join(line.split())}")
