"""No failure reads as a pass, and a failed write leaves nothing half-written.

Real processes throughout (``python -m ftc.cli``), real MuJoCo, rerun and file systems:

* stdout closed by its reader (``ftc validate | head``): the work goes on, the exit
  status is the verdict's, and a campaign still writes its summary;
* a divergence MuJoCo hides (a 1e9 V step fault: MuJoCo resets the plant every step) is a
  divergence with its time, and MuJoCo writes no ``MUJOCO_LOG.TXT`` into the working
  directory;
* a full disk (a 2 MiB tmpfs the test mounts; root only) is one line on stderr and exit 4,
  without a hang and without a truncated file under a final name;
* Ctrl-C ends a run within seconds with exit 130 and no partial file under a final name.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from ftc.config.scenario import load_scenario
from ftc.io.recording import stale_temporaries
from ftc.io.recording_reader import read_recording
from ftc.model.plant import BatchPlant, fullphysics_from_x, load_model
from ftc.sim.engine import SignalChunk, run_batch
from ftc.suite.batch import prepare, run_scenarios
from ftc.suite.gains import resolve_gains

CLI = [sys.executable, "-m", "ftc.cli"]
EXIT_OS_ERROR = 4


def scenario(tmp_path: Path, name: str, duration: float, limit: float, extra: str = "") -> Path:
    """A short scenario whose criterion track_rms.theta_l <= limit passes or fails."""
    path = tmp_path / f"{name}.toml"
    path.write_text(
        f'name = "{name}"\nduration = {duration}\nseed = 2\n{extra}\n'
        '[controller]\ngains = "paper"\n'
        '[input]\ntype = "sinusoid"\namplitude = 0.1\nfrequency = 1.5\n'
        "[metrics]\nwindow_start = 0.0\n"
        f'[[criteria]]\nmetric = "track_rms.theta_l"\nmax = {limit}\n'
    )
    return path


HUGE_FAULT = '[[fault]]\ntype = "step"\nvalue = 1e9\nstart = 0.5\n'


def default_sigint() -> None:
    """In the child: Ctrl-C raises KeyboardInterrupt even if the test runner ignores it."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def assert_outputs_complete(root: Path) -> list[Path]:
    """Every file under a final name in ``root`` is complete; no temporary is left."""
    locks = (".lock", ".ftc.lock")
    files = sorted(p for p in root.rglob("*") if p.is_file() and p.name not in locks)
    for p in files:
        temporary = p.name.startswith(".") and p.suffix in (".tmp", ".rrd-partial")
        assert not temporary, f"temporary file left behind: {p}"
        if p.suffix == ".json":
            json.loads(p.read_text())
        elif p.suffix == ".jsonl":
            data = p.read_bytes()
            assert data == b"" or data.endswith(b"\n"), f"{p}: torn last line"
            for line in data.splitlines():
                json.loads(line)
        elif p.suffix == ".parquet":
            pq.read_table(p)
        elif p.suffix == ".rrd":
            assert read_recording(p) is not None  # refuses a file without footer
        elif p.suffix == ".png":
            data = p.read_bytes()
            assert data.startswith(b"\x89PNG") and data.endswith(b"IEND\xaeB`\x82"), p
        elif p.suffix == ".xml":
            import xml.etree.ElementTree as ET

            ET.parse(p)
    for d in [root, *(p for p in root.rglob("*") if p.is_dir())]:
        assert stale_temporaries(d) == []
    return files


# --------------------------------------------------------------------------------------
# stdout closed by the reader
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("limit", "code", "read_first"),
    [(0.0, 1, False), (0.0, 1, True), (1.0, 0, False)],
    ids=["failing-closed-at-once", "failing-head-1", "passing-closed-at-once"],
)
def test_broken_pipe_exit_status_is_the_verdict(
    tmp_path: Path, limit: float, code: int, read_first: bool
) -> None:
    scen = scenario(tmp_path, "short", 2.0, limit)
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [*CLI, "validate", str(scen), "--out", str(out), "--no-figures"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert proc.stdout is not None and proc.stderr is not None
    if read_first:
        proc.stdout.readline()  # ftc validate ... | head -1
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=180) == code, err
    assert "Traceback" not in err and "Broken pipe" not in err, err
    report = json.loads((out / "report.json").read_text())
    assert report["passed"] is (code == 0)
    assert (out / "short.rrd").is_file() and (out / "junit.xml").is_file()


def test_campaign_goes_on_and_writes_its_summary_with_stdout_closed(tmp_path: Path) -> None:
    camp = tmp_path / "tiny.toml"
    camp.write_text(
        'name = "tiny"\nsamples = 3\nseed = 1\nbatch_size = 1\ngains = ["paper"]\n'
        "required_pass_rate = 1.0\n"
        "[base]\nduration = 1.0\n[base.metrics]\nwindow_start = 0.2\n"
        '[[parameters]]\nname = "k"\nkind = "uniform"\nlow = 0.9\nhigh = 1.1\n'
        '[[criteria]]\nmetric = "track_rms.theta_l"\nmax = 0.0\n'
    )
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [*CLI, "campaign", str(camp), "--out", str(out), "--workers", "1", "--no-recordings"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.readline()  # the plan line, then the reader goes away
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=180) == 1, err  # the pass rate 0 < 1.0 required: exit 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["passed"] is False
    assert pq.read_table(out / "results.parquet").num_rows == 3
    assert "Traceback" not in err, err


# --------------------------------------------------------------------------------------
# divergences MuJoCo hides
# --------------------------------------------------------------------------------------


def test_huge_step_fault_diverges_with_its_time_and_no_mujoco_log(tmp_path: Path) -> None:
    scen = scenario(tmp_path, "huge", 2.0, 1e9)
    scen.write_text(scen.read_text() + HUGE_FAULT)
    out = tmp_path / "out"
    proc = subprocess.run(
        [*CLI, "validate", str(scen), "--out", str(out), "--no-figures"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=180,
    )
    assert proc.returncode == 1, proc.stderr  # it passed its tracking criterion before
    run = json.loads((out / "report.json").read_text())["runs"][0]
    assert run["diverged"] is True and run["passed"] is False
    assert run["diverged_at"] == pytest.approx(0.5 + 1e-3)  # the fault's first step
    assert "MuJoCo reset the simulation" in run["diverged_cause"]
    assert "QACC" in run["diverged_cause"]
    assert any("run diverged" in e[2] and "MuJoCo" in e[2] for e in run["events"])
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["huge.toml", "out"]
    assert "WARNING" not in proc.stdout and "WARNING" not in proc.stderr
    t_ns, levels = read_recording(out / "huge.rrd").texts[("/events", "TextLog:level")]
    assert levels[-1] == "ERROR" and t_ns[-1] == 501_000_000  # the divergence, recorded


def test_a_diverging_run_leaves_the_others_of_its_batch_untouched(tmp_path: Path) -> None:
    ok = load_scenario(scenario(tmp_path, "ok", 1.0, 1.0))
    bad_path = scenario(tmp_path, "bad", 1.0, 1.0)
    bad_path.write_text(bad_path.read_text() + HUGE_FAULT)
    bad = load_scenario(bad_path)
    alone = run_scenarios([ok], resolve_gains([ok]), record=True)[0]
    r_bad, r_ok = run_scenarios([bad, ok], resolve_gains([bad, ok]), record=True)
    assert r_bad.diverged_at == pytest.approx(0.501) and r_bad.metrics["diverged"] == 1.0
    assert math.isnan(r_ok.diverged_at) and r_ok.diverged_cause == ""
    for k, v in alone.metrics.items():  # bit for bit
        assert v == r_ok.metrics[k] or (math.isnan(v) and math.isnan(r_ok.metrics[k])), k
    for k, v in alone.recorded_trajectory().items():
        np.testing.assert_array_equal(v, r_ok.recorded_trajectory()[k])


def test_the_rollout_fallback_sees_the_reset_in_the_time_stamp(tmp_path: Path) -> None:
    m = load_model()
    plant = BatchPlant([m, m], method="rollout")
    state = fullphysics_from_x(np.zeros((2, 4)), t=0.25)
    new = plant.step(state, np.array([0.1, 1e9]))
    assert plant.reset.tolist() == [False, True]
    assert new[0, 0] == 0.25 + m.opt.timestep and new[1, 0] == m.opt.timestep

    # the whole engine on the rollout fallback (as without mujoco.batch)
    path = scenario(tmp_path, "bad", 1.0, 1.0)
    path.write_text(path.read_text() + HUGE_FAULT)
    scen = [load_scenario(path)]
    inp, _, _ = prepare(scen, resolve_gains(scen))
    inp.plant = BatchPlant(inp.plant.models, method="rollout")
    out = run_batch(inp)
    assert out.diverged_at[0] == pytest.approx(0.501)
    assert "MuJoCo reset the simulation" in out.diverged_cause[0]


def test_a_non_finite_actuator_input_is_a_divergence_at_its_step(tmp_path: Path) -> None:
    scen = [load_scenario(scenario(tmp_path, "nan", 1.0, 1.0))]
    inp, _, _ = prepare(scen, resolve_gains(scen))
    src = inp.source()
    chunk = src.chunk

    def with_nan(k0: int, k1: int) -> SignalChunk:
        ch = chunk(k0, k1)
        if k0 <= 300 < k1:
            ch.actuator.add[:, 300 - k0] = np.nan
        return ch

    src.chunk = with_nan  # type: ignore[method-assign]
    out = run_batch(inp)
    assert out.diverged_at[0] == pytest.approx(0.301)
    assert out.diverged_cause[0]  # MuJoCo's bad-ctrl warning or the finiteness check


# --------------------------------------------------------------------------------------
# a full disk
# --------------------------------------------------------------------------------------


@pytest.fixture
def small_fs(tmp_path: Path) -> Iterator[Path]:
    """A 2 MiB file system mounted for the test (tmpfs, else a loop-mounted ext4)."""
    if os.geteuid() != 0:
        pytest.skip("mounting a size-limited file system needs root")
    mnt = tmp_path / "small"
    mnt.mkdir()
    tried = []
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)],
        capture_output=True,
        text=True,
    )
    if r.returncode != 0:
        tried.append(f"tmpfs: {r.stderr.strip()}")
        img = tmp_path / "small.img"
        with img.open("wb") as fh:
            fh.truncate(4 << 20)
        mk = subprocess.run(["mkfs.ext4", "-q", "-F", str(img)], capture_output=True, text=True)
        r = subprocess.run(
            ["mount", "-o", "loop", str(img), str(mnt)], capture_output=True, text=True
        )
        if mk.returncode != 0 or r.returncode != 0:
            tried.append(f"loop ext4: {(mk.stderr + r.stderr).strip()}")
            pytest.skip("cannot mount a small file system here (" + "; ".join(tried) + ")")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def fill(fs: Path, keep: int) -> None:
    """Leave about ``keep`` bytes free on ``fs``."""
    st = os.statvfs(fs)
    free = st.f_bavail * st.f_frsize
    with (fs / "filler").open("wb") as fh:
        fh.write(b"\0" * max(0, free - keep))


def assert_disk_full_error(proc: subprocess.CompletedProcess[str], command: str) -> None:
    assert proc.returncode == EXIT_OS_ERROR, (proc.returncode, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"ftc {command}: error: No space left on device"), lines[0]


@pytest.mark.parametrize(
    ("duration", "keep", "flags"),
    [(5.0, None, ["--full-rate-recordings"]), (20.0, None, []), (1.0, 40_000, []),
     (1.0, 400_000, [])],
    ids=["recording-fails", "table-fails", "nearly-full", "report-or-recording"],
)  # fmt: skip
def test_validate_on_a_full_disk(
    tmp_path: Path, small_fs: Path, duration: float, keep: int | None, flags: list[str]
) -> None:
    if keep is not None:
        fill(small_fs, keep)
    scen = scenario(tmp_path, "run", duration, 1.0)
    out = small_fs / "out"
    proc = subprocess.run(
        [*CLI, "validate", str(scen), "--out", str(out), "--no-figures", "--quiet", *flags],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert_disk_full_error(proc, "validate")  # --quiet: no progress line beside the error
    files = assert_outputs_complete(out)
    assert "report.json" not in [p.name for p in files]  # it is the last word: not written


@pytest.mark.parametrize(
    "keep", [6_000, 20_000, 60_000, 500_000], ids=["manifest", "results", "plots", "record"]
)
def test_campaign_on_a_full_disk(tmp_path: Path, small_fs: Path, keep: int) -> None:
    """Where the space runs out depends on ``keep`` (the ids say where, measured); the
    checks do not: one line, exit 4, nothing truncated, and --resume completes it."""
    camp = tmp_path / "tiny.toml"
    camp.write_text(
        'name = "tiny"\nsamples = 6\nseed = 1\nbatch_size = 1\ngains = ["paper"]\n'
        "[base]\nduration = 1.0\n[base.metrics]\nwindow_start = 0.2\n"
        '[[parameters]]\nname = "k"\nkind = "uniform"\nlow = 0.9\nhigh = 1.1\n'
        '[[criteria]]\nmetric = "track_rms.theta_l"\nmax = 1.0\n'
        '[record]\nworst = 2\nmetric = "track_rms.theta_l"\n'
    )
    fill(small_fs, keep)
    out = small_fs / "out"
    proc = subprocess.run(
        [*CLI, "campaign", str(camp), "--out", str(out), "--workers", "1", "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert_disk_full_error(proc, "campaign")
    if out.exists():
        files = assert_outputs_complete(out)
        assert "summary.json" not in [p.name for p in files]
    (small_fs / "filler").unlink()  # space again: the stored runs are kept, the rest run
    proc = subprocess.run(
        [*CLI, "campaign", str(camp), "--out", str(out), "--workers", "1", "--resume"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert pq.read_table(out / "results.parquet").num_rows == 6
    assert_outputs_complete(out)


# --------------------------------------------------------------------------------------
# Ctrl-C
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("when", ["simulating", "writing"])
def test_ctrl_c_ends_validate_quickly_with_130(tmp_path: Path, when: str) -> None:
    scen = scenario(tmp_path, "long", 20.0, 1.0)
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [*CLI, "validate", str(scen), "--out", str(out), "--no-figures"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=default_sigint,
    )
    assert proc.stdout is not None
    try:
        proc.stdout.readline()  # the run has started
        if when == "simulating":
            time.sleep(0.5)
        else:  # the trajectory table is there: the recording is being made or written
            deadline = time.monotonic() + 120
            while not (out / "long.parquet").exists() and time.monotonic() < deadline:
                time.sleep(0.005)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
        waited = time.monotonic() - t0
    finally:
        proc.kill()
        proc.wait(timeout=30)
    assert waited < 5.0, waited
    assert_outputs_complete(out)
    if when == "writing" and proc.returncode == 0:
        return  # the last file was written before the signal arrived: a complete run
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == "ftc validate: interrupted", err
    if when == "simulating":
        assert [p.name for p in out.iterdir() if not p.name.startswith(".")] == []  # none yet
