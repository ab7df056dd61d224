"""The main job, end to end: ``ftc validate`` on the paper suite (section 4.2).

The acceptance criteria of the scenario files are checked by the suite itself (report.json);
runs (d) and (e) are also checked against the independent numbers of paper-errata.md (printed gains,
Euler at 1 ms, ideal derivatives): RMS(f - fhat) over t > 10 s = 4.5e-3 with the printed
observer and 4.1e-4 with the corrected one.
"""

from __future__ import annotations

import json

import pytest

from ftc.cli import main
from ftc.io.recording_reader import read_recording


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    out = tmp_path_factory.mktemp("validate")
    rc = main(["validate", "--out", str(out)])
    report = json.loads((out / "report.json").read_text())
    return rc, out, {r["name"]: r for r in report["runs"]}, report


def test_suite_passes_and_writes_everything(suite):
    rc, out, runs, report = suite
    assert rc == 0 and report["passed"]
    assert set(runs) == {
        "a_no_fault",
        "b_fault_no_ftc",
        "c_fault_ftc_design",
        "d_fault_ftc_paper_printed",
        "e_fault_ftc_paper_corrected",
    }
    for name in runs:
        assert (out / f"{name}.parquet").is_file() and (out / f"{name}.rrd").is_file()
    assert len(report["figures"]) == 6 and all((out / f).is_file() for f in report["figures"])
    junit = (out / "junit.xml").read_text()
    assert "<failure" not in junit and junit.count("<testcase") == 12
    assert not list(out.glob(".*.tmp"))  # no temporaries left behind


def test_certified_design_meets_issue_4(suite):
    _, _, runs, _ = suite
    c, b = runs["c_fault_ftc_design"]["metrics"], runs["b_fault_no_ftc"]["metrics"]
    assert c["fault_est_rms_rel"] <= 0.05
    assert c["track_rms.theta_l"] * 10 <= b["track_rms.theta_l"]
    assert c["diverged"] == 0.0 and c["time_out_of_sector"] == 0.0


def test_printed_observer_bias_against_the_errata(suite):
    _, _, runs, _ = suite
    d = runs["d_fault_ftc_paper_printed"]["metrics"]
    e = runs["e_fault_ftc_paper_corrected"]["metrics"]
    assert d["fault_est_rms"] == pytest.approx(4.5e-3, rel=0.15)
    assert e["fault_est_rms"] == pytest.approx(4.1e-4, rel=0.15)
    assert d["fault_est_rms_rel"] > 0.1 > 0.05 > e["fault_est_rms_rel"]


def test_nominal_mismatch_is_at_integrator_accuracy(suite):
    _, _, runs, _ = suite
    for name, run in runs.items():
        m = run["metrics"]
        worst = max(v for k, v in m.items() if k.startswith("mismatch.shadow_max."))
        assert worst < 1e-10, name
    # the paper's gains run on the printed (rounded) model: that mismatch is reported
    d = runs["d_fault_ftc_paper_printed"]["metrics"]
    assert d["mismatch.design.shadow_max.theta_l"] > 1e-3


def test_recording_holds_the_run(suite):
    _, out, _, _ = suite
    rec = read_recording(out / "c_fault_ftc_design.rrd")
    assert rec.complete
    paths = set(rec.entities)
    assert {"/robot/rotor", "/robot/link", "/fault", "/events"} <= paths
    t0, t1 = rec.time_range()
    assert t0 == 0.0 and t1 == pytest.approx(60.0 - 1e-3)
    texts = [text for _, _, text in rec.events()]
    assert any("fault onset" in x for x in texts)
