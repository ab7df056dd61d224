"""Scenario files: the shipped ones load; bad input is refused with a one-line error
naming the key, before any simulation starts (the CLI exits 2, no traceback)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ftc import FTCError
from ftc.cli import main
from ftc.config.scenario import load_scenario, parse_scenario
from ftc.control.gains import paper_gains, save_gains
from ftc.resources import VALIDATION_DIR

#: Scenario files (campaign, box and envelope files are tested with their own commands).
SHIPPED = sorted(
    p
    for p in VALIDATION_DIR.rglob("*.toml")
    if p.parent.name not in ("campaigns", "boxes", "envelopes")
)


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_shipped_scenarios_load(path):
    s = load_scenario(path)
    assert s.duration > 0 and s.steps == round(s.duration / s.dt)


def test_defaults_are_the_papers_scenario():
    s = parse_scenario({"name": "x"})
    assert (s.duration, s.dt, s.integrator) == (60.0, 1e-3, "RK4")
    assert (s.input.type, s.input.amplitude, s.input.frequency) == ("sinusoid", 0.1, 1.5)
    assert (s.disturbance.std, s.disturbance.period) == (1.0, 0.01)
    assert s.controller.observer == "corrected"


@pytest.mark.parametrize(
    "data, key",
    [
        ({"durration": 5.0}, "durration"),
        ({"duration": -1.0}, "duration"),
        ({"duration": "60"}, "duration"),
        ({"seed": 1.5}, "seed"),
        ({"plant": {"mass": 1.0}}, "mass"),
        ({"plant": {"Jm": -1.0}}, "Jm"),
        ({"controller": {"observer": "magic"}}, "controller.observer"),
        ({"controller": {"enabled": "yes"}}, "controller.enabled"),
        ({"fault": [{"type": "step", "start": 70.0, "value": 1.0}]}, "fault[0].start"),
        ({"fault": [{"type": "step", "start": 5.0, "end": 90.0}]}, "fault[0].end"),
        ({"fault": [{"type": "loss", "rho": 1.5}]}, "fault[0].rho"),
        ({"fault": [{"type": "step", "valeu": 1.0}]}, "valeu"),
        ({"fault": [{"type": "wobble"}]}, "fault[0].type"),
        ({"disturbance": {"std": -1.0}}, "disturbance.std"),
        ({"noise": {"std": [0.1, 0.1]}}, "noise.std"),
        ({"criteria": [{"metric": "x"}]}, "criteria[0]"),
        ({"metrics": {"window_start": 100.0}}, "metrics.window_start"),
    ],
)
def test_bad_scenario_names_the_key(data, key):
    with pytest.raises(FTCError) as exc:
        parse_scenario({"name": "bad", **data})
    msg = str(exc.value)
    assert key in msg and "\n" not in msg


def test_gains_made_for_another_c_is_refused(tmp_path):
    path = tmp_path / "g.json"
    save_gains(paper_gains(), path)  # made for C = I4
    s = parse_scenario({"name": "p", "outputs": "partial", "controller": {"gains": str(path)}})
    from ftc.suite.gains import resolve_gains

    with pytest.raises(FTCError, match="outputs='partial'"):
        resolve_gains([s])


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "text, needle",
    [
        ('name = "x"\nbogus = 1\n', "bogus"),
        ('name = "x"\nduration = -3\n', "duration"),
        ('name = "x"\nduration = "long"\n', "duration"),
        ('name = "x"\n[[fault]]\ntype = "step"\nstart = 99.0\nvalue = 1\n', "fault[0].start"),
        ('name = "x"\nduration = [\n', "malformed TOML"),
    ],
)
def test_validate_cli_rejects_bad_input_before_running(tmp_path, capsys, text, needle):
    p = _write(tmp_path, "s.toml", text)
    out = tmp_path / "out"
    assert main(["validate", str(p), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and "Traceback" not in err[0]
    assert not out.exists()  # nothing was written: the check came before any work


def test_validate_cli_missing_file_and_gains_for_other_c(tmp_path):
    gains = tmp_path / "g.json"
    save_gains(paper_gains(), gains)
    p = _write(
        tmp_path, "s.toml", f'name = "x"\noutputs = "partial"\n[controller]\ngains = "{gains}"\n'
    )
    proc = subprocess.run(
        [sys.executable, "-m", "ftc.cli", "validate", str(p), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "controller.gains" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    ok = _write(tmp_path, "ok.toml", 'name = "ok"\nduration = 1.0\n[metrics]\nwindow_start = 0.5\n')
    proc = subprocess.run(
        [sys.executable, "-m", "ftc.cli", "validate", str(ok), "--out", "/proc/forbidden"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 4 and "--out" in proc.stderr and "Traceback" not in proc.stderr
    proc = subprocess.run(
        [sys.executable, "-m", "ftc.cli", "validate", "nope.toml"], capture_output=True, text=True
    )
    assert proc.returncode == 2 and "not found" in proc.stderr


def test_validate_cli_writes_report_and_judges(tmp_path):
    """Two short runs; a relative criterion; report, JUnit and tables written."""
    a = _write(
        tmp_path,
        "a.toml",
        'name = "off"\nduration = 6.0\n[controller]\n'
        'enabled = false\ngains = "paper"\n[[fault]]\ntype = "step"\nstart = 1.0\n'
        "value = 0.05\n[metrics]\nwindow_start = 2.0\n",
    )
    b = _write(
        tmp_path,
        "b.toml",
        'name = "on"\nduration = 6.0\n[controller]\n'
        'gains = "paper"\n[[fault]]\ntype = "step"\nstart = 1.0\nvalue = 0.05\n'
        '[metrics]\nwindow_start = 2.0\n[[criteria]]\nmetric = "track_rms.theta_l"\n'
        'max = 0.5\nrelative_to = "off"\n[[criteria]]\nmetric = "fault_est_rms_rel"\n'
        "max = 1e-9\n",
    )
    out = tmp_path / "out"
    rc = main(["validate", str(a), str(b), "--out", str(out), "--no-figures", "--no-recordings"])
    assert rc == 1  # the second criterion is impossible: the suite fails, honestly
    rep = json.loads((out / "report.json").read_text())
    assert rep["passed"] is False
    on = next(r for r in rep["runs"] if r["name"] == "on")
    off = next(r for r in rep["runs"] if r["name"] == "off")
    c0, c1 = on["criteria"]
    assert c0["passed"] and c0["threshold"] == pytest.approx(
        0.5 * off["metrics"]["track_rms.theta_l"]
    )
    assert not c1["passed"] and c1["threshold"] == 1e-9
    junit = (out / "junit.xml").read_text()
    assert junit.count("<testcase") == 4 and junit.count("<failure") == 1
    from ftc.io.report import read_trajectory

    tr = read_trajectory(out / "on.parquet")
    assert tr["t"].shape == (6000,) and np.all(np.diff(tr["t"]) > 0)
