"""``ftc envelope`` under a voltage limit: the saturation certificate's regions cover the
points they should, a contradiction inside one exits 1 naming the point; the CI summary.

The reference for coverage is the certificate's own largest fault
(:func:`ftc.synthesis.saturation.certify_saturation`: a bisection on the fault, solved
independently of the envelope's one region per point): at ``V = 0.2 V`` and ``|u| <= 0.1
V`` every fault up to it is inside a certified region and none above it is (0.083 V in
docs/saturation.md), and ``|u| + |f| >= V`` is not covered at all (no unsaturated
equilibrium). The CI summary is checked against ``envelope.json``'s numbers and the
closed-form boundary of ``tests/test_envelope.py``, and its saturation row and contradictions
against the same file.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

import pytest

from ftc.cli import main

LIMITED = """
name = "fault_under_limit"
duration = 2.0
dt = 0.001
seed = 1
[controller]
gains = "design"
anti_windup = "back_calculation"
[[fault]]
type = "step"
start = 0.0
value = 0.05
[disturbance]
type = "none"
[actuator]
voltage_limit = 0.2
[metrics]
window_start = 1.0
[[criteria]]
metric = "stuck_detected"
max = 0
"""

#: A threshold no run can meet: the tracking error is never below 1e-12 rad.
IMPOSSIBLE = """
[[criteria]]
metric = "track_max.theta_l"
max = 1e-12
"""

#: Faults 0.02, 0.045, 0.07 (certified), 0.095 (above the largest certified fault, still
#: |u| + |f| < V) and 0.12 (|u| + |f| >= V: not covered).
VARY = ["--vary", "fault.0.value=0.02:0.12", "--points", "4", "--resolution", "0.09"]


def envelope(tmp_path: Path, text: str, name: str) -> tuple[int, dict, Path]:
    src = tmp_path / f"{name}.toml"
    src.write_text(text)
    out = tmp_path / name
    code = main(["envelope", str(src), *VARY, "--out", str(out), "--quiet"])
    return code, json.loads((out / "envelope.json").read_text()), out


def test_points_inside_the_certified_fault_set_are_covered(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import tomllib

    from ftc.config.scenario import parse_scenario
    from ftc.suite.batch import design_model
    from ftc.suite.gains import GainsResolver
    from ftc.synthesis.saturation import certify_saturation, default_anti_windup

    code, rep, out = envelope(tmp_path, LIMITED, "covered")
    assert code == 0
    s = parse_scenario(tomllib.loads(LIMITED))
    g = GainsResolver()(s)
    cert = certify_saturation(design_model(s, g), g, 0.2, 0.1, 0.0, default_anti_windup(g))
    f_max = cert.max_fault
    assert 0.07 < f_max < 0.095  # docs/saturation.md: 0.083 V
    sat = rep["certificate"]["saturation"]
    status = {p["values"][0]: p["saturation"] for p in rep["points"]}
    assert len(status) == 5
    for f, st in status.items():
        want = "not covered" if f + 0.1 >= 0.2 else "inside" if f <= f_max else "outside"
        assert st == want, (f, st)
    assert (sat["checked"], sat["covered"], sat["inside"]) == (5, 4, 3)
    assert sat["consistent"] and sat["contradictions"] == []
    assert sat["inside_range"][0] == pytest.approx([0.02, 0.07])
    # one region per fault, solved for that fault: the fault step lies inside it
    assert [r["fault"] for r in sat["regions"]] == pytest.approx([0.02, 0.045, 0.07])
    assert all(0 < lv <= 1 for r in sat["regions"] for lv in r["level"])
    assert all(r["decay_rate"] >= 0.1 for r in sat["regions"])
    printed = capsys.readouterr().out
    assert "4 of the 5 points under a voltage limit covered, 3 inside" in printed
    page = (out / "report.html").read_text()
    assert "fault.0.value = 0.045" in page and "criteria hold" in page


def test_a_criterion_failing_inside_a_certified_region_is_a_contradiction(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    summary = tmp_path / "summary.md"
    monkeypatch.setenv("GITHUB_STEP_SUMMARY", str(summary))
    code, rep, out = envelope(tmp_path, LIMITED + IMPOSSIBLE, "contradiction")
    assert code == 1
    sat = rep["certificate"]["saturation"]
    assert rep["certificate"]["consistent"] is False and sat["consistent"] is False
    bad = {c["values"][0]: c["why"] for c in sat["contradictions"]}
    # the three certified faults, not the two outside (they fail it too)
    assert sorted(bad) == pytest.approx([0.02, 0.045, 0.07])
    assert all("track_max.theta_l <= 1e-12 fails" in w for w in bad.values())
    printed = capsys.readouterr().out
    assert "CONTRADICTION" in printed
    assert "contradiction at fault.0.value = 0.045: track_max.theta_l <= 1e-12 fails" in printed
    assert "contradiction at fault.0.value = 0.095" not in printed
    assert (out / "report.html").read_text().count('class="fail"') >= 3
    # the CI summary: the saturation row's counts from envelope.json, each contradiction named
    text = html.unescape(summary.read_text())
    assert "(gains design): complete, CONTRADICTION" in text
    assert (f"| saturation | {len(sat['regions'])} regions | {sat['covered']} covered, "
            f"{sat['inside']} inside | 3 contradict | **CONTRADICTION** |") in text
    assert text.count("- contradiction at fault.0.value = ") == 3


def test_the_ci_summary_says_the_envelope_json_numbers(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from test_envelope import SCENARIO, b_star

    from ftc.campaign.markdown import md_number

    summary = tmp_path / "summary.md"
    summary.write_text("earlier step\n")
    monkeypatch.setenv("GITHUB_STEP_SUMMARY", str(summary))
    src = tmp_path / "open.toml"
    src.write_text(SCENARIO)
    out = tmp_path / "open"
    argv = ["envelope", str(src), "--vary", "fault.0.value=0:0.1", "--resolution", "5e-3",
            "--points", "4", "--out", str(out), "--quiet"]  # fmt: skip
    assert main(argv) == 0
    rep = json.loads((out / "envelope.json").read_text())
    text = summary.read_text()
    assert text.startswith("earlier step\n### ftc envelope open_loop_bias (gains paper)")
    # criteria as table cells: "<" as an entity, which a CI page renders (not in a code span)
    rows = {html.unescape(line.split("|")[1].strip()): html.unescape(line)
            for line in text.splitlines()
            if line.startswith("| track_") or line.startswith("| effort_")}  # fmt: skip
    (b,) = rep["results"][0]["boundaries"]
    assert b["lo"] <= b_star() <= b["hi"]
    assert f"pass -> fail in [{md_number(b['lo'])}, {md_number(b['hi'])}]" in rows[
        "track_max.omega_m <= 0.5"]
    assert "holds on [0, 0.1]" in rows["track_max.theta_l <= 0.01"]
    assert "fails on [0, 0.1]" in rows["effort_max >= 0.2"]
    cert = rep["certificate"]
    assert f"| nominal | no | {cert['covered']} |" in text or cert["certified"] is None
    assert f"Cost: {rep['runs']} runs in {rep['rounds']} rounds" in text
