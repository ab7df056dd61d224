"""Errors by kind: each kind of failure has its own exit status, through the real CLI.

The table is :mod:`ftc.errors` (and README.md, "Exit codes"): 0 success, 1 a criterion
failed, 2 bad input, 3 infeasible or uncertified design, 4 the environment failed, 70 an
internal error (a bug), 130 interrupted. Every case runs ``ftc.cli.main`` or the installed
``ftc`` script on real inputs; the internal error and the interruption come from a
throwaway command module registered in the parser, whose ``run`` raises.
"""

from __future__ import annotations

import argparse
import logging
import os
import re
import socket
import subprocess
import sys
import textwrap
import types
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

import ftc
from ftc import cli, errors
from ftc.cli import main
from ftc.control.gains import paper_gains
from ftc.errors import (
    EXIT_BAD_INPUT,
    EXIT_CRITERIA_FAILED,
    EXIT_DESIGN,
    EXIT_INTERNAL,
    EXIT_INTERRUPTED,
    EXIT_OUTPUT,
    DesignError,
    FTCError,
    InputError,
    InternalError,
    OutputError,
)
from ftc.files.outdir import Owner, claim
from ftc.suite.batch import run_scenarios

FTC = Path(sys.executable).with_name("ftc")
README = Path(__file__).resolve().parents[1] / "README.md"

INTERNAL_LINE = "internal error (a bug in ftc; please report it with the traceback above)"

Register = Callable[[str, Callable[[argparse.Namespace], int]], None]


def one_line_error(err: str, command: str, fragment: str) -> None:
    """stderr is exactly one ``ftc <command>: error: ...`` line holding ``fragment``."""
    assert "Traceback" not in err, err
    assert err.count("\n") == 1 and err.startswith(f"ftc {command}: error: "), err
    assert fragment in err, err


def scenario(tmp_path: Path, extra: str = "") -> Path:
    """A short scenario with the printed gains (no design, no file to read)."""
    path = tmp_path / "s.toml"
    path.write_text(
        'name = "s"\nduration = 0.5\n[controller]\ngains = "paper"\n'
        f"[metrics]\nwindow_start = 0.1\n{extra}"
    )
    return path


def campaign(tmp_path: Path) -> Path:
    """A campaign of two short samples with the printed gains."""
    path = tmp_path / "c.toml"
    path.write_text(
        'name = "c"\nsamples = 2\nseed = 1\nbatch_size = 2\ngains = ["paper"]\n\n'
        "[base]\nduration = 0.3\nseed = 1\n[base.metrics]\nwindow_start = 0.1\n\n"
        '[[parameters]]\nname = "k"\nkind = "uniform"\nlow = 0.9\nhigh = 1.1\n'
    )
    return path


@pytest.fixture
def register(monkeypatch: pytest.MonkeyPatch) -> Iterator[Register]:
    """Register a throwaway subcommand (a module object with ``add_arguments`` and
    ``run``) in the real parser of :func:`ftc.cli.main`."""

    def add(name: str, run: Callable[[argparse.Namespace], int]) -> None:
        modname = f"_ftc_test_command_{name}"
        mod = types.ModuleType(modname)
        mod.add_arguments = lambda parser: None  # type: ignore[attr-defined]
        mod.run = run  # type: ignore[attr-defined]
        monkeypatch.setitem(sys.modules, modname, mod)
        monkeypatch.setitem(cli.COMMANDS, name, (modname, "a throwaway command for a test"))

    yield add


# --------------------------------------------------------------------------------------
# The table itself
# --------------------------------------------------------------------------------------


def test_kinds_and_their_codes() -> None:
    assert (EXIT_CRITERIA_FAILED, EXIT_BAD_INPUT, EXIT_DESIGN, EXIT_OUTPUT) == (1, 2, 3, 4)
    assert (EXIT_INTERNAL, EXIT_INTERRUPTED) == (70, 130)
    assert FTCError.exit_code == InputError.exit_code == 2  # FTCError raised as such: input
    assert DesignError.exit_code == 3 and OutputError.exit_code == 4
    assert InternalError.exit_code == 70
    for kind in (InputError, DesignError, OutputError):
        assert issubclass(kind, FTCError)
    # a bug is never handled as a user's mistake by an ``except FTCError``
    assert not issubclass(InternalError, FTCError) and issubclass(InternalError, RuntimeError)
    # the historical import keeps working and is the same class
    assert ftc.FTCError is errors.FTCError and ftc.DesignError is errors.DesignError


def test_readme_has_one_table_matching_ftc_errors() -> None:
    text = README.read_text()
    assert text.count("## Exit codes") == 1
    section = text.split("## Exit codes", 1)[1].split("\n## ", 1)[0]
    codes = [int(c) for c in re.findall(r"^\| `(\d+)` \|", section, flags=re.M)]
    assert codes == [0, 1, 2, 3, 4, 70, 130]
    rows = dict(re.findall(r"^\| `(\d+)` \|.*\| ([^|]*) \|$", section, flags=re.M))
    assert "InputError" in rows["2"] and "DesignError" in rows["3"]
    assert "OutputError" in rows["4"] and "InternalError" in rows["70"]


# --------------------------------------------------------------------------------------
# 2: bad input
# --------------------------------------------------------------------------------------


def test_bad_input_is_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["certify", str(tmp_path / "missing.json")]) == 2
    one_line_error(capsys.readouterr().err, "certify", "missing.json")
    assert main(["design", "--decay-tracking", "-1"]) == 2
    one_line_error(capsys.readouterr().err, "design", "must be a positive decay rate")
    # an --out that is a regular file is the user's mistake, not the environment's
    afile = tmp_path / "afile"
    afile.write_text("")
    assert main(["validate", str(scenario(tmp_path)), "--out", str(afile)]) == 2
    one_line_error(capsys.readouterr().err, "validate", "exists and is not a directory")
    # a malformed --scheduler address is bad input, checked before the campaign file
    assert main(["campaign", "campaigns/robustness", "--scheduler", "tcp://h:99999"]) == 2
    one_line_error(capsys.readouterr().err, "campaign", "not in 1-65535")


def test_bad_input_through_the_script(tmp_path: Path) -> None:
    r = subprocess.run(
        [FTC, "certify", str(tmp_path / "missing.json")], capture_output=True, text=True
    )
    assert r.returncode == 2 and r.stdout == ""
    one_line_error(r.stderr, "certify", "missing.json")


# --------------------------------------------------------------------------------------
# 3: infeasible or uncertified design
# --------------------------------------------------------------------------------------


def test_certify_paper_is_3(capsys: pytest.CaptureFixture[str]) -> None:
    """The printed gains are not certified (an eigenvalue of +1.48e-4 1/s): exit 3."""
    assert main(["certify", "paper"]) == 3
    cap = capsys.readouterr()
    assert "verdict: not certified" in cap.out and "+1.481e-04" in cap.out
    assert cap.err == ""  # a verdict, not an error: the table says why


def test_infeasible_design_is_3(tmp_path: Path) -> None:
    out = tmp_path / "g.json"
    r = subprocess.run(
        [FTC, "design", "--decay-tracking", "50", "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 3, r.stderr
    one_line_error(r.stderr, "design", "tracking LMI (decay 55 1/s")
    assert "is infeasible; lower --decay-tracking" in r.stderr
    assert not out.exists()  # nothing written


# --------------------------------------------------------------------------------------
# 4: the environment failed
# --------------------------------------------------------------------------------------


def test_write_error_is_4(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    afile = tmp_path / "afile"
    afile.write_text("")
    # validate checks --out before any simulation: a path through a regular file
    assert main(["validate", str(scenario(tmp_path)), "--out", str(afile / "out")]) == 4
    one_line_error(capsys.readouterr().err, "validate", "cannot write there")
    # certify writes --export after the verdict: the OSError of the write itself
    assert main(["certify", "paper", "--export", str(afile / "v.json")]) == 4
    one_line_error(capsys.readouterr().err, "certify", str(afile))


def test_output_directory_in_use_is_4(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    with claim(out, Owner("validate", "another", "another run")):  # holds DIR/.ftc.lock
        assert main(["validate", str(scenario(tmp_path)), "--out", str(out)]) == 4
    one_line_error(capsys.readouterr().err, "validate", "is in use by another ftc run")
    assert not (out / "report.json").exists()


def test_refused_scheduler_is_4(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A well-formed address that refuses: the environment, not the input."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "out"
    argv = ["campaign", str(campaign(tmp_path)), "--scheduler", f"tcp://127.0.0.1:{port}"]
    assert main([*argv, "--connect-timeout", "5", "--out", str(out)]) == 4
    one_line_error(capsys.readouterr().err, "campaign", "Connection refused")
    assert not out.exists()


# --------------------------------------------------------------------------------------
# 70: internal error
# --------------------------------------------------------------------------------------


def test_internal_error_is_70(register: Register, capsys: pytest.CaptureFixture[str]) -> None:
    """Any exception that is not a user-facing kind: traceback, library stderr, one line."""

    def run(args: argparse.Namespace) -> int:
        print("started")
        os.write(2, b"libdemo: WARN a native library wrote this to fd 2\n")
        logging.getLogger("demo").warning("a Python library logged this")
        raise RuntimeError("shape (3,) does not match (4,)")

    register("broken", run)
    assert main(["broken"]) == 70
    cap = capsys.readouterr()
    assert cap.out == "started\n"
    err = cap.err
    assert err.startswith("Traceback (most recent call last):"), err
    assert "RuntimeError: shape (3,) does not match (4,)" in err
    # the libraries' stderr comes under the traceback, then the one line, last
    tb_end = err.index("RuntimeError: shape")
    assert tb_end < err.index("libdemo: WARN") < err.index("a Python library logged this")
    assert err.rstrip("\n").splitlines()[-1] == f"ftc broken: {INTERNAL_LINE}"


def test_an_invariant_of_ftc_is_70(register: Register, capsys: pytest.CaptureFixture[str]) -> None:
    """ftc's own invariant (one gains set per scenario) raises InternalError, exit 70."""
    with pytest.raises(InternalError, match="1 gains for 0 scenarios"):
        run_scenarios([], [paper_gains()])

    def run(args: argparse.Namespace) -> int:
        run_scenarios([], [paper_gains()])
        return 0

    register("invariant", run)
    assert main(["invariant"]) == 70
    err = capsys.readouterr().err
    assert "ftc.errors.InternalError: 1 gains for 0 scenarios" in err
    assert err.rstrip("\n").splitlines()[-1] == f"ftc invariant: {INTERNAL_LINE}"


def test_internal_error_through_a_real_process(tmp_path: Path) -> None:
    """The real fd 2 of a process: the traceback, the captured library text, one line."""
    code = textwrap.dedent(
        """
        import os, sys, types
        from ftc import cli

        def run(args):
            os.write(2, b"libdemo: native warning\\n")
            raise ValueError("an engine shape mismatch")

        mod = types.ModuleType("broken_cmd")
        mod.add_arguments = lambda parser: None
        mod.run = run
        sys.modules["broken_cmd"] = mod
        cli.COMMANDS["broken"] = ("broken_cmd", "broken")
        sys.exit(cli.main(["broken"]))
        """
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 70, r.stderr
    lines = r.stderr.rstrip("\n").splitlines()
    assert lines[0] == "Traceback (most recent call last):"
    assert "ValueError: an engine shape mismatch" in r.stderr
    assert r.stderr.index("ValueError: an engine") < r.stderr.index("libdemo: native warning")
    assert lines[-1] == f"ftc broken: {INTERNAL_LINE}"


# --------------------------------------------------------------------------------------
# 1: a criterion failed; 130: interrupted
# --------------------------------------------------------------------------------------


def test_failed_criterion_is_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    impossible = '[[criteria]]\nmetric = "track_rms.theta_l"\nmax = 1e-12\n'
    path = scenario(tmp_path, impossible)
    out = tmp_path / "out"
    # --quiet: no progress line (a first run on a new machine compiles the loop for 30 s+)
    argv = ["validate", str(path), "--out", str(out), "--no-figures", "--no-recordings", "--quiet"]
    assert main(argv) == 1
    assert capsys.readouterr().err == ""  # a verdict, not an error
    assert (out / "report.json").is_file()


def test_interrupted_is_130(register: Register, capsys: pytest.CaptureFixture[str]) -> None:
    def run(args: argparse.Namespace) -> int:
        raise KeyboardInterrupt

    register("stopped", run)
    assert main(["stopped"]) == 130
    assert capsys.readouterr().err == "ftc stopped: interrupted\n"
