"""The HTML reports of ``ftc validate`` and ``ftc campaign``, loaded in a real browser.

Real runs throughout (1 s scenarios, a 4-sample campaign). The pages are checked three
ways: as text (self-contained: every image a ``data:`` URI, every link a file beside the
page, no script), against independent numbers (each margin recomputed here from the
value and threshold report.json holds; each pass-rate interval from scipy's beta
quantiles), and rendered in headless Chromium (the ``browser_context`` fixture of
``tests/conftest.py``): no console error, the sections and rows present, every image
decoded (``naturalWidth > 0``), a hostile description shown as text and never run, a
screenshot that is not blank.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.stats import beta

from ftc.cli import main
from ftc.io.html import render_validation
from ftc.io.html.margins import criterion_margins

REPO = Path(__file__).resolve().parents[1]

#: Text that would run if a page did not escape it (and sets a flag the test reads).
HOSTILE = (
    '<script>window.__pwned = 1</script><img src=x onerror="window.__pwned = 2">'
    "</td></table><b>bold & 'quoted'</b>"
)

SCENARIO = """\
name = "{name}"
description = '''{description}'''
duration = 1.0
dt = 0.001
seed = {seed}

[controller]
gains = "{gains}"

[metrics]
window_start = 0.2

[[criteria]]
metric = "track_rms.theta_l"
max = 1.0
note = '''{description}'''

[[criteria]]
metric = "track_rms.theta_l"
min = 1.0
"""

CAMPAIGN = """\
name = "tinyhtml"
description = '''{description}'''
samples = 4
seed = 5
batch_size = 4
gains = ["paper"]

[base]
duration = 1.0
seed = 1
[base.metrics]
window_start = 0.3

[[parameters]]
name = "k"
kind = "uniform"
low = 0.8
high = 1.2

[[criteria]]
metric = "track_rms.theta_l"
max = 0.0025

[record]
worst = 1
"""


class _Collect(HTMLParser):
    """Every start tag with its attributes, and the page's text."""

    def __init__(self) -> None:
        super().__init__()
        self.tags: list[tuple[str, dict[str, str | None]]] = []
        self.text: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append((tag, dict(attrs)))

    def handle_data(self, data: str) -> None:
        self.text.append(data)


def parse(html: str) -> _Collect:
    p = _Collect()
    p.feed(html)
    return p


@pytest.fixture(scope="module")
def validated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``ftc validate`` of two 1 s scenarios (one named so that the figures are drawn),
    with a hostile description and note; the output directory."""
    d = tmp_path_factory.mktemp("validate")
    files = []
    for name, gains, seed in (("c_fault_ftc_design", "design", 3), ("other_run", "paper", 4)):
        p = d / f"{name}.toml"
        p.write_text(SCENARIO.format(name=name, description=HOSTILE, gains=gains, seed=seed))
        files.append(str(p))
    out = d / "out"
    assert main(["validate", *files, "--out", str(out)]) == 1  # the min = 1.0 criteria fail
    return out


@pytest.fixture(scope="module")
def campaigned(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A 4-sample campaign with GITHUB_STEP_SUMMARY set: its directory and the summary."""
    d = tmp_path_factory.mktemp("campaign")
    f = d / "tinyhtml.toml"
    f.write_text(CAMPAIGN.format(description=HOSTILE))
    step = d / "step_summary.md"
    step.write_text("earlier step\n")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("GITHUB_STEP_SUMMARY", str(step))
        code = main(["campaign", str(f), "--out", str(d / "out"), "--workers", "1"])
    assert code in (0, 1)
    return d / "out", step


def clopper_pearson_reference(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """The exact interval from scipy's beta quantiles (the textbook formula)."""
    a = 1 - confidence
    lo = 0.0 if k == 0 else float(beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi


# ------------------------------------------------------------------------------------
# margins without a browser
# ------------------------------------------------------------------------------------


def test_margins_computed_when_the_report_has_none() -> None:
    up = {"criterion": "x <= 0.05", "value": 0.02, "threshold": 0.05, "passed": True}
    m, mr = criterion_margins(up)
    assert m == pytest.approx(0.03) and mr == pytest.approx(0.6)
    low = {"criterion": "x >= 3 x x[a]", "value": 0.01, "threshold": 0.04, "passed": False}
    m, mr = criterion_margins(low)
    assert m == pytest.approx(-0.03) and mr == pytest.approx(-0.75)
    assert criterion_margins({"criterion": "x <= 1", "value": None, "threshold": 1.0}) == (
        -math.inf,
        -math.inf,
    )
    assert criterion_margins({"criterion": "x <= 0", "value": 0.0, "threshold": 0.0}) == (0, 0)
    # written by the report: used as they are; a null is the verdict's infinity
    assert criterion_margins({"margin": 0.5, "margin_rel": 0.25, "passed": True}) == (0.5, 0.25)
    assert criterion_margins({"margin": None, "margin_rel": None, "passed": False}) == (
        -math.inf,
        -math.inf,
    )


def test_user_strings_are_escaped_in_the_markup() -> None:
    report = {
        "passed": False,
        "runs": [
            {
                "name": "r<script>",
                "description": HOSTILE,
                "criteria": [
                    {"criterion": HOSTILE, "value": 1.0, "threshold": 2.0, "passed": True,
                     "note": HOSTILE},
                ],
                "diverged": False,
                "files": {"recording": "a<b>.rrd"},
            }
        ],
    }  # fmt: skip
    html = render_validation(Path("/nonexistent"), report, {"command": HOSTILE, "git": None})
    p = parse(html)
    assert not [t for t, _ in p.tags if t in ("script", "b")]
    assert [a.get("src") for t, a in p.tags if t == "img"] == []
    text = "".join(p.text)
    assert text.count(HOSTILE) >= 4  # description, criterion, note, command line
    assert "r<script>" in text and "rerun a<b>.rrd" in text


# ------------------------------------------------------------------------------------
# ftc validate
# ------------------------------------------------------------------------------------


def test_validate_writes_a_self_contained_page(validated: Path) -> None:
    out = validated
    report = json.loads((out / "report.json").read_text())
    html = (out / "report.html").read_text(encoding="utf-8")
    p = parse(html)
    tags = [t for t, _ in p.tags]
    assert "script" not in tags and "link" not in tags and "iframe" not in tags
    srcs = [a.get("src") or "" for t, a in p.tags if t == "img"]
    assert len(srcs) == len(report["figures"]) == 6
    assert all(s.startswith("data:image/png;base64,") for s in srcs)
    hrefs = [a.get("href") or "" for t, a in p.tags if t == "a"]
    local = [h for h in hrefs if not h.startswith("#")]
    assert local and not [h for h in local if ":" in h]  # no scheme: nothing remote
    assert all((out / h).is_file() for h in local)
    rrd = {f for r in report["runs"] for f in r["files"].values() if f.endswith(".rrd")}
    assert rrd == {"c_fault_ftc_design.rrd", "other_run.rrd"} and rrd <= set(local)
    assert "url(" not in html  # the style sheet fetches nothing either
    manifest = json.loads((out / ".ftc-outputs.json").read_text())
    assert "report.html" in manifest["files"]
    assert not list(out.glob(".*.tmp"))  # written atomically, nothing left behind


def test_validate_page_in_the_browser(validated: Path, browser_context: Any) -> None:
    out = validated
    report = json.loads((out / "report.json").read_text())
    page = open_page(browser_context, out / "report.html")

    for ident in ("verdicts", "runs", "figures", "certificate", "mismatch", "recordings",
                  "provenance"):  # fmt: skip
        assert page.locator(f"section#{ident}").count() == 1, ident
    assert page.title() == "ftc validate: FAIL"

    # one verdict row per criterion, the margins those of value and threshold
    rows = page.locator("table.verdicts tbody tr")
    crits = [(r["name"], c) for r in report["runs"] for c in r["criteria"]]
    assert rows.count() == len(crits) == 4
    for i, (name, c) in enumerate(crits):
        cells = rows.nth(i).locator("td").all_inner_texts()
        assert cells[0] == name and cells[1] == c["criterion"]
        up = "<=" in c["criterion"]
        expected = c["threshold"] - c["value"] if up else c["value"] - c["threshold"]
        assert float(cells[4]) == pytest.approx(expected, rel=1e-3)
        assert float(cells[5].rstrip(" %")) == pytest.approx(
            100 * expected / abs(c["threshold"]), abs=0.06
        )
        assert cells[6] == ("PASS" if c["passed"] else "FAIL")
        assert (expected >= 0) == c["passed"]

    # every figure decoded by the browser
    sizes = page.evaluate(
        "Array.from(document.images).map(i => [i.complete, i.naturalWidth, i.naturalHeight])"
    )
    assert len(sizes) == len(report["figures"])
    assert all(ok and w > 0 and h > 0 for ok, w, h in sizes)

    # the hostile description and note: shown as text, never run
    assert page.evaluate("window.__pwned") is None
    assert page.locator("script").count() == 0
    assert HOSTILE in page.locator("section#runs").inner_text()
    assert HOSTILE in page.locator("table.verdicts").inner_text()

    # the recordings with the viewer's version, the provenance
    rec = page.locator("table.recordings").inner_text()
    assert "rerun c_fault_ftc_design.rrd" in rec and report["viewer"] in rec
    prov = page.locator("section#provenance").inner_text()
    assert "ftc validate" in prov and "--out" in prov  # the command line
    assert report["versions"]["mujoco"] in prov
    head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True,
                          text=True, check=False).stdout.strip()  # fmt: skip
    if head:  # a git checkout (CI's clone is one): its commit is on the page
        assert head in prov

    shot = out.parent / "validate-report.png"
    page.screenshot(path=str(shot), full_page=True)
    page.close()
    assert_not_blank(shot)


def open_page(browser_context: Any, path: Path) -> Any:
    """Load a page from its file URL; fail on any console error or warning, or page error
    (a blocked fetch, a script error)."""
    page = browser_context.new_page()
    messages: list[str] = []
    page.on("console", lambda m: messages.append(f"{m.type}: {m.text}"))
    page.on("pageerror", lambda e: messages.append(f"pageerror: {e}"))
    page.goto(path.as_uri(), wait_until="load")
    assert [m for m in messages if m.startswith(("error", "warning", "pageerror"))] == []
    return page


def assert_not_blank(png: Path) -> None:
    """A screenshot shows a page: many colours, dark text on a light ground."""
    from PIL import Image

    img = np.asarray(Image.open(png).convert("RGB"), dtype=float)
    assert img.shape[0] > 900 and img.shape[1] >= 1000
    grey = img.mean(axis=2)
    assert grey.std() > 10  # not one flat colour
    assert (grey < 100).mean() > 0.002 and (grey > 200).mean() > 0.5  # text on white
    assert len(np.unique(img.reshape(-1, 3)[::97], axis=0)) > 50  # figures, badges, text


# ------------------------------------------------------------------------------------
# ftc campaign
# ------------------------------------------------------------------------------------


def test_campaign_page_in_the_browser(campaigned: tuple[Path, Path], browser_context: Any) -> None:
    out, _ = campaigned
    s = json.loads((out / "summary.json").read_text())
    rows = [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()]
    n, k = len(rows), sum(bool(r["passed"]) for r in rows)
    assert (n, k) == (s["pass_rate"]["paper"]["runs"], s["pass_rate"]["paper"]["passed"])
    assert 0 < k < n  # the threshold splits the samples: an interval strictly inside (0, 1)

    page = open_page(browser_context, out / "report.html")
    for ident in ("pass-rates", "metrics", "sensitivity", "worst", "parameters", "provenance"):
        assert page.locator(f"section#{ident}").count() == 1, ident

    # the pass rate and its interval, against scipy's beta quantiles
    first = page.locator("table.pass-rates tbody tr").first.locator("td").all_inner_texts()
    assert first[:4] == ["paper", "all criteria", str(n), str(k)]
    assert float(first[4].rstrip(" %")) == pytest.approx(100 * k / n, abs=0.05)
    lo, hi = (float(x) for x in re.findall(r"([\d.]+) %", first[5]))
    ref_lo, ref_hi = clopper_pearson_reference(k, n)
    assert lo == pytest.approx(100 * ref_lo, abs=0.05)
    assert hi == pytest.approx(100 * ref_hi, abs=0.05)

    # the sensitivity plot decoded, the worst case linked with its recording
    sizes = page.evaluate("Array.from(document.images).map(i => [i.complete, i.naturalWidth])")
    assert len(sizes) == len(s["plots"]) == 1 and all(ok and w > 0 for ok, w in sizes)
    worst = s["worst"]["paper"][0]
    wrow = page.locator("table.worst tbody tr").first.locator("td").all_inner_texts()
    assert wrow[:2] == ["paper", str(worst["sample"])]
    assert float(wrow[2]) == pytest.approx(worst["value"], rel=1e-3)
    rec = s["recorded"][0]["recording"]
    assert (out / rec).is_file()
    link = page.locator(f'table.recordings a[href="{rec}"]')
    assert link.count() == 1 and f"rerun {rec}" in page.locator("table.recordings").inner_text()

    assert page.evaluate("window.__pwned") is None and page.locator("script").count() == 0
    assert HOSTILE in page.locator("header").inner_text()
    shot = out.parent / "campaign-report.png"
    page.screenshot(path=str(shot), full_page=True)
    page.close()
    assert_not_blank(shot)

    manifest = json.loads((out / ".ftc-outputs.json").read_text())
    assert "report.html" in manifest["files"]


def test_campaign_appends_its_markdown_summary(campaigned: tuple[Path, Path]) -> None:
    out, step = campaigned
    s = json.loads((out / "summary.json").read_text())
    pr = s["pass_rate"]["paper"]
    n, k = pr["runs"], pr["passed"]
    text = step.read_text()
    assert text.startswith("earlier step\n")  # appended, not replaced
    verdict = "PASS" if s["passed"] else "FAIL"
    assert f"### ftc campaign tinyhtml: {verdict}" in text
    lo, hi = clopper_pearson_reference(k, n)
    rate = f"{100 * k / n:.1f} % ({100 * lo:.1f}-{100 * hi:.1f} %)"
    row = [ln for ln in text.splitlines() if ln.startswith("| paper | all |")]
    assert len(row) == 1 and f"| {k} of {n} | {rate} |" in row[0]
    worst = s["worst"]["paper"][0]
    wrow = [ln for ln in text.splitlines() if ln.startswith(f"| paper | {worst['sample']} |")]
    assert len(wrow) == 1 and f"`{s['recorded'][0]['recording']}`" in wrow[0]


def test_campaign_summary_criteria_are_code_spans_as_written() -> None:
    """With several criteria each gets a row whose criterion is a code span showing its
    operator as written: an HTML entity inside a code span is shown literally (``&lt;=``)."""
    from ftc.campaign.markdown import markdown_summary

    crits = [{"criterion": "track_rms.theta_l <= 0.0025", "passed": 3},
             {"criterion": "fault_est_rms_rel >= 0.1", "passed": 4}]  # fmt: skip
    rate = {"runs": 4, "passed": 3, "diverged": 0, "criteria": crits}
    s = {"campaign": "x", "passed": False, "samples": 4, "gains": ["g"], "runs": 4,
         "pass_rate": {"g": rate}}  # fmt: skip
    text = markdown_summary(s)
    assert "| g | `track_rms.theta_l <= 0.0025` | 3 of 4 |" in text
    assert "| g | `fault_est_rms_rel >= 0.1` | 4 of 4 |" in text
    assert "&lt;" not in text and "&gt;" not in text


def test_campaign_summary_unwritable_is_a_warning(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from ftc.campaign.markdown import markdown_summary
    from ftc.io.step_summary import append_step_summary

    monkeypatch.setenv("GITHUB_STEP_SUMMARY", str(tmp_path / "missing" / "s.md"))
    s = {"campaign": "x", "passed": True, "samples": 1, "gains": ["g"], "runs": 1,
         "pass_rate": {"g": {"runs": 1, "passed": 1, "diverged": 0, "criteria": []}}}  # fmt: skip
    with pytest.warns(Warning, match="GITHUB_STEP_SUMMARY=.*not written"):
        assert append_step_summary(markdown_summary(s)) is None


def test_the_browser_check_sees_a_fetch_and_a_script(tmp_path: Path, browser_context: Any) -> None:
    """The console check is not vacuous: a page of the same frame that tried to fetch an
    image and run a script fails it (the page's security policy blocks both and says so)."""
    from ftc.io.html.page import page as make_page

    body = '<img src="http://example.invalid/x.png"><script>window.__ran = 1</script>'
    bad = tmp_path / "bad.html"
    bad.write_text(make_page("bad", "<h1>bad</h1>", [("a", "A", body)]))
    with pytest.raises(AssertionError, match="Content Security Policy"):
        open_page(browser_context, bad)
