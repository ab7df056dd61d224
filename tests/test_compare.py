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


def test_a_new_metric_is_an_addition_a_lost_one_moves(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    more = json.loads(json.dumps(BASE))
    more["runs"][0]["metrics"]["track_max.theta_l"] = 0.01
    a, b = write(tmp_path, "a.json", more), write(tmp_path, "b.json", BASE)
    code, out, _ = run(capsys, str(a), str(b))
    assert code == 0
    assert "new      a: track_max.theta_l (not in the baseline)" in out
    assert "SAME: 5 metrics of 2 run(s)" in out and "1 new metric(s), additions" in out
    code, out, _ = run(capsys, str(b), str(a))  # the other way round: a metric was lost
    assert code == 1 and "missing  a: track_max.theta_l (in the baseline only)" in out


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


# --------------------------------------------------------------------------------------
# Trajectories: the Parquet tables beside the reports
# --------------------------------------------------------------------------------------

SCENARIO = """\
name = "a"
duration = 2.0
dt = 0.001
seed = 2
[controller]
gains = "paper"
[[fault]]
type = "step"
start = 0.5
value = 0.02
[metrics]
window_start = 0.2
"""


@pytest.fixture(scope="module")
def validated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One 2 s run validated once: its report.json and a.parquet (2000 rows)."""
    d = tmp_path_factory.mktemp("validated")
    (d / "a.toml").write_text(SCENARIO)
    out = d / "out"
    argv = ["validate", str(d / "a.toml"), "--out", str(out), "--no-figures",
            "--no-recordings", "--quiet"]  # fmt: skip
    assert main(argv) == 0
    return out


def copy_of(src: Path, dst: Path) -> Path:
    """report.json and the tables of ``src`` copied into ``dst`` (not what ftc owns)."""
    dst.mkdir()
    for name in ("report.json", "a.parquet"):
        (dst / name).write_bytes((src / name).read_bytes())
    return dst


def test_identical_runs_report_nothing(
    tmp_path: Path, validated: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    other = copy_of(validated, tmp_path / "b")
    code, out, _ = run(capsys, str(validated / "report.json"), str(other / "report.json"))
    assert code == 0
    assert out.splitlines()[-1].startswith("SAME: ") and "1 trajectory table(s) agree" in out
    assert "column" not in out and "table " not in out and "skipped" not in out


def test_one_column_that_differs_is_named_with_its_time(
    tmp_path: Path, validated: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """u_f raised by 1e-6 V from row 1000 (t = 1 s) on, written with pyarrow: exactly that
    column of that run, max difference 1e-6, first at t = 1 s, 1000 of 2000 rows."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ftc.io.compare import compare_trajectories, load_report

    other = copy_of(validated, tmp_path / "b")
    table = pq.read_table(other / "a.parquet")
    u_f = table.column("u_f").to_numpy().copy()
    t = table.column("t").to_numpy()
    u_f[1000:] += 1e-6
    i = table.column_names.index("u_f")
    pq.write_table(table.set_column(i, "u_f", pa.array(u_f)), other / "a.parquet")

    rep, base = validated / "report.json", other / "report.json"
    c = compare_trajectories(load_report(rep), load_report(base), validated, other)
    (m,) = c.columns
    assert (m.run, m.column, m.beyond, m.rows) == ("a", "u_f", 1000, 2000)
    assert m.first_t == t[1000] == 1.0
    assert m.max_abs == pytest.approx(1e-6, rel=1e-9)

    code, out, _ = run(capsys, str(rep), str(base))
    assert code == 1
    assert "column   a: u_f max |diff| 1e-06, first beyond the tolerance at t = 1 s " in out
    assert "(1000 of 2000 rows)" in out
    assert "MOVED: 0 of" in out and "1 of 1 trajectory table(s)" in out
    assert run(capsys, str(rep), str(base), "--atol", "2e-6")[0] == 0  # within tolerance
    assert run(capsys, str(rep), str(base), "--no-trajectories")[0] == 0  # metrics agree


def test_missing_short_and_broken_tables(
    tmp_path: Path, validated: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import pyarrow.parquet as pq

    rep = str(validated / "report.json")
    alone = tmp_path / "alone"
    alone.mkdir()
    (alone / "report.json").write_bytes((validated / "report.json").read_bytes())
    code, out, _ = run(capsys, rep, str(alone / "report.json"))
    assert code == 0  # a report that travelled without its tables: metrics only
    assert "skipped  a: trajectory not compared (no a.parquet beside the baseline)" in out

    short = copy_of(validated, tmp_path / "short")
    pq.write_table(pq.read_table(short / "a.parquet").slice(0, 1500), short / "a.parquet")
    code, out, _ = run(capsys, rep, str(short / "report.json"))
    assert code == 1 and "table    a: 2000 rows, the baseline 1500" in out
    assert "column" not in out  # the common 1500 rows agree

    broken = copy_of(validated, tmp_path / "broken")
    (broken / "a.parquet").write_bytes(b"PAR1 not a table")
    code, out, err = run(capsys, rep, str(broken / "report.json"))
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "a.parquet is not a trajectory table" in err


def test_column_difference_by_hand() -> None:
    from ftc.io.compare import column_difference

    nan, inf = float("nan"), float("inf")
    a = [1.0, 2.0, nan, nan, inf, inf, 1.0, 100.0]
    b = [1.0, 2.5, nan, 0.0, inf, -inf, inf, 101.0]
    diff, beyond = column_difference(a, b, rtol=0.01, atol=0.1)
    # |2 - 2.5| = 0.5 > 0.1 + 0.025; NaN = NaN; NaN vs 0 and the infinities that differ:
    # inf; 100 vs 101: 1 <= 0.1 + 1.01
    assert diff.tolist() == [0.0, 0.5, 0.0, inf, 0.0, inf, inf, 1.0]
    assert beyond.tolist() == [False, True, False, True, False, True, True, False]


def test_a_new_column_is_an_addition_a_lost_one_moves(
    tmp_path: Path, validated: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A column only in the report's table (a new trajectory column) is an addition, like a
    new metric; a column of the baseline missing from the report is a difference."""
    import pyarrow.parquet as pq

    rep = validated / "report.json"
    fewer = copy_of(validated, tmp_path / "fewer")
    pq.write_table(pq.read_table(fewer / "a.parquet").drop_columns(["u_f"]), fewer / "a.parquet")

    code, out, _ = run(capsys, str(rep), str(fewer / "report.json"))  # the baseline lacks u_f
    assert code == 0
    assert "new      a: table column u_f (not in the baseline)" in out
    assert out.splitlines()[-1].startswith("SAME: ") and "1 new table column(s)" in out

    code, out, _ = run(capsys, str(fewer / "report.json"), str(rep))  # the report lacks u_f
    assert code == 1 and "table    a: columns only in the baseline: u_f" in out
