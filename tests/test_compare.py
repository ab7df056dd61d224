"""``ftc compare``: metrics and verdicts that moved between two reports, by tolerance.

The reports are written out here by hand (the shape of report.json, docs/scenarios.md), so
what moved is known without running anything.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ftc.cli import main


def report(**runs: dict) -> dict:
    return {"passed": True, "runs": [{"name": n, **r} for n, r in runs.items()]}


BASE = report(
    a={"metrics": {"track_rms.theta_l": 0.004079, "fault_max": 0.0, "x": None}, "passed": True},
    b={"metrics": {"track_rms.theta_l": 0.03421, "diverged": 0.0}, "passed": True},
)


def write(tmp_path: Path, name: str, data: dict) -> Path:
    p = tmp_path / name
    p.write_text(json.dumps(data))
    return p


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(["compare", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_a_report_equals_itself(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = write(tmp_path, "r.json", BASE)
    code, out, _ = run(capsys, str(p), str(p))
    assert code == 0 and "SAME: 5 metrics of 2 run(s)" in out


def test_a_moved_metric_is_named_and_tolerances_admit_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    moved = json.loads(json.dumps(BASE))
    moved["runs"][1]["metrics"]["track_rms.theta_l"] = 0.03421 * (1 + 1e-9)
    a, b = write(tmp_path, "a.json", moved), write(tmp_path, "b.json", BASE)
    code, out, _ = run(capsys, str(a), str(b))
    assert code == 1
    assert "moved    b: track_rms.theta_l 0.03421 ->" in out and "MOVED: 1 of 5" in out
    assert run(capsys, str(a), str(b), "--rtol", "2e-9")[0] == 0
    assert run(capsys, str(a), str(b), "--atol", "1e-10")[0] == 0
    assert run(capsys, str(a), str(b), "--rtol", "1e-10")[0] == 1


def test_verdicts_runs_and_metrics_on_one_side(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    other = report(
        a={"metrics": {"track_rms.theta_l": 0.004079, "fault_max": 0.0, "x": None, "new": 1.0},
           "passed": False},
        c={"metrics": {}, "passed": True},
    )  # fmt: skip
    a, b = write(tmp_path, "a.json", other), write(tmp_path, "b.json", BASE)
    code, out, _ = run(capsys, str(a), str(b))
    assert code == 1
    assert "verdict  a: passed True -> False" in out
    assert "missing  run b (in the baseline only)" in out
    assert "new      run c (not in the baseline)" in out
    assert "new      a: new (not in the baseline)" in out


@pytest.mark.parametrize(
    "content, flag",
    [("{}", ""), ("[1]", ""), ('{"runs": [{"name": 1}]}', ""), (None, ""), ("{}", "--rtol=-1")],
    ids=["no-runs", "not-object", "bad-run", "missing", "negative-tolerance"],
)
def test_bad_input_is_one_line_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: str | None, flag: str
) -> None:
    good = write(tmp_path, "good.json", BASE)
    bad = tmp_path / "bad.json"
    if content is not None:
        bad.write_text(content)
    args = [str(bad if not flag else good), str(good)] + ([flag] if flag else [])
    code, out, err = run(capsys, *args)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("ftc compare: error: "), err
