"""Signed margins: how far a criterion's value is from its threshold, >= 0 exactly on a pass.

The expected margins are worked out by hand in the comments (threshold minus value for a
``max``, value minus threshold for a ``min``, divided by the threshold's magnitude for the
relative margin); the end-to-end checks recompute them from the value and threshold the
report prints, with the same hand formula, in report.json, JUnit and the printed table.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from test_ci_summary import SCENARIO as ONE_CRITERION

from ftc.cli import main
from ftc.config.criteria import Criterion, evaluate_criteria, margin
from ftc.io.report import margins_of

INF = math.inf


@pytest.mark.parametrize(
    ("op", "value", "threshold", "expected", "passed"),
    [
        # max 0.01, value 0.004: 0.01 - 0.004 = 0.006 below the limit, 0.006 / 0.01 = 60 %
        ("max", 0.004, 0.01, (0.006, 0.6), True),
        # max 0.01, value 0.025: 0.015 over the limit, 150 % of it
        ("max", 0.025, 0.01, (-0.015, -1.5), False),
        # min 0.1, value 0.21: 0.11 above the floor, 110 %
        ("min", 0.21, 0.1, (0.11, 1.1), True),
        # min 0.1, value 0.05: 0.05 short of the floor, half of it
        ("min", 0.05, 0.1, (-0.05, -0.5), False),
        # a negative threshold: min -2, value -1.5: 0.5 above, 0.5 / |-2| = 25 %
        ("min", -1.5, -2.0, (0.5, 0.25), True),
        # on the threshold: a pass (the inequality is not strict) with zero margins
        ("max", 0.01, 0.01, (0.0, 0.0), True),
        # threshold 0: time_out_of_sector <= 0 met exactly, and missed by 0.5 s
        ("max", 0.0, 0.0, (0.0, 0.0), True),
        ("max", 0.5, 0.0, (-0.5, -INF), False),
        # NaN value (undefined metric, diverged run) or NaN threshold (missing reference)
        ("max", math.nan, 0.01, (-INF, -INF), False),
        ("min", 0.3, math.nan, (-INF, -INF), False),
        # infinite values: as far from the threshold as they imply
        ("max", INF, 0.01, (-INF, -INF), False),
        ("min", INF, 0.1, (INF, INF), True),
        ("max", INF, INF, (0.0, 0.0), True),
    ],
)
def test_margin_by_hand(
    op: str, value: float, threshold: float, expected: tuple[float, float], passed: bool
) -> None:
    got = margin(op, value, threshold)
    assert got == pytest.approx(expected, rel=1e-12, abs=0.0)
    (c,) = evaluate_criteria((Criterion("x", op, threshold=threshold),), {"x": value}, {})
    assert c["passed"] is passed
    assert (c["margin"] >= 0) is passed and (c["margin_rel"] >= 0) is passed


def test_relative_criterion_margin() -> None:
    # track_rms <= 0.1 x track_rms[off]: off's 0.04 gives the threshold 0.004; the value
    # 0.003 is 0.001 inside it, 25 %; the value 0.005 is 0.001 over, -25 %
    crit = (Criterion("track_rms", "max", relative_to="off", factor=0.1),)
    others = {"off": {"track_rms": 0.04}}
    (ok,) = evaluate_criteria(crit, {"track_rms": 0.003}, others)
    (bad,) = evaluate_criteria(crit, {"track_rms": 0.005}, others)
    assert ok["passed"] and (ok["margin"], ok["margin_rel"]) == pytest.approx((0.001, 0.25))
    assert not bad["passed"]
    assert (bad["margin"], bad["margin_rel"]) == pytest.approx((-0.001, -0.25))
    # min: >= 3 x off's 0.04 = 0.12; value 0.15 is 0.03 above, 25 %
    (up,) = evaluate_criteria(
        (Criterion("track_rms", "min", relative_to="off", factor=3.0),), {"track_rms": 0.15},
        others,
    )  # fmt: skip
    assert up["passed"] and (up["margin"], up["margin_rel"]) == pytest.approx((0.03, 0.25))
    # the reference run missing: the criterion fails with the margin -inf
    (lost,) = evaluate_criteria(crit, {"track_rms": 0.003}, {})
    assert not lost["passed"] and lost["margin"] == -INF and lost["margin_rel"] == -INF


def test_null_margins_read_back_with_the_verdicts_sign() -> None:
    # JSON writes an infinite margin as null: the verdict restores its sign
    assert margins_of({"passed": False, "margin": None, "margin_rel": None}) == (-INF, -INF)
    assert margins_of({"passed": True, "margin": 0.5, "margin_rel": None}) == (0.5, INF)
    m = margins_of({"passed": True})  # a report written before margins existed
    assert math.isnan(m[0]) and math.isnan(m[1])


#: The CI summary's 1 s scenario (one criterion on track_rms.theta_l, max = {limit}) and a
#: second criterion on a metric a run without a fault leaves undefined (NaN).
SCENARIO = ONE_CRITERION + '\n[[criteria]]\nmetric = "fault_est_rms_rel"\nmax = 0.05\n'


def test_report_junit_and_table_carry_the_margins(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A known pass (a generous limit) and a known fail (an impossible one) on the same
    1 s run; the second criterion's metric is undefined without a fault (NaN): -inf."""
    paths = []
    for name, limit in (("ok", 1.0), ("bad", 1e-12)):
        p = tmp_path / f"{name}.toml"
        p.write_text(SCENARIO.format(name=name, limit=limit))
        paths.append(str(p))
    out = tmp_path / "o"
    code = main(["validate", *paths, "--out", str(out), "--no-figures", "--no-recordings"])
    assert code == 1
    printed = capsys.readouterr().out
    rep = json.loads((out / "report.json").read_text())
    runs = {r["name"]: r for r in rep["runs"]}
    ok, bad = runs["ok"]["criteria"][0], runs["bad"]["criteria"][0]
    v = ok["value"]
    assert 0 < v < 1e-3 and bad["value"] == v  # the same run twice: the same tracking
    assert ok["passed"] and ok["margin"] == pytest.approx(1.0 - v, rel=1e-15)
    assert ok["margin_rel"] == pytest.approx(1.0 - v, rel=1e-15)
    assert not bad["passed"] and bad["margin"] == pytest.approx(1e-12 - v, rel=1e-15)
    assert bad["margin_rel"] == pytest.approx((1e-12 - v) / 1e-12, rel=1e-12)
    nan_crit = runs["ok"]["criteria"][1]
    assert nan_crit["value"] is None and not nan_crit["passed"]
    assert nan_crit["margin"] is None and nan_crit["margin_rel"] is None  # -inf as null

    cases = ET.parse(out / "junit.xml").getroot().iter("testcase")
    props = {
        (tc.get("classname"), tc.get("name")): {
            p.get("name"): p.get("value") for p in tc.iter("property")
        }
        for tc in cases
    }
    p_ok = props[("ok", "track_rms.theta_l <= 1")]
    p_bad = props[("bad", "track_rms.theta_l <= 1e-12")]
    assert float(p_ok["margin"]) == ok["margin"] and float(p_bad["margin"]) == bad["margin"]
    assert float(p_bad["margin_rel"]) == bad["margin_rel"]
    assert props[("ok", "fault_est_rms_rel <= 0.05")]["margin"] == "-inf"
    junit = (out / "junit.xml").read_text()
    assert f"margin {bad['margin']:+.4g} ({100 * bad['margin_rel']:+.1f} %)" in junit

    header = next(ln for ln in printed.splitlines() if ln.startswith("run "))
    assert header.split()[-4:] == ["threshold", "margin", "rel", "verdict"]
    row_ok = next(ln for ln in printed.splitlines() if "track_rms.theta_l <= 1 " in ln)
    row_bad = next(ln for ln in printed.splitlines() if "track_rms.theta_l <= 1e-12" in ln)
    assert f"{1.0 - v:+.4g}" in row_ok and row_ok.endswith("PASS")
    assert f"{100 * (1e-12 - v) / 1e-12:+.1f} %" in row_bad and row_bad.endswith("FAIL")
    row_nan = next(ln for ln in printed.splitlines() if ln.startswith("ok ") and "fault_est" in ln)
    assert row_nan.split()[-3:] == ["-inf", "-inf", "FAIL"]


def test_campaign_summary_names_the_smallest_margin_and_its_sample(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Four 1 s samples of a tiny campaign: the smallest margin in the summary is the
    smallest of threshold - value over the stored rows (worked out here from the values),
    in the sample that has it."""
    from test_campaign import quiet_run, tiny_campaign

    from ftc.campaign.store import iter_rows
    from ftc.config.campaign import load_campaign

    camp = load_campaign(tiny_campaign(tmp_path, samples=4, batch_size=4))
    res = quiet_run(camp, tmp_path / "out", workers=1)
    rows = list(iter_rows(tmp_path / "out"))
    for label in ("design", "paper"):
        mine = [r for r in rows if r["gains"] == label]
        values = np.array([r["criteria"][0]["value"] for r in mine], dtype=float)
        by_hand = 0.004 - values  # max = 0.004 on track_rms.theta_l
        j = int(np.argmin(by_hand))
        (cr,) = res.summary["pass_rate"][label]["criteria"]
        sm = cr["smallest_margin"]
        assert sm["sample"] == mine[j]["sample"] and sm["unit"] == mine[j]["unit"]
        assert sm["margin"] == pytest.approx(by_hand[j], rel=1e-12)
        assert sm["margin_rel"] == pytest.approx(by_hand[j] / 0.004, rel=1e-12)
        assert sm["passed"] is bool(by_hand[j] >= 0)
    from ftc.commands.campaign import print_table

    capsys.readouterr()
    print_table(res.summary)
    printed = capsys.readouterr().out
    sm = res.summary["pass_rate"]["paper"]["criteria"][0]["smallest_margin"]
    line = (
        f"smallest margin [paper] track_rms.theta_l <= 0.004: {sm['margin']:+.4g} "
        f"({100 * sm['margin_rel']:+.1f} %) in sample {sm['sample']}"
    )
    assert line in printed
