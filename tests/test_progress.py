"""Progress on stderr: plain lines in a log, a live bar on a terminal, stdout untouched.

The counts are checked against what the runs are by construction: a run of T s at dt
contributes T s of simulated time, counted window by window (the engine's windows of
``CHUNK`` steps) times the runs in flight, and a run that diverges is done when it stops
(its divergence time taken from the engine's own report of it).
"""

from __future__ import annotations

import io
import os
import re
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest
from test_ci_summary import SCENARIO as ONE_CRITERION

from ftc.config.scenario import parse_scenario
from ftc.progress import RunProgress
from ftc.sim.engine import CHUNK
from ftc.suite.batch import run_scenarios
from ftc.suite.gains import resolve_gains

FTC = Path(sys.executable).with_name("ftc")
#: Library output captured, as by default (stderr then holds ftc's own lines only).
ENV = {k: v for k, v in os.environ.items() if k != "FTC_LIBRARY_LOG"}

#: The CI summary's scenario (a criterion always met), of a given duration, plus ``extra``.
SCENARIO = (
    ONE_CRITERION.replace("duration = 1.0", "duration = {duration}").replace("{limit}", "1.0")
    + "{extra}\n"
)
HUGE_FAULT = '[[fault]]\ntype = "step"\nvalue = 1e9\nstart = 0.5\n'
LINE = re.compile(
    r"^(?P<label>.+): (?P<done>\d+)/(?P<total>\d+) runs done, (?P<sim>[\d.]+)/(?P<sim_total>"
    r"[\d.]+) sim s \((?P<pct>\d+) %\), elapsed [\d:]+, ETA (?:[\d:]+|\?)$"
)


def write(tmp_path: Path, name: str, duration: float = 2.0, extra: str = "") -> Path:
    p = tmp_path / f"{name}.toml"
    p.write_text(SCENARIO.format(name=name, duration=duration, extra=extra))
    return p


def parsed(text: str) -> list[dict[str, str]]:
    lines = text.splitlines()
    out = [m.groupdict() for m in map(LINE.match, lines) if m]
    assert len(out) == len(lines), f"stray lines on stderr: {text!r}"
    return out


def counts_of(lines: list[dict[str, str]]) -> list[tuple[int, float, float]]:
    return [(int(r["done"]), float(r["sim"]), float(r["sim_total"])) for r in lines]


def counts(text: str) -> list[tuple[int, float, float]]:
    return counts_of(parsed(text))


def test_counts_per_run_with_a_run_that_diverges(tmp_path: Path) -> None:
    """Two 4 s runs in one batch, one diverging at about 0.5 s: every engine window adds
    1 s per run in flight; the diverged run is done at the first window after it stopped
    and its remaining 3 s leave the total; at the end the totals are exact."""
    a = parse_scenario(tomllib.loads(SCENARIO.format(name="a", duration=4.0, extra="")))
    b = parse_scenario(tomllib.loads(SCENARIO.format(name="b", duration=4.0, extra=HUGE_FAULT)))
    stream = io.StringIO()
    progress = RunProgress("test", 2, 8.0, stream=stream, tty=False, every=0.0)
    (ra, rb) = run_scenarios([a, b], resolve_gains([a, b]), record=False, progress=progress)
    assert CHUNK == 1000  # windows of 1 s at dt = 1 ms
    t_div = rb.diverged_at
    assert 0.5 < t_div < 1.0 and ra.diverged_at != ra.diverged_at  # b diverged, a did not
    got = counts(stream.getvalue())
    # window starts k = 0, 1000, 2000, 3000; then the batch's end
    assert got[:4] == [(0, 0.0, 8.0), (1, 2.0, 5.0), (1, 3.0, 5.0), (1, 4.0, 5.0)]
    # the end, printed to 0.1 s: 4 s of a plus b's t_div, out of the same
    exact = f"{4.0 + t_div:.1f}"
    assert got[4:] == [(2, float(exact), float(exact))]
    assert progress.sim == pytest.approx(4.0 + t_div) and progress.sim_total == progress.sim


@pytest.fixture(scope="module")
def suite(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[str], str]:
    """Two 2 s scenarios, the ``ftc validate`` command line for them, and its stdout with
    ``--quiet`` (no progress at all)."""
    d = tmp_path_factory.mktemp("suite")
    paths = [str(write(d, n)) for n in ("a", "b")]
    common = [str(FTC), "validate", *paths, "--out", str(d / "o"), "--no-figures",
              "--no-recordings", "--overwrite"]  # fmt: skip
    quiet = subprocess.run([*common, "--quiet"], capture_output=True, text=True, timeout=300,
                           env=ENV)  # fmt: skip
    assert quiet.returncode == 0 and quiet.stderr == ""
    return common, quiet.stdout


def test_plain_lines_in_a_log_at_most_one_per_interval(suite: tuple[list[str], str]) -> None:
    """``ftc validate`` with stderr a pipe: plain lines (no carriage return) with correct
    counts, never two within the interval, and stdout the same as with ``--quiet``."""
    common, quiet_stdout = suite
    t0 = time.perf_counter()
    loud = subprocess.run([*common, "--progress-every", "0.2"], capture_output=True, text=True,
                          timeout=300, env=ENV)  # fmt: skip
    wall = time.perf_counter() - t0
    assert loud.returncode == 0, loud.stderr
    assert "\r" not in loud.stderr and "\x1b" not in loud.stderr
    lines = parsed(loud.stderr)
    assert 2 <= len(lines) <= wall / 0.2  # the first after one interval
    assert all(r["label"] == "ftc validate" and r["total"] == "2" for r in lines)
    sims = [float(r["sim"]) for r in lines]
    assert sims == sorted(sims) and all(s % 2 == 0 for s in sims)  # 1 s windows x 2 runs
    assert (lines[-1]["done"], lines[-1]["sim"], lines[-1]["sim_total"]) == ("2", "4.0", "4.0")
    assert loud.stdout == quiet_stdout


def run_on_a_pty(argv: list[str]) -> tuple[int, str, str]:
    """Run with stderr on a pseudo-terminal (120 x 24) and stdout on a pipe."""
    import fcntl
    import pty
    import struct
    import termios

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=slave, stdin=subprocess.DEVNULL,
                            env=ENV)  # fmt: skip
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 65536)
        except OSError:  # EIO: the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    out = proc.stdout.read() if proc.stdout else b""
    return proc.wait(timeout=60), out.decode(), b"".join(chunks).decode("utf-8", "replace")


def test_live_bar_on_a_terminal_and_stdout_unchanged(suite: tuple[list[str], str]) -> None:
    """On a pseudo-terminal: a tqdm bar redrawn in place (carriage returns) that ends at
    2/2 runs and 4.0/4.0 simulated seconds; stdout is what a ``--quiet`` run prints."""
    common, quiet_stdout = suite
    code, out, term = run_on_a_pty(common)
    assert code == 0, term
    frames = [f for f in re.split(r"[\r\n]+", term) if f.strip()]
    assert len(frames) >= 3 and "\r" in term
    assert frames[0].startswith("ftc validate: 0/2 runs |")  # drawn at once
    last = r"ftc validate: 2/2 runs \|█+\| 4\.0/4\.0 sim s \[[\d:]+<[\d:]+\]"
    assert re.fullmatch(last, frames[-1])
    assert any(re.search(r"0/2 runs \|█+ *\| 2\.0/4\.0 sim s", f) for f in frames)  # halfway
    assert out == quiet_stdout


def test_campaign_progress_counts_each_batchs_runs(tmp_path: Path) -> None:
    """A tiny campaign (6 samples x 2 gains sets, batches of 2, 1 s runs): per batch, a
    line at its start and one when it is stored, 2 runs and 2 simulated seconds more each
    time; then the recorded worst cases with their own display."""
    from test_campaign import tiny_campaign

    from ftc.campaign.run import run_campaign
    from ftc.config.campaign import load_campaign

    camp = load_campaign(tiny_campaign(tmp_path))
    stream = io.StringIO()

    def make(what: str, runs: int, sim: float) -> RunProgress:
        label = f"campaign tiny {what}".strip()
        return RunProgress(label, runs, sim, stream=stream, tty=False, every=0.0)

    run_campaign(camp, tmp_path / "out", workers=1, recordings=True, plots=False,
                 stream=io.StringIO(), progress=make)  # fmt: skip
    lines = parsed(stream.getvalue())
    batches = [r for r in lines if r["label"] == "campaign tiny"]
    # in this process, each batch shows the engine's window at step 0 (nothing simulated
    # yet), then its 2 runs and 2 s counted when its rows are stored
    assert counts_of(batches) == [
        c for i in range(6) for c in ((2 * i, 2.0 * i, 12.0), (2 * i + 2, 2.0 * i + 2, 12.0))
    ]
    # then the worst case of each gains set re-run with a recording (record.worst = 1),
    # both in one group: the engine's window at step 0, then the group's end
    rec = [r for r in lines if r["label"] == "campaign tiny recording"]
    assert counts_of(rec) == [(0, 0.0, 2.0), (2, 2.0, 2.0)]


def test_bad_interval_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from ftc.cli import main

    assert main(["validate", "--progress-every", "0", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["ftc validate: error: --progress-every 0.0 must be a positive number"]
    assert not (tmp_path / "o").exists()


def test_partial_seconds_are_shown_uncounted_and_never_go_back() -> None:
    """:meth:`RunProgress.set_partial`: in-flight seconds are shown, not counted; a batch's
    exact count replaces them; a drop of the in-flight seconds (work lost with a worker)
    holds the shown value; the end shows the exact total."""
    stream = io.StringIO()
    p = RunProgress("t", 4, 8.0, stream=stream, tty=False, every=0.0)
    p.set_partial(1.0)
    p.set_partial(3.0)  # two batches in flight, 3 s between them
    p.set_partial(1.0, show=False)  # the one with 2 s is handed over ...
    p.add(2, 4.0)  # ... and counted at its exact 4 s: 4 + 1 in flight
    p.set_partial(0.0)  # the other one is lost with its worker: held at 5
    p.set_partial(0.0, show=False)
    p.add(2, 4.0)
    assert counts(stream.getvalue()) == [
        (0, 1.0, 8.0), (0, 3.0, 8.0), (2, 5.0, 8.0), (2, 5.0, 8.0), (4, 8.0, 8.0)
    ]  # fmt: skip
    assert (p.done, p.sim) == (4, 8.0)


@pytest.mark.parametrize("workers", [1, 2])
def test_campaign_shows_simulated_seconds_within_a_batch(tmp_path: Path, workers: int) -> None:
    """``ftc campaign``, 2 batches of 2 runs of 6 s (in this process, or on 2 worker
    processes): before any batch is stored, lines with 0 runs done show the simulated
    seconds rising (engine windows of 1 s x 2 runs in flight: even numbers); the shown
    seconds never fall, never fall below the stored runs' 6 s each, and end at exactly
    4 runs and 24 s."""
    from test_campaign import tiny_campaign

    path = tiny_campaign(tmp_path, samples=2, batch_size=2, duration=6.0)
    run = subprocess.run([str(FTC), "campaign", str(path), "--out", str(tmp_path / "o"),
                          "--workers", str(workers), "--no-recordings", "--no-plots",
                          "--progress-every", "0.01"],
                         capture_output=True, text=True, timeout=300,
                         env={**ENV, "FTC_ENGINE": "numpy"})  # fmt: skip
    # the numpy loop: slow enough for a 6 s batch to be seen in flight (the compiled
    # kernel runs it in about 0.1 s, before the client polls twice)
    assert run.returncode in (0, 1), run.stderr  # 1: a criterion failed, not an error
    got = counts(run.stderr)
    assert got[-1] == (4, 24.0, 24.0)
    sims = [sim for _, sim, _ in got]
    assert sims == sorted(sims) and all(sim % 2 == 0 for sim in sims)
    assert all(done in (0, 2, 4) and 6.0 * done <= sim <= total for done, sim, total in got)
    before = sorted({sim for done, sim, _ in got if done == 0 and sim > 0})
    assert len(before) >= 2, got  # rose at least twice before the first batch was stored


def test_live_progress_survives_a_killed_worker(tmp_path: Path) -> None:
    """A pool worker SIGKILLed mid-campaign while the in-flight seconds are shown: the
    pool is rebuilt, the lost batches run again, the shown seconds never fall and end at
    the exact total; every run is stored once."""
    import signal

    from test_campaign import rows_by_unit, tiny_campaign

    from ftc.campaign.executors import BatchResult, ProcessExecutor
    from ftc.campaign.run import run_campaign
    from ftc.config.campaign import load_campaign

    camp = load_campaign(tiny_campaign(tmp_path, samples=6, batch_size=2, duration=2.0))
    stream, ex, pids = io.StringIO(), ProcessExecutor(2), set()

    def first_result_kills_its_worker(res: BatchResult) -> None:
        # that worker is already on its next batch, whose partial seconds are shown
        if not pids:
            pids.add(res.pid)
            os.kill(res.pid, signal.SIGKILL)

    run_campaign(camp, tmp_path / "out", executor=ex, recordings=False, plots=False,
                 stream=io.StringIO(), on_batch=first_result_kills_its_worker,
                 progress=lambda _w, n, sim: RunProgress("c", n, sim, stream=stream,
                                                         tty=False, every=0.0))  # fmt: skip
    assert pids and ex.restarts >= 1
    got = counts(stream.getvalue())
    sims = [sim for _, sim, _ in got]
    assert sims == sorted(sims) and got[-1] == (12, 24.0, 24.0)
    assert len(rows_by_unit(tmp_path / "out")) == 12
