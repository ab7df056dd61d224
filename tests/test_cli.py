"""The command line: ``ftc model`` output and bad input through ``ftc.cli.main``/the script.

Expected matrices are written out from Table 1 and (123) here, not taken from ftc.model.ts.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from paper_reference import TABLE_1

from ftc import __version__
from ftc.cli import main
from ftc.model.plant import DEFAULT_MJCF

FTC = Path(sys.executable).with_name("ftc")


def expected_vertex(p: dict[str, float], xi: float) -> tuple[np.ndarray, np.ndarray]:
    """A(xi), B of (123) with sin(x3) = xi x3, from a parameter mapping."""
    Jm, Jl, k = p["Jm"], p["Jl"], p["k"]
    A = np.array(
        [
            [0, 1, 0, 0],
            [-k / Jm, -p["Bv"] / Jm, k / Jm, 0],
            [0, 0, 0, 1],
            [k / Jl, 0, -k / Jl - xi * p["m"] * p["g"] * p["h"] / Jl, 0],
        ]
    )
    return A, np.array([[0], [p["Ktau"] / Jm], [0], [0]])


def run_json(capsys: pytest.CaptureFixture[str], *argv: str) -> dict:
    assert main(["model", "--json", *argv]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1  # one JSON object on one line
    return json.loads(out)


def test_json_payload_has_exactly_the_documented_shape(capsys: pytest.CaptureFixture[str]) -> None:
    data = run_json(capsys)
    assert list(data) == ["params", "premise", "vertices", "C"]
    assert data["params"] == TABLE_1
    assert list(data["premise"]) == ["lo", "hi"]
    assert data["premise"]["hi"] == 1.0
    assert data["premise"]["lo"] == pytest.approx(2 / math.pi, abs=1e-15)
    assert len(data["vertices"]) == 2
    for vertex, xi in zip(data["vertices"], (1.0, 2 / math.pi), strict=True):
        assert list(vertex) == ["A", "B", "R"]
        A, B = expected_vertex(TABLE_1, xi)
        np.testing.assert_allclose(vertex["A"], A, rtol=1e-14, atol=0)
        np.testing.assert_allclose(vertex["B"], B, rtol=1e-14, atol=0)
        assert vertex["R"] == [[0.02], [0.01], [0.02], [0.0]]
    assert data["C"] == np.eye(4).tolist()


def test_partial_outputs(capsys: pytest.CaptureFixture[str]) -> None:
    assert run_json(capsys, "--outputs", "partial")["C"] == np.eye(4)[:3].tolist()


def test_params_file_then_set_overrides(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "p.toml"
    path.write_text("[params]\nm = 0.2448\nk = 0.5\n")
    data = run_json(capsys, "--params", str(path), "--set", "k=0.09", "--set", "g = 9.80665")
    want = {**TABLE_1, "m": 0.2448, "k": 0.09, "g": 9.80665}
    assert data["params"] == want
    A, B = expected_vertex(want, 1.0)
    np.testing.assert_allclose(data["vertices"][0]["A"], A, rtol=1e-14, atol=0)
    np.testing.assert_allclose(data["vertices"][0]["B"], B, rtol=1e-14, atol=0)


def test_printed_matrices(capsys: pytest.CaptureFixture[str]) -> None:
    data = run_json(capsys, "--printed")
    assert data["vertices"][0]["A"][3] == [1.95, 0.0, -2.28, 0.0]
    assert data["vertices"][1]["A"][3] == [1.95, 0.0, -2.16, 0.0]
    assert data["vertices"][0]["A"][1] == [-48.6, -1.25, 48.6, 0.0]
    assert data["vertices"][1]["B"] == [[0.0], [21.6], [0.0], [0.0]]


def test_readable_summary(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["model"]) == 0
    out = capsys.readouterr().out
    for name, value in TABLE_1.items():
        assert re.search(rf"^  {name}\s+{value:g}\s", out, re.M), name
    assert "vertex 1 (xi = 1)" in out and "vertex 2 (xi = 0.63662)" in out
    # Open-loop eigenvalues of A_1 as given in the errata: -0.60 +/- 7.08j, -0.024 +/- 0.57j.
    line = next(s for s in out.splitlines() if "eigenvalues of A_1" in s)
    pairs = [tuple(map(float, m)) for m in re.findall(r"(-?[\d.]+) \+/- ([\d.]+)j", line)]
    assert len(pairs) == 2
    np.testing.assert_allclose(pairs, [(-0.60, 7.08), (-0.024, 0.57)], atol=0.005)
    # The MuJoCo plant was compiled from the same parameters and linearised at rest.
    check = re.search(r"differs from \(A_1, B_1\) above by at most (\S+)", out)
    assert check and float(check.group(1)) < 1e-9


BAD_TOML = {
    "unknown name": ("Jmm = 3.7e-3\n", "unknown parameter 'Jmm'"),
    "negative inertia": ("Jm = -3.7e-3\n", "parameter Jm=-0.0037 must be > 0"),
    "nan": ("[params]\nJl = nan\n", "parameter Jl=nan is not finite"),
    "malformed": ("Jm = = 1\n", "malformed TOML"),
    "string": ('k = "0.18"\n', "is not a number"),
}


def check_one_line_error(rc: int, out: str, err: str, fragment: str) -> None:
    assert rc != 0
    assert out == ""
    assert "Traceback" not in err
    assert err.count("\n") == 1 and err.startswith("ftc model: error: ")
    assert fragment in err


@pytest.mark.parametrize("case", list(BAD_TOML), ids=list(BAD_TOML))
def test_bad_params_file(tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str) -> None:
    text, fragment = BAD_TOML[case]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    for extra in ([], ["--json"]):
        rc = main(["model", "--params", str(path), *extra])
        cap = capsys.readouterr()
        check_one_line_error(rc, cap.out, cap.err, fragment)


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["--params", "no/such/params.toml"], "file not found: no/such/params.toml"),
        (["--mjcf", "no/such/model.xml"], "MJCF file not found: no/such/model.xml"),
        (["--set", "Jm"], "expected NAME=VALUE"),
        (["--set", "=1"], "expected NAME=VALUE"),
        (["--set", "Jm=abc"], "'abc' is not a number"),
        (["--set", "Jm=nan"], "parameter Jm=nan is not finite"),
        (["--set", "Jl=-1"], "parameter Jl=-1.0 must be > 0"),
        (["--set", "mass=1"], "unknown parameter 'mass'"),
        (["--set", "Jl=1e-5"], "must exceed m*h^2"),
        (["--printed", "--set", "m=1"], "--printed"),
    ],
)
def test_bad_arguments(capsys: pytest.CaptureFixture[str], argv: list[str], fragment: str) -> None:
    rc = main(["model", *argv])
    cap = capsys.readouterr()
    check_one_line_error(rc, cap.out, cap.err, fragment)


def test_invalid_and_incomplete_mjcf(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    broken = tmp_path / "broken.xml"
    broken.write_text("<mujoco><worldbody><body")
    rc = main(["model", "--mjcf", str(broken)])
    cap = capsys.readouterr()
    check_one_line_error(rc, cap.out, cap.err, "invalid MJCF")
    no_motor = tmp_path / "no_motor.xml"
    text = DEFAULT_MJCF.read_text()
    no_motor.write_text(re.sub(r"<actuator>.*</actuator>", "", text, flags=re.S))
    rc = main(["model", "--mjcf", str(no_motor)])
    cap = capsys.readouterr()
    check_one_line_error(rc, cap.out, cap.err, "'motor'")


def test_argparse_errors_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["model", "--outputs", "half"])
    assert exc.value.code == 2
    assert "invalid choice: 'half'" in capsys.readouterr().err


def test_no_command_prints_help_and_fails(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 2
    assert "model" in capsys.readouterr().out


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"ftc {__version__}"


def test_console_script(tmp_path: Path) -> None:
    """The installed ``ftc`` script: JSON on stdout, and a one-line error, exit 2."""
    ok = subprocess.run([FTC, "model", "--json"], capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["params"] == TABLE_1
    bad = tmp_path / "nan.toml"
    bad.write_text("Jm = nan\n")
    for argv in (["--params", str(bad)], ["--mjcf", str(tmp_path / "missing.xml")]):
        res = subprocess.run([FTC, "model", *argv], capture_output=True, text=True, timeout=60)
        assert res.returncode == 2
        check_one_line_error(res.returncode, res.stdout, res.stderr, "ftc model: error:")
