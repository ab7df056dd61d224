"""With ``GITHUB_STEP_SUMMARY`` set, ``ftc validate`` appends its verdict table in Markdown;
a summary it cannot write is a warning and never changes the exit status."""

from __future__ import annotations

from pathlib import Path

import pytest

from ftc.cli import main

SCENARIO = """\
name = "{name}"
duration = 1.0
dt = 0.001
seed = 2

[controller]
gains = "paper"

[metrics]
window_start = 0.2

[[criteria]]
metric = "track_rms.theta_l"
max = {limit}
"""


def scenario(tmp_path: Path, name: str, limit: float) -> Path:
    p = tmp_path / f"{name}.toml"
    p.write_text(SCENARIO.format(name=name, limit=limit))
    return p


def test_the_verdict_table_is_appended_in_markdown(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    summary = tmp_path / "summary.md"
    summary.write_text("earlier step\n")
    monkeypatch.setenv("GITHUB_STEP_SUMMARY", str(summary))
    ok, bad = scenario(tmp_path, "ok", 1.0), scenario(tmp_path, "bad", 1e-12)
    code = main(["validate", str(ok), str(bad), "--out", str(tmp_path / "o"), "--no-figures",
                 "--no-recordings"])  # fmt: skip
    assert code == 1
    text = summary.read_text()
    assert text.startswith("earlier step\n")  # appended, not replaced
    assert "### ftc validate: FAIL" in text
    assert "| run | criterion | value | threshold | margin | rel. margin | verdict |" in text
    rows = [ln for ln in text.splitlines() if ln.startswith("| ok |") or ln.startswith("| bad |")]
    assert len(rows) == 2
    assert rows[0].endswith("| PASS |") and "`track_rms.theta_l <= 1`" in rows[0]
    assert rows[1].endswith("| **FAIL** |") and "| 1e-12 |" in rows[1]


def test_an_unwritable_summary_is_a_warning_not_a_verdict(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("GITHUB_STEP_SUMMARY", str(tmp_path / "missing-dir" / "summary.md"))
    ok = scenario(tmp_path, "ok", 1.0)
    args = ["validate", str(ok), "--out", str(tmp_path / "o"), "--no-figures", "--no-recordings"]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "ftc: warning: GITHUB_STEP_SUMMARY=" in err and "not written" in err
