"""``ftc inspect``: summaries of good recordings, one-line errors for bad files."""

from __future__ import annotations

import base64
import json
import os
import signal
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


# A 1298-byte recording that makes rerun-sdk 0.46.1's Rust decoder panic in a reader thread
# ("arrow-ipc convert.rs: not implemented: Type NONE not supported"), which aborts the process
# (SIGABRT). Crafted from a bit-flip run of tests/test_hostile_input.py: the store-info message
# of ``write_recording``'s output, then one of its chunk messages with one bit flipped (an
# Arrow field's type tag, in an LZ4 literal, set to NONE), no footer (so --allow-incomplete).
_DECODER_ABORT_RRD = (
    "UlJGMgAuAQABAgAAAQAAAAAAAABbAAAAAAAAAAoSCaUtjveB7fEYEWGVhK1tpsxREkUSLwgBEiQ2NTA0ODEx"
    "Ni0zNTQ5LTRmYTMtYTk0MC1lYWVjMzkyYTEzNmIaBQoDZnRjKgwIAhIICgYIAxALGAcyBAiA3AQCAAAAAAAA"
    "AIsEAAAAAAAACi8IAhIkcmVjXzM1NzcxYTE4NDk2YzRhYjZiNDg0ODQ2NjdjMzhiYTYyGgUKA2Z0YxACGMgR"
    "IAEqugig//////gFAAAQAAEA8AAKAA4ADAALAAQACgAAABQTADAAAAEOAFMMAAAACBgA8A0IAAAAvAAAAAMA"
    "AACAAAAANAAAAAQAAADU+v//HAAATADyEwUAAAAwLjEuNgAAAA4AAABzb3JiZXQ6dmVyc2lvbgAAAPssAPIf"
    "MAAAACYAAABjaHVua18xOEYxRUQ4MUY4RDdGMEExNTQ2YWIwYzdmNmQwM2EyM3wAgHJlcnVuOmlknQATSEgA"
    "AKwA9QILAAAAL3RpbWVfcGFuZWwAESwAs2VudGl0eV9wYXRorACijAMAAKACAACwAbwAQH79///MADEcAADs"
    "AJMAAAEMUAAAAAEUABEEAgAA3ABxFAAQAA4AD/IAEQg4ARUQLAEgAQIMACKy/JQAAAIAADQAQGl0ZW0MAJAY"
    "AAAAVGltZVCeAPAAQmx1ZXByaW50OnN0YXRlIAAALABQzAAAAIg8AQOoABMoTAAAWAAAIABAZGF0YSwAAKAB"
    "AggBc2tpbmQAAFAoAABQARQl+AAkLmJlAMEuY29tcG9uZW50cy5/ABNTdQAAOAECSAAFIgBBX3R5cJAAE6RU"
    "AB8kvAAQFA90AAZIACMA5EAAVDgAAAAtIAAHlABQYXJjaGVtAC5zLhcBCVQABSoAYwCm////QJQBA6gBIAog"
    "EQEBAgBxBgAIAAYABgwAAJ4CAgIAAJQCQGxvZ18bAgASAAAaABdgZAEijP2wAQBkAQC4Al9pbmRleGQBABe0"
    "KAAAjAExdHJ1KAEG/ACzaXNfc29ydGVkAOAsAABgAQyAAABoAAJ0AQFqADBfbmGYAJESABgAFAASABMwAJMM"
    "AAQAEgAAADx8AQLkACABAqACEQgeABELKAAADAEDpwJVAAkAAADyAQOgAwjoAC90/ugAExecKAAP6AANE8gs"
    "AADoAAyAAA/oAAkbAOgAGUTUASAADywDAgIAANQBEQTUAQBQAAA6AAE8AeEuY29udHJvbHMuUm93SQwEAKwA"
    "G7D0ACZo//QAEAdoBAI2AAHgBAFIAANAAxeQKAAASAAP3AEJE7wsAACUAQaQAACaAwPNAiBVSc8AAUAFsEFS"
    "Uk9XOmV4dGVu+QQSOuwBAsQBANgAAOwBAAQAANgBYBMAAAB7IiIA4HNwYWNlIjoicm93In0ADAEMSABAbWV0"
    "YXIAAEwADwIAKQAABiJ4AVwBcQwAGgAYABeWAABcAwDgABBAAQUGAgAQAwwGExi8AACEBCJsADwACCcAAEQD"
    "CBAAAAIADxAALQACAABwAA8CAAUAHAIAAgAQQAUABwIABBAAAGQBAAIAAOQFCAIABBAABCAAGMAdAAcQAAQg"
    "AAERBggCAAPZAAMHAA8CAB7/ARjx7YH40oWAE2hPOhh0/elBAB4PAgAscK+o0viB7fFjAg8CACYP/AAlAAIA"
    "AIwFDwIAKYD/////AAAAADISCaHw1/iB7fEYESM60PbHsGpUOAA="
)


def test_decoder_crash_is_one_line_error(tmp_path, capfd):
    """The crafted file kills a process that decodes it (checked on a bare child running
    rerun's reader, not ftc's isolation); ``ftc inspect`` survives it: exit 2, one line."""
    path = tmp_path / "abort.rrd"
    path.write_bytes(base64.b64decode(_DECODER_ABORT_RRD))
    bare_reader = (
        "import sys, rerun as rr; r = rr.chunk.RrdReader(sys.argv[1]); "
        "[None for _ in r.stream(store=r.recordings()[0])]"
    )
    bare = subprocess.run(
        [sys.executable, "-c", bare_reader, str(path)],
        capture_output=True,
        timeout=120,
    )
    assert bare.returncode == -signal.SIGABRT, bare.stderr[-500:]
    assert main(["inspect", "--allow-incomplete", str(path)]) == 2
    out, err = capfd.readouterr()
    assert out == ""
    assert err == (
        f"ftc inspect: error: {path}: not a readable recording: the decoder crashed (SIGABRT)\n"
    )


def test_decoder_crash_log_goes_to_library_log(tmp_path):
    """The child's panic message is library output: in the FTC_LIBRARY_LOG file, not on stderr."""
    path = tmp_path / "abort.rrd"
    path.write_bytes(base64.b64decode(_DECODER_ABORT_RRD))
    log = tmp_path / "library.log"
    proc = subprocess.run(
        [sys.executable, "-m", "ftc.cli", "inspect", "--json", "--allow-incomplete", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "FTC_LIBRARY_LOG": str(log)},
    )
    assert (proc.returncode, proc.stdout) == (2, "")
    assert len(proc.stderr.splitlines()) == 1 and "decoder crashed (SIGABRT)" in proc.stderr
    assert "panicked at" in log.read_text()
