"""Refresh the dependency lock, or run the tests against the newest releases.

``python3 scripts/lock.py check-newest``
    A fresh virtual environment with the newest releases the ranges in ``pyproject.toml``
    allow (``constraints.txt`` ignored), the test suite run in it; prints which packages
    differ from the lock and the tests' result. Exit status: the test suite's. This is how
    drift is seen before a fresh install breaks anybody; it is not part of ``.ci/run``.
``python3 scripts/lock.py refresh``
    The same, and when the tests pass, ``constraints.txt`` is rewritten with the versions
    the tests just passed with (``pip freeze``). Commit the new lock with the change that
    needed it.

Only Python and pip are needed; the environment is made in a temporary directory and
removed afterwards (``--keep`` keeps it).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import platform
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
LOCK = REPO / "constraints.txt"


def read_pins(text: str) -> dict[str, str]:
    """``name -> version`` from ``name==version`` lines (comments and blanks skipped)."""
    pins = {}
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if "==" in line:
            name, version = line.split("==", 1)
            pins[name.strip().lower().replace("_", "-")] = version.strip()
    return pins


def fresh_env(where: Path) -> Path:
    """A new virtual environment with the project and its test extra, newest releases."""
    subprocess.run([sys.executable, "-m", "venv", str(where)], check=True)
    py = where / "bin" / "python"
    subprocess.run(
        [str(py), "-m", "pip", "install", "-q", "--upgrade", "-e", f"{REPO}[test]"], check=True
    )
    return py


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("action", choices=["check-newest", "refresh"])
    parser.add_argument("--keep", action="store_true", help="keep the environment")
    parser.add_argument("pytest_args", nargs="*", help="extra arguments for pytest")
    args = parser.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="ftc-newest-"))
    try:
        py = fresh_env(tmp / "venv")
        freeze = subprocess.run(
            [str(py), "-m", "pip", "freeze", "--all", "--exclude-editable"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        freeze = "".join(ln for ln in freeze.splitlines(True) if not ln.startswith("pip=="))
        locked, newest = read_pins(LOCK.read_text()), read_pins(freeze)
        moved = {n: (locked.get(n), v) for n, v in newest.items() if locked.get(n) != v}
        print(f"{len(moved)} package(s) differ from {LOCK.name}:")
        for name, (old, new) in sorted(moved.items()):
            print(f"  {name}: {old or '(not locked)'} -> {new}")
        tests = subprocess.run([str(py), "-m", "pytest", "-q", *args.pytest_args], cwd=REPO)
        verdict = "pass" if tests.returncode == 0 else "FAIL"
        print(f"tests against the newest releases: {verdict} (exit {tests.returncode})")
        if tests.returncode != 0 and moved:
            print("moved since the lock (one of these broke it): " + ", ".join(sorted(moved)))
        if args.action == "refresh" and tests.returncode == 0:
            stamp = _dt.date.today().isoformat()
            header = (
                "# The exact versions the test suite last passed with (pip constraints).\n"
                f"# Written by `python3 scripts/lock.py refresh` on {stamp}, Python "
                f"{platform.python_version()}, {platform.system()} {platform.machine()}.\n"
                "# pyproject.toml keeps compatible ranges; see docs/install.md.\n"
            )
            LOCK.write_text(header + freeze)
            print(f"wrote {LOCK}")
        return tests.returncode
    finally:
        if args.keep:
            print(f"environment kept: {tmp / 'venv'}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
