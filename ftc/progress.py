"""Progress of long work on the user's stderr: a live bar on a terminal, plain lines in a log.

:class:`RunProgress` counts runs and simulated seconds for ``ftc validate`` and ``ftc
campaign``. On a terminal it draws a tqdm bar over the simulated seconds (runs done / total
in its description, tqdm's elapsed time and ETA); elsewhere (a CI log, a file) it writes a
plain line at most every ``every`` seconds (the first after one interval, so work shorter
than that prints none), never a carriage return.
Everything goes to the stream :func:`ftc.console.user_stderr` gives, the user's stderr
even while the command captures file descriptor 2 for the libraries; never to stdout.

Accounting is per run, although the engine steps a batch of runs together: the engine
calls a batch's :class:`BatchTracker` every window of steps with the step reached and the
runs still in flight (:func:`ftc.sim.engine.run_batch`, ``progress``), and the tracker adds
``dt x steps x runs in flight`` simulated seconds; a run that diverges ends early and is
counted done then (its unsimulated rest leaves the total); :meth:`BatchTracker.end` counts
the runs that completed.

A campaign's batches run elsewhere (a worker process, or this process through an executor):
there the runs are counted as each batch's results arrive (:meth:`RunProgress.add`), and in
between the batches in flight report their simulated seconds so far, shown but not counted
(:meth:`RunProgress.set_partial`, fed by a :class:`LiveSeconds` in each batch): the shown
seconds advance every engine window, and a batch's exact seconds replace its partial ones
when its results arrive. The partial seconds are a lower bound (a window counts only the runs
still in flight at its end), so the shown value never overtakes what the runs really did;
it is also held, never shown going backwards (a batch whose worker died runs again).
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from typing import IO, Any

import numpy as np

from ftc.console import user_stderr

__all__ = [
    "PLAIN_EVERY",
    "BatchTracker",
    "LiveSeconds",
    "RunProgress",
    "add_progress_arguments",
    "check_progress_arguments",
    "progress_from_args",
]

#: Seconds between two plain progress lines (not on a terminal), by default.
PLAIN_EVERY = 5.0


class RunProgress:
    """Runs done out of ``total`` and simulated seconds out of ``sim_total``.

    Parameters
    ----------
    label
        What is running, the start of every line (``"ftc validate"``).
    total, sim_total
        Runs to do and their simulated seconds (each run's duration, summed).
    stream
        Where to write (default: the user's stderr, :func:`ftc.console.user_stderr`).
    tty
        Draw a live bar (default: whether ``stream`` is a terminal).
    every
        Seconds between two plain lines when not on a terminal.
    enabled
        False: count, but show nothing (``--quiet``).
    """

    def __init__(
        self,
        label: str,
        total: int,
        sim_total: float,
        *,
        stream: IO[str] | None = None,
        tty: bool | None = None,
        every: float = PLAIN_EVERY,
        enabled: bool = True,
    ) -> None:
        self.label, self.total, self.sim_total = label, total, float(sim_total)
        self.done, self.sim = 0, 0.0
        #: Simulated seconds of the work in flight, shown but not yet counted in ``sim``.
        self.partial = 0.0
        self._held = 0.0  # the largest simulated seconds shown so far
        self.stream = stream if stream is not None else user_stderr()
        if tty is None:
            tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.tty, self.every, self.enabled = tty, float(every), enabled
        self._t0 = time.perf_counter()
        self._last = self._t0  # the first plain line after one interval: none for short work
        self._written: tuple[int, float] | None = None  # the counts of the last plain line
        self._fmt = ".0f" if self.sim_total >= 100 else ".1f"
        self._bar: Any = None
        if enabled and tty:
            from tqdm import tqdm

            sized = _columns(self.stream) > 0  # a terminal that says its width
            counts = f"{{n:{self._fmt}}}/{{total:{self._fmt}}} sim s"
            self._bar = tqdm(
                total=max(self.sim_total, 1e-9),
                file=self.stream,
                desc=self._runs(),
                bar_format="{desc} |{bar}| " + counts + " [{elapsed}<{remaining}]",
                dynamic_ncols=sized,
                ncols=None if sized else 100,
                leave=True,
            )

    def _runs(self) -> str:
        return f"{self.label}: {self.done}/{self.total} runs"

    def batch(self, runs: int, dt: float, steps: int) -> BatchTracker:
        """The tracker of one batch of ``runs`` runs of ``steps`` steps of ``dt`` seconds."""
        return BatchTracker(self, runs, dt, steps)

    def add(self, runs: int = 0, sim: float = 0.0, skipped: float = 0.0) -> None:
        """Count ``runs`` more runs done and ``sim`` more simulated seconds; ``skipped``
        simulated seconds leave the total (runs that ended early); then show if due."""
        self.done += runs
        self.sim += sim
        self.sim_total -= skipped
        self.show()

    def set_partial(self, sim: float, show: bool = True) -> None:
        """The work in flight has simulated ``sim`` seconds so far (not yet counted by
        :meth:`add`); then show if due (``show``). Whoever hands over finished work sets
        the partial seconds without it first (``show=False``), then adds its exact count,
        so nothing is counted twice."""
        self.partial = float(sim)
        if show:
            self.show()

    def shown_sim(self) -> float:
        """The simulated seconds to show: counted plus in flight, never less than shown
        before, never more than the total (which the counted seconds reach at the end)."""
        self._held = min(max(self._held, self.sim + self.partial), self.sim_total)
        return self._held

    def show(self) -> None:
        """Redraw the bar, or write a plain line when one is due."""
        if not self.enabled:
            return
        try:
            if self._bar is not None:
                self._bar.total = max(self.sim_total, 1e-9)
                self._bar.set_description_str(self._runs(), refresh=False)
                self._bar.update(self.shown_sim() - self._bar.n)
                return
            now = time.perf_counter()
            if now - self._last < self.every:
                return
            self._last = now
            self._write_line(now)
        except (BrokenPipeError, OSError, ValueError):
            self.enabled = False  # the user's stderr is gone: the work goes on

    def _write_line(self, now: float) -> None:
        self.stream.write(self.line(now - self._t0) + "\n")
        self.stream.flush()
        self._written = (self.done, self._held)

    def line(self, elapsed: float) -> str:
        """The plain progress line after ``elapsed`` wall seconds."""
        from tqdm import tqdm

        sim = self.shown_sim()
        rate = sim / elapsed if elapsed > 0 else 0.0
        left = max(self.sim_total - sim, 0.0)
        eta = tqdm.format_interval(left / rate) if rate > 0 else "?"
        pct = 100.0 * sim / self.sim_total if self.sim_total > 0 else 100.0
        return (
            f"{self._runs()} done, {sim:{self._fmt}}/{self.sim_total:{self._fmt}} sim s "
            f"({pct:.0f} %), "
            f"elapsed {tqdm.format_interval(elapsed)}, ETA {eta}"
        )

    def close(self) -> None:
        """End the display (the bar stays on the terminal, finished). A log that got plain
        lines gets a last one with the final counts when they moved since (work faster
        than the interval would otherwise end on a stale line)."""
        if self._bar is None and self.enabled and self._written is not None:
            try:
                if self._written != (self.done, self.shown_sim()):
                    self._write_line(time.perf_counter())
            except (BrokenPipeError, OSError, ValueError):
                self.enabled = False
        if self._bar is not None:
            try:
                self.show()
                self._bar.close()
            except (BrokenPipeError, OSError, ValueError):
                pass
            self._bar = None

    def __enter__(self) -> RunProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _columns(stream: IO[str]) -> int:
    """The width of the terminal behind ``stream`` (0 when it does not say)."""
    import os

    try:
        return os.get_terminal_size(stream.fileno()).columns
    except (AttributeError, OSError, ValueError):
        return 0


class BatchTracker:
    """The engine's progress callback for one batch (see the module docstring)."""

    def __init__(self, progress: RunProgress, runs: int, dt: float, steps: int) -> None:
        self.progress, self.runs, self.dt, self.steps = progress, runs, dt, steps
        self._k, self._alive = 0, runs
        self._sim = self._skipped = 0.0  # what this batch added to the counts so far

    def __call__(self, k: int, alive: int) -> None:
        """Step ``k`` reached with ``alive`` runs in flight."""
        ended = self._alive - alive  # stopped (diverged) since the last call
        sim = self.dt * (k - self._k) * self._alive
        skipped = ended * self.dt * (self.steps - k)
        self._k, self._alive = k, alive
        self._sim += sim
        self._skipped += skipped
        self.progress.add(ended, sim, skipped)

    def end(self, diverged_at: np.ndarray) -> None:
        """The batch has returned: the runs still in flight are done, and its simulated
        seconds are settled to what its runs really simulated (their duration, or up to
        the time they diverged)."""
        full = self.dt * self.steps
        d = np.asarray(diverged_at, dtype=float)
        exact = float(np.where(np.isnan(d), full, np.minimum(d, full)).sum())
        share = self.runs * full - self._skipped  # this batch's part of the total so far
        runs, self._alive = self._alive, 0
        self.progress.add(runs, exact - self._sim, share - exact)
        self._sim, self._skipped, self._k = exact, self.runs * full - exact, self.steps


class LiveSeconds:
    """The engine's progress callback of a batch that runs elsewhere: ``report(sim)`` with
    the simulated seconds the batch has done so far, at every engine window.

    A window counts ``dt x steps`` for each run still in flight at its end (a run that
    stopped within it counts nothing for it): a lower bound of what the runs simulated,
    which the batch's exact count (its results) then replaces (:meth:`RunProgress.set_partial`).
    """

    def __init__(self, dt: float, report: Callable[[float], None]) -> None:
        self.dt, self.report = dt, report
        self.sim, self._k = 0.0, 0

    def __call__(self, k: int, alive: int) -> None:
        """Step ``k`` reached with ``alive`` runs in flight."""
        self.sim += self.dt * (k - self._k) * alive
        self._k = k
        self.report(self.sim)


def add_progress_arguments(parser: argparse.ArgumentParser) -> None:
    """The command-line options of the progress display: ``--quiet`` and
    ``--progress-every S`` (``ftc validate``, ``ftc campaign``)."""
    parser.add_argument("--quiet", action="store_true", help="no progress display on stderr")
    parser.add_argument(
        "--progress-every", type=float, default=PLAIN_EVERY, metavar="S",
        help="seconds between two progress lines when stderr is not a terminal "
        f"(default {PLAIN_EVERY:g})",
    )  # fmt: skip


def check_progress_arguments(args: argparse.Namespace) -> None:
    """``--progress-every`` must be a positive, finite number of seconds."""
    from ftc import FTCError

    if not 0 < args.progress_every < math.inf:
        raise FTCError(f"--progress-every {args.progress_every!r} must be a positive number")


def progress_from_args(
    args: argparse.Namespace, label: str, total: int, sim_total: float
) -> RunProgress:
    """The progress display the options ask for (:func:`add_progress_arguments`)."""
    return RunProgress(label, total, sim_total, every=args.progress_every, enabled=not args.quiet)
