"""Static checks as tests: ``python -m pytest -q`` also runs mypy and ruff.

Both run from the repository root with its ``pyproject.toml`` (``[tool.mypy]`` checks the
``ftc`` package; ``[tool.ruff]`` the package, the tests and the benchmarks).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_mypy_reports_no_errors() -> None:
    proc = _run("mypy", "--config-file", str(REPO / "pyproject.toml"))
    assert proc.returncode == 0, f"mypy failed:\n{proc.stdout}{proc.stderr}"


def test_ruff_check_is_clean() -> None:
    proc = _run("ruff", "check", "ftc", "tests", "bench")
    assert proc.returncode == 0, f"ruff check failed:\n{proc.stdout}{proc.stderr}"
