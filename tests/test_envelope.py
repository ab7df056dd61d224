"""``ftc envelope``: a boundary known in closed form, resume without reruns, bad specs.

The reference is the plant's own equation (123), solved by hand: with the link decoupled
(``k`` at 1e-9 N m/rad), no input, no disturbance and the controller off, a constant bias
``b`` on the motor gives ``Jm w' = -Bv w + Ktau b`` from rest, so
``w(t) = (Ktau b / Bv) (1 - exp(-Bv t / Jm))``, increasing in ``t``. The reference model,
driven by u = 0, stays at 0, so ``track_max.omega_m`` over the window is ``w`` at the end
of the run, and ``track_max.omega_m <= W`` starts to fail at
``b* = W Bv / (Ktau (1 - exp(-Bv T / Jm)))``. Table 1's numbers are typed here from the
paper, not read from the code.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from ftc.cli import main

#: Table 1 of the paper: rotor inertia [kg m^2], viscous friction [N m s/rad], torque
#: constant [N m/V].
JM, BV, KTAU = 0.0037, 0.0046, 0.08
DURATION, W = 6.0, 0.5

SCENARIO = f"""
name = "open_loop_bias"
duration = {DURATION}
dt = 0.002
[plant]
k = 1e-9
[controller]
enabled = false
gains = "paper"
[input]
type = "zero"
[disturbance]
type = "none"
[metrics]
window_start = 3.0
[[fault]]
type = "bias"
value = 0.01
[[criteria]]
metric = "track_max.omega_m"
max = {W}
[[criteria]]
metric = "track_max.theta_l"
max = 0.01
[[criteria]]
metric = "effort_max"
min = 0.2
"""


def b_star(ktau_factor: float = 1.0) -> float:
    ktau = KTAU * ktau_factor
    return W * BV / (ktau * (1.0 - math.exp(-BV * DURATION / JM)))


@pytest.fixture
def scenario(tmp_path: Path) -> Path:
    p = tmp_path / "open.toml"
    p.write_text(SCENARIO)
    return p


def stored_values(out: Path, key: str) -> list[float]:
    rows = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    return [r["factors"][key] for r in rows]


def test_bias_boundary_matches_the_closed_form(scenario: Path, tmp_path: Path) -> None:
    out = tmp_path / "env"
    res = 1.5e-3
    argv = ["envelope", str(scenario), "--vary", "fault.0.value=0:0.1", "--resolution", str(res)]
    assert main([*argv, "--points", "4", "--out", str(out)]) == 0
    rep = json.loads((out / "envelope.json").read_text())
    r, link, effort = rep["results"]
    # the link is decoupled (k = 1e-9): it stays at rest, so its criterion holds everywhere;
    # with the controller off u_act = b, so max|u_act| = b <= 0.1 < 0.2 fails everywhere
    assert (link["status"], effort["status"]) == ("holds", "fails")
    assert link["boundaries"] == effort["boundaries"] == []
    (b,) = r["boundaries"]
    assert r["status"] == "boundary" and b["passes"] == "below"
    assert b["lo"] <= b_star() <= b["hi"] and b["hi"] - b["lo"] <= res
    assert b["margin_lo"] >= 0 > b["margin_hi"]
    # 5 grid points, then 4 per round: the width 0.025 shrinks by 5 per round to 0.001
    assert rep["rounds"] == 3 and rep["runs"] == 5 + 4 + 4 == rep["evaluated"]
    assert rep["complete"] is True


def test_boundary_curve_follows_one_over_ktau(scenario: Path, tmp_path: Path) -> None:
    out = tmp_path / "curve"
    argv = ["envelope", str(scenario), "--vary", "plant_scale.Ktau=0.5:1", "--vary",
            "fault.0.value=0:0.1", "--grid", "2", "--criteria", "track_max.omega_m",
            "--points", "4", "--resolution", "2e-3", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    rep = json.loads((out / "envelope.json").read_text())
    by_factor = {r["at"]["plant_scale.Ktau"]: r["boundaries"][0] for r in rep["results"]}
    # one round evaluates both grid values' brackets: 2 x 5 + 2 x 4 + 2 x 4 points
    assert set(by_factor) == {0.5, 1.0}
    for f, b in by_factor.items():
        assert b["lo"] <= b_star(f) <= b["hi"] and b["hi"] - b["lo"] <= 2e-3
    assert rep["rounds"] == 3 and rep["runs"] == 26


def test_an_interrupted_search_resumes_without_rerunning(
    scenario: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "env"
    argv = ["envelope", str(scenario), "--vary", "fault.0.value=0:0.1", "--resolution",
            "1.5e-3", "--points", "4", "--out", str(out)]  # fmt: skip
    assert main([*argv, "--max-rounds", "2"]) == 0
    first = stored_values(out, "fault.0.value")
    assert len(first) == 5 + 4
    assert json.loads((out / "envelope.json").read_text())["complete"] is False
    capsys.readouterr()
    assert main([*argv, "--resume"]) == 0
    said = capsys.readouterr().out
    assert "(4 run now, 9 read back)" in said
    every = stored_values(out, "fault.0.value")
    assert every[: len(first)] == first and len(every) == len(set(every)) == 13
    rep = json.loads((out / "envelope.json").read_text())
    assert rep["complete"] is True and rep["runs"] == 13
    b = rep["results"][0]["boundaries"][0]
    assert b["lo"] <= b_star() <= b["hi"] and b["hi"] - b["lo"] <= 1.5e-3
    # resuming a complete search runs nothing; to a finer resolution, only the new round
    assert main([*argv, "--resume"]) == 0
    assert "(0 run now, 13 read back)" in capsys.readouterr().out
    assert main([*argv, "--resume", "--resolution", "3e-4"]) == 0
    assert "(4 run now, 13 read back)" in capsys.readouterr().out
    b = json.loads((out / "envelope.json").read_text())["results"][0]["boundaries"][0]
    assert b["lo"] <= b_star() <= b["hi"] and b["hi"] - b["lo"] <= 3e-4


@pytest.mark.parametrize(
    ("vary", "fragment"),
    [
        (["fault.0.value=0.1:0.1"], "is an empty range"),
        (["fault.0.value=0.2:0.1"], "is an empty range"),
        (["plant_scale.mass=0.5:2"], "unknown quantity 'plant_scale.mass'"),
        (["duration=1:2"], "unknown quantity 'duration'"),
        (["fault.2.value=0:1"], "the scenario has 1 fault component(s)"),
        (["fault.0.rho=0:1"], "unknown key 'rho' for a bias fault"),
        (["fault.0.value=0:x"], "'x' is not a number"),
        (["fault.0.value"], "expected QUANTITY=LO:HI"),
        (["plant_scale.k=-1:2"], "must be > 0"),
        ([], "give the quantity to vary"),
    ],
)
def test_bad_specs_are_one_line_errors_before_any_run(
    scenario: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    vary: list[str],
    fragment: str,
) -> None:
    out = tmp_path / "never"
    argv = ["envelope", str(scenario), "--out", str(out)]
    for v in vary:
        argv += ["--vary", v]
    rc = main(argv)
    cap = capsys.readouterr()
    assert rc == 2 and cap.out == ""
    assert cap.err.count("\n") == 1 and cap.err.startswith("ftc envelope: error: ")
    assert fragment in cap.err and "Traceback" not in cap.err
    assert not out.exists()


def test_shipped_envelope_files_are_complete_requests() -> None:
    """Every shipped envelope file is checked as ``ftc envelope`` checks it (no run)."""
    from ftc.envelope.spec import build_spec, load_target
    from ftc.resources import VALIDATION_DIR

    files = sorted((VALIDATION_DIR / "envelopes").glob("*.toml"))
    assert len(files) == 16
    limited = {"fault_limit_design", "voltage_limit_design"}  # the saturation certificate's
    for f in files:
        data, source, opts = load_target(str(f))
        spec = build_spec(data, source, opts["vary"], resolution=opts.get("resolution"))
        want = (["track_max.theta_l", "stuck_detected"] if f.stem in limited
                else ["fault_est_rms_rel", "track_rms.theta_l"])  # fmt: skip
        assert [c.metric for c in spec.criteria] == want
        assert spec.base.controller.gains in ("design", "paper")


def test_bad_envelope_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "e.toml"
    p.write_text('[envelope]\nvary = "fault.0.value=0:1"\n[scenario]\nname = "x"\n')
    assert main(["envelope", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "envelope.vary must be a list" in err


def test_worker_processes_find_the_closed_form_boundary(scenario: Path, tmp_path: Path) -> None:
    """The points of each round run as campaign batch tasks on two worker processes."""
    out = tmp_path / "procs"
    argv = ["envelope", str(scenario), "--vary", "fault.0.value=0:0.1", "--resolution",
            "1.5e-3", "--points", "4", "--workers", "2", "--criteria", "track_max.omega_m",
            "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    rep = json.loads((out / "envelope.json").read_text())
    b = rep["results"][0]["boundaries"][0]
    assert b["lo"] <= b_star() <= b["hi"] and rep["runs"] == 13
    rows = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert len({r["batch"] for r in rows}) == 6  # two batches (one per worker) per round


def test_points_covered_by_the_certificates() -> None:
    """Nominal certificate: the design plant with additive faults only; the m, k +-20 % box:
    every plant factor inside [0.8, 1.2] for m and k, 1 for the others (by hand)."""
    from ftc.config.box import load_box
    from ftc.config.scenario import parse_scenario
    from ftc.envelope.certificate import covered
    from ftc.resources import VALIDATION_DIR

    box = load_box(str(VALIDATION_DIR / "boxes" / "mk_20pct.toml"))

    def at(scale: dict[str, float], fault: str = "bias", limit: float | None = None) -> bool:
        key = "rho" if fault == "loss" else "value"
        data: dict = {"plant_scale": scale, "fault": [{"type": fault, key: 0.5}]}
        if limit is not None:
            data["actuator"] = {"voltage_limit": limit}
        return covered(parse_scenario(data, where=""), box)

    assert at({"k": 1.1}) and at({"k": 0.8, "m": 1.2}) and at({})
    assert not at({"k": 1.3}) and not at({"Ktau": 1.1}) and not at({"m": 0.79})
    assert not at({"k": 1.1}, fault="loss") and not at({"k": 1.1}, limit=5.0)
    nominal = parse_scenario({"fault": [{"type": "ramp", "slope": 0.1}]}, where="")
    assert covered(nominal) and not covered(parse_scenario({"plant_scale": {"k": 1.1}}, where=""))
    # the continuous loop only: a control period, a delay or a sensor fault is not covered
    ramp = [{"type": "ramp", "slope": 0.1}]
    for extra in ({"controller": {"period": 0.005}},
                  {"controller": {"input_delay": 2}},
                  {"sensor_fault": [{"type": "bias", "channel": "theta_l", "value": 0.01}]}):
        assert not covered(parse_scenario({"fault": ramp, **extra}, where=""))
        assert not covered(parse_scenario({"fault": ramp, **extra}, where=""), box)


def test_envelope_page_and_figure_in_the_browser(
    scenario: Path, tmp_path: Path, browser_context: Any
) -> None:
    """report.html of an envelope: the boundary row the closed form predicts, the figure
    decoded by Chromium, no console error, nothing fetched; envelope.json's points hold
    each criterion's verdict and margin, the margin recomputed here from the threshold and
    the closed-form steady rate (the run ends before the rate settles, so only its sign)."""
    from test_html_report import assert_not_blank, open_page

    out = tmp_path / "env"
    argv = ["envelope", str(scenario), "--vary", "fault.0.value=0:0.1", "--resolution", "0.01",
            "--points", "4", "--criteria", "track_max.omega_m", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    rep = json.loads((out / "envelope.json").read_text())
    assert {"envelope.png", "report.html"} <= {p.name for p in out.iterdir()}
    for p in rep["points"]:
        (b,) = p["values"]
        assert p["passed"] == [b < b_star()] and (p["margin"][0] >= 0) == (b < b_star())

    page = open_page(browser_context, out / "report.html")
    for ident in ("boundaries", "figure", "certificate", "cost", "provenance"):
        assert page.locator(f"section#{ident}").count() == 1, ident
    (row,) = page.locator("section#boundaries tbody tr").all()
    cells = row.locator("td").all_inner_texts()
    assert cells[0] == "track_max.omega_m <= 0.5" and cells[2] == "boundary"
    assert float(cells[3]) <= b_star() <= float(cells[4])
    sizes = page.evaluate("Array.from(document.images).map(i => [i.complete, i.naturalWidth])")
    assert sizes and all(ok and w > 0 for ok, w in sizes)
    shot = tmp_path / "envelope.png"
    page.screenshot(path=str(shot), full_page=True)
    assert_not_blank(shot)
    page.close()


def test_progress_lines_per_round_on_stderr(scenario: Path, tmp_path: Path) -> None:
    """Not on a terminal: plain progress lines on stderr, one display per round, its runs
    counted as the search's rounds run them (5 grid points, then 4 per round); stdout
    identical with --quiet, which shows none."""
    import subprocess
    import sys

    argv = [sys.executable, "-m", "ftc.cli", "envelope", str(scenario), "--vary",
            "fault.0.value=0:0.1", "--resolution", "1.5e-3", "--points", "4",
            "--criteria", "track_max.omega_m"]  # fmt: skip
    shown = subprocess.run([*argv, "--out", str(tmp_path / "a"), "--progress-every", "1e-6"],
                           capture_output=True, text=True, timeout=300)  # fmt: skip
    quiet = subprocess.run([*argv, "--out", str(tmp_path / "b"), "--quiet"],
                           capture_output=True, text=True, timeout=300)  # fmt: skip
    assert shown.returncode == quiet.returncode == 0, shown.stderr
    lines = [ln for ln in shown.stderr.splitlines() if ln.startswith("envelope open_loop_bias")]
    finals = {ln.split(":")[0]: ln.split(": ")[1].split(" runs")[0] for ln in lines}
    assert finals == {
        "envelope open_loop_bias round 1": "5/5",
        "envelope open_loop_bias round 2": "4/4",
        "envelope open_loop_bias round 3": "4/4",
    }
    assert "round" not in quiet.stderr
    strip = [ln for ln in shown.stdout.splitlines() if "s; report" not in ln and "->" not in ln]
    assert strip == [
        ln for ln in quiet.stdout.splitlines() if "s; report" not in ln and "->" not in ln
    ]
