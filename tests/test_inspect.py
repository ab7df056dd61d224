"""``ftc inspect``: summaries of good recordings, one-line errors for bad files."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import rerun as rr

from ftc.cli import main
from ftc.io.recording import write_recording
from ftc.io.recording_reader import read_recording, summarise
from ftc.model.params import Params
from ftc.model.ts import PAPER_R
from ftc.sim.mismatch import mismatch_stats, plant_trajectory

DT = 1e-3


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    rng = np.random.default_rng(7)
    T = 1000
    traj = plant_trajectory(0.3 * rng.standard_normal(T), rng.standard_normal(T))
    series, _ = mismatch_stats(traj, Params(), DT, PAPER_R)
    path = tmp_path_factory.mktemp("inspect") / "good.rrd"
    meta = {"scenario": "inspected", "dt": DT, "events": [(0.25, "WARN", "fault onset")]}
    write_recording(path, traj, meta, series)
    return path, traj


def test_inspect_prints_entities_range_and_statistics(good, capfd):
    path, traj = good
    assert main(["inspect", str(path)]) == 0
    out, err = capfd.readouterr()
    assert err == ""
    assert "recording inspected" in out and "complete, with blueprint" in out
    assert "0 .. 0.999 s" in out
    line = next(x for x in out.splitlines() if x.strip().startswith("/states/theta_l/plant "))
    count, lo, hi, mean = line.split()[1:5]
    assert int(count) == 1000
    assert float(lo) == pytest.approx(traj["theta_l"].min(), rel=1e-5)
    assert float(hi) == pytest.approx(traj["theta_l"].max(), rel=1e-5)
    assert float(mean) == pytest.approx(traj["theta_l"].mean(), rel=1e-5)
    for entity in ("/robot/rotor/rotor", "/robot/link/link", "/run/info", "/mismatch/shadow/"):
        assert entity in out
    assert "0.250000 s  WARN  fault onset" in out


def test_inspect_json(good, capfd):
    path, traj = good
    assert main(["inspect", "--json", str(path)]) == 0
    summary = json.loads(capfd.readouterr().out)
    assert summary["time_range"] == [0.0, 0.999]
    st = summary["series"]["/control/u_act"]
    assert st["count"] == 1000 and st["max"] == traj["u_act"].max()
    assert summary == json.loads(json.dumps(summarise(read_recording(path))))


def _bad_files(tmp_path, good_path):
    data = good_path.read_bytes()
    files = {
        "missing": tmp_path / "missing.rrd",
        "empty": tmp_path / "empty.rrd",
        "text": tmp_path / "text.rrd",
        "truncated": tmp_path / "truncated.rrd",
        "directory": tmp_path,
    }
    files["empty"].write_bytes(b"")
    files["text"].write_text("this is not a recording\n" * 50)
    files["truncated"].write_bytes(data[: len(data) // 2])
    # a recording without footer, as left by a killed writer
    nofooter = tmp_path / "nofooter.rrd"
    rec = rr.RecordingStream("ftc", recording_id="nofooter")
    rec.save(nofooter, write_footer=False)
    rec.send_columns(
        "/s",
        indexes=[rr.TimeColumn("time", duration=np.arange(5).astype("timedelta64[ns]"))],
        columns=rr.Scalars.columns(scalars=np.arange(5.0)),
    )
    rec.disconnect()
    files["nofooter"] = nofooter
    return files


@pytest.mark.parametrize("kind", ["missing", "empty", "text", "truncated", "directory", "nofooter"])
def test_bad_files_are_one_line_errors(kind, good, tmp_path, capfd):
    path = _bad_files(tmp_path, good[0])[kind]
    capfd.readouterr()  # drop rerun's own warning about writing a file without footer
    assert main(["inspect", str(path)]) == 2
    out, err = capfd.readouterr()
    assert out == ""
    assert err.count("\n") == 1 and err.startswith("ftc inspect: error: "), err


def test_incomplete_file_can_be_read_on_request(good, tmp_path, capfd):
    path = _bad_files(tmp_path, good[0])["nofooter"]
    assert main(["inspect", "--allow-incomplete", str(path)]) == 0
    out = capfd.readouterr().out
    assert "INCOMPLETE (no footer)" in out and "/s/0" in out


def test_cli_subprocess_exit_status_and_single_line(tmp_path):
    bad = tmp_path / "bad.rrd"
    bad.write_bytes(b"RRF2" + b"\0" * 100)
    proc = subprocess.run(
        [sys.executable, "-m", "ftc.cli", "inspect", str(bad)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert len(proc.stderr.splitlines()) == 1, proc.stderr
