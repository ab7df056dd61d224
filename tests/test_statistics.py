"""Statistical verdicts of a campaign: Clopper-Pearson intervals, the lower-bound rule, CVaR.

The intervals are checked against scipy's beta quantiles (``scipy.stats.beta.ppf``, the
definition of the exact interval), against ``scipy.stats.binomtest`` and against published
values; their coverage is computed exactly from the binomial distribution. The summary is
built from synthetic rows (no simulation): diverged and failed runs are the worst case of
every CVaR, a completed run with an undefined metric is left out, and the direction of a
metric follows its criterion.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import beta, binom, binomtest

from ftc.campaign.statistics import (
    attainable,
    clopper_pearson,
    cvar,
    format_rate,
    meets,
    tail_size,
)
from ftc.campaign.summary import build_summary, required_notes
from ftc.config.campaign import parse_campaign

# --------------------------------------------------------------------------------------
# Clopper-Pearson
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("confidence", [0.95, 0.9, 0.99])
def test_clopper_pearson_equals_the_beta_quantiles(confidence: float) -> None:
    a = 1.0 - confidence
    for n in (1, 2, 3, 7, 12, 24, 50, 128, 256, 1000):
        for k in sorted({0, 1, 2, n // 3, n // 2, n - 2, n - 1, n} & set(range(n + 1))):
            lo, hi = clopper_pearson(k, n, confidence)
            ref_lo = 0.0 if k == 0 else beta.ppf(a / 2, k, n - k + 1)
            ref_hi = 1.0 if k == n else beta.ppf(1 - a / 2, k + 1, n - k)
            assert lo == pytest.approx(ref_lo, rel=1e-12, abs=1e-15), (k, n)
            assert hi == pytest.approx(ref_hi, rel=1e-12, abs=1e-15), (k, n)
            assert 0.0 <= lo <= k / n <= hi <= 1.0


def test_clopper_pearson_equals_binomtest_exact() -> None:
    for k, n in [(0, 5), (3, 5), (5, 5), (7, 128), (120, 128), (999, 1000)]:
        ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="exact")
        assert clopper_pearson(k, n) == pytest.approx((ci.low, ci.high), rel=1e-10, abs=1e-15)


def test_published_values() -> None:
    # the example: 120 of 128
    lo, hi = clopper_pearson(120, 128)
    assert (round(100 * lo, 1), round(100 * hi, 1)) == (88.1, 97.3)
    assert format_rate(120, 128) == "93.8 % (88.1-97.3 %)"
    # 0 of n and n of n: each bound is (a/2)^(1/n) away from its end (a = 0.05)
    for n in (1, 10, 30, 128):
        assert clopper_pearson(0, n) == (0.0, pytest.approx(1 - 0.025 ** (1 / n), rel=1e-12))
        assert clopper_pearson(n, n) == (pytest.approx(0.025 ** (1 / n), rel=1e-12), 1.0)
    # tabulated exact 95 % intervals (n = 10)
    assert clopper_pearson(0, 10) == pytest.approx((0.0, 0.3085), abs=5e-5)
    assert clopper_pearson(1, 10) == pytest.approx((0.0025, 0.4450), abs=5e-5)
    assert clopper_pearson(5, 10) == pytest.approx((0.1871, 0.8129), abs=5e-5)
    assert clopper_pearson(10, 10) == pytest.approx((0.6915, 1.0), abs=5e-5)
    assert clopper_pearson(0, 0) == (0.0, 1.0)  # no trials: nothing is known
    assert format_rate(0, 0) == "- (no runs)"
    assert format_rate(12, 12) == "100.0 % (73.5-100.0 %)"


def test_coverage_is_at_least_the_confidence() -> None:
    """Exact coverage P(lo <= p <= hi) over the binomial distribution of k."""
    for n in (5, 24, 128):
        bounds = np.array([clopper_pearson(k, n) for k in range(n + 1)])
        for p in np.linspace(0.005, 0.995, 67):
            inside = (bounds[:, 0] <= p) & (p <= bounds[:, 1])
            assert binom.pmf(np.arange(n + 1), n, p)[inside].sum() >= 0.95 - 1e-12, (n, p)


def test_bad_arguments_are_refused() -> None:
    for k, n, conf in [(-1, 5, 0.95), (6, 5, 0.95), (1, 5, 1.0), (1, 5, 0.0), (1.5, 5, 0.95)]:
        with pytest.raises(ValueError):
            clopper_pearson(k, n, conf)  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        tail_size(10, 0.0)


def test_required_rate_is_judged_on_the_lower_bound() -> None:
    assert 120 / 128 >= 0.9 and not meets(120, 128, 0.9)  # 88.1 % < 90 %: not met
    assert meets(120, 128, 0.88) and not meets(120, 128, 0.881)
    assert not meets(0, 0, 0.0)  # no runs meet nothing
    assert meets(0, 5, 0.0)
    for n in (1, 128, 10_000):
        assert not meets(n, n, 1.0)  # 100 % can never be shown
        assert meets(n, n, attainable(n)) and attainable(n) == clopper_pearson(n, n)[0]
    assert not meets(35, 35, 0.9) and meets(36, 36, 0.9)  # 90 % needs 36 runs
    assert attainable(0) == 0.0


# --------------------------------------------------------------------------------------
# CVaR
# --------------------------------------------------------------------------------------


def test_tail_size() -> None:
    assert [tail_size(n) for n in (0, 1, 5, 10, 11, 12, 24, 128, 130)] == [
        0, 1, 1, 1, 2, 2, 3, 13, 13,
    ]  # fmt: skip
    assert tail_size(10, 1.0) == 10 and tail_size(3, 0.5) == 2
    for n in range(1, 400):  # no round-off step: ceil in exact arithmetic
        assert tail_size(n) == max(1, -(-n // 10))


def test_cvar_is_the_mean_of_the_worst_tail() -> None:
    v = np.arange(1.0, 129.0)  # 1 .. 128
    assert cvar(v) == pytest.approx(np.mean(v[-13:]))  # the 13 highest
    assert cvar(v, higher_is_worse=False) == pytest.approx(np.mean(v[:13]))  # the 13 lowest
    assert cvar(np.random.default_rng(0).permutation(v)) == cvar(v)  # order-free
    assert cvar([3.0, 1.0, 2.0]) == 3.0  # small n: at least the worst one
    assert cvar([3.0, 1.0, 2.0], higher_is_worse=False) == 1.0
    assert cvar(v, worst_fraction=1.0) == pytest.approx(v.mean())
    assert math.isnan(cvar([]))
    # a run without a value (diverged) is the worst case: it is in every tail
    with_div = [*v, math.nan]
    assert cvar(with_div) == math.inf
    assert cvar(with_div, higher_is_worse=False) == -math.inf
    assert cvar([1.0, math.inf]) == math.inf  # an infinite value is a value


# --------------------------------------------------------------------------------------
# The summary
# --------------------------------------------------------------------------------------

CAMPAIGN = {
    "name": "synthetic",
    "samples": 20,
    "seed": 1,
    "gains": ["paper"],
    "required_pass_rate": 0.6,
    "base": {"duration": 1.0, "metrics": {"window_start": 0.3}},
    "parameters": [{"name": "k", "kind": "uniform", "low": 0.9, "high": 1.1}],
    "criteria": [
        {"metric": "track_rms.theta_l", "max": 0.01},
        {"metric": "effort_rms", "min": 0.1},
    ],
    "summary": {"metrics": ["track_rms.theta_l", "effort_rms", "fault_est_rms_rel"]},
}


def synthetic_rows(out: Path) -> list[dict]:
    """20 runs: 0-1 diverged, 2 an error row, 3-19 complete; track 0.001 * (s + 1), effort
    0.05 * s, fault_est_rms_rel undefined (no fault) on the odd samples (9 of 3 .. 19)."""
    out.mkdir()
    rows = []
    for s in range(20):
        bad = s < 3
        track = None if bad else 0.001 * (s + 1)
        effort = None if bad else 0.05 * s
        rel = None if bad or s % 2 else 0.01 * s
        crit = [
            {"criterion": "track_rms.theta_l <= 0.01", "passed": bool(track and track <= 0.01)},
            {"criterion": "effort_rms >= 0.1", "passed": bool(effort and effort >= 0.1)},
        ]  # fmt: skip
        rows.append({
            "unit": s, "batch": 0, "sample": s, "gains": "paper", "seed": 0, "family": None,
            "factors": {"k": 1.0}, "plant": {"k": 1.0},
            "metrics": {"track_rms.theta_l": track, "effort_rms": effort,
                        "fault_est_rms_rel": rel},
            "criteria": crit, "passed": all(c["passed"] for c in crit),
            "diverged": s < 2, "diverged_at": 0.5 if s < 2 else None,
            "error": "engine raised" if s == 2 else None,
        })  # fmt: skip
    (out / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return rows


def test_summary_has_intervals_verdict_on_the_lower_bound_and_cvar(tmp_path: Path) -> None:
    rows = synthetic_rows(tmp_path / "out")
    camp = parse_campaign(CAMPAIGN, source=str(tmp_path / "synthetic.toml"))
    s, _ = build_summary(camp, tmp_path / "out")
    assert s["verdict"] == {"interval": "clopper-pearson", "confidence": 0.95,
                            "required_on": "lower", "cvar_worst_fraction": 0.1}  # fmt: skip
    pr = s["pass_rate"]["paper"]
    npass = sum(r["passed"] for r in rows)
    assert npass == 7 and pr["passed"] == npass and pr["runs"] == 20  # samples 3 .. 9
    assert (pr["lower"], pr["upper"]) == clopper_pearson(npass, 20)
    assert pr["rate"] == 0.35 and pr["attainable"] == attainable(20)
    for i, cr in enumerate(pr["criteria"]):
        k = sum(r["criteria"][i]["passed"] for r in rows)
        assert cr["passed"] == k and (cr["lower"], cr["upper"]) == clopper_pearson(k, 20)
    assert pr["required"] == 0.6 and pr["met"] is False and s["passed"] is False

    m = s["metrics"]["paper"]
    # criterion max: higher is worse; the 3 diverged or failed runs are in the tail
    track = m["track_rms.theta_l"]["cvar"]
    assert track == {"value": math.inf, "worse": "higher", "runs": 20, "tail": 2, "diverged": 3}
    # criterion min: lower is worse, the same runs count as the worst case
    assert m["effort_rms"]["cvar"]["worse"] == "lower"
    assert m["effort_rms"]["cvar"]["value"] == -math.inf
    # no criterion: higher is worse; the completed runs without a value are left out
    rel = m["fault_est_rms_rel"]["cvar"]
    assert (rel["worse"], rel["runs"], rel["tail"], rel["diverged"]) == ("higher", 11, 2, 3)
    assert m["fault_est_rms_rel"]["nan"] == 3 + 9  # the existing statistic counts both


def test_cvar_of_the_completed_runs_and_a_required_rate_met(tmp_path: Path) -> None:
    rows = synthetic_rows(tmp_path / "out")
    keep = [r for r in rows if r["sample"] >= 3]  # only the completed runs
    (tmp_path / "out" / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in keep))
    camp = parse_campaign({**CAMPAIGN, "required_pass_rate": 0.15},
                          source=str(tmp_path / "synthetic.toml"))  # fmt: skip
    s, _ = build_summary(camp, tmp_path / "out")
    m = s["metrics"]["paper"]
    track = [0.001 * (i + 1) for i in range(3, 20)]  # 17 runs: the 2 highest
    assert m["track_rms.theta_l"]["cvar"]["value"] == pytest.approx(np.mean(track[-2:]))
    assert m["effort_rms"]["cvar"]["value"] == pytest.approx(np.mean([0.15, 0.2]))  # lowest 2
    pr = s["pass_rate"]["paper"]
    assert pr["lower"] == clopper_pearson(7, 17)[0] and pr["lower"] >= 0.15
    assert pr["met"] is True and s["passed"] is True


def test_an_unattainable_requirement_is_warned_about(tmp_path: Path) -> None:
    camp = parse_campaign({**CAMPAIGN, "required_pass_rate": 0.9},
                          source=str(tmp_path / "synthetic.toml"))  # fmt: skip
    (note,) = required_notes(camp)
    assert note.startswith("warning: campaign synthetic: required_pass_rate.paper = 90 %")
    assert "cannot be met on 20 runs" in note and "20 of 20 passing give 83.2 %" in note
    camp = parse_campaign({**CAMPAIGN, "samples": 36, "required_pass_rate": 0.9},
                          source=str(tmp_path / "synthetic.toml"))  # fmt: skip
    assert required_notes(camp) == []
