"""A wheel install works from any directory: the MJCF model and the suites ship inside it.

The wheel is built from this checkout (offline: ``--no-build-isolation`` with the test
extra's setuptools), installed with ``--no-deps`` into a new virtual environment whose
dependencies come from this environment's site-packages (a path entry, so this checkout's
editable install is *not* visible there), and run from an empty temporary directory.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

ONE_SECOND = """\
name = "one_second"
duration = 1.0
dt = 0.001
seed = 3

[controller]
gains = "paper"

[[fault]]
type = "step"
value = 0.1
start = 0.5

[metrics]
window_start = 0.2

[[criteria]]
metric = "track_rms.theta_l"
max = 1.0
"""


def run(cmd: list[str], cwd: Path, env: dict[str, str] | None = None) -> str:
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, f"{cmd}\n{proc.stdout}\n{proc.stderr}"
    return proc.stdout


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The ``bin`` directory of a new environment holding only the built wheel of ftc."""
    tmp = tmp_path_factory.mktemp("wheel")
    pip = [sys.executable, "-m", "pip"]
    run([*pip, "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(tmp), str(REPO)], tmp)
    (wheel,) = tmp.glob("ftc-*.whl")
    env_dir = tmp / "env"
    run([sys.executable, "-m", "venv", "--without-pip", str(env_dir)], tmp)
    py = env_dir / "bin" / "python"
    site = Path(
        run([str(py), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"], tmp).strip()
    )
    (site / "deps.pth").write_text(sysconfig.get_path("purelib") + "\n")
    run([*pip, "--python", str(py), "install", "-q", "--no-deps", "--no-index", str(wheel)], tmp)
    return env_dir / "bin"


def test_wheel_is_importable_from_its_own_site_packages(installed: Path, tmp_path: Path) -> None:
    where = run([str(installed / "python"), "-c", "import ftc; print(ftc.__file__)"], tmp_path)
    assert Path(where.strip()).is_relative_to(installed.parent), where
    assert not Path(where.strip()).is_relative_to(REPO)


def test_wheel_ftc_model_json_from_another_directory(installed: Path, tmp_path: Path) -> None:
    data = json.loads(run([str(installed / "ftc"), "model", "--json"], tmp_path))
    # Table 1 of the paper, typed here
    assert data["params"]["Jm"] == 0.0037 and data["params"]["k"] == 0.18
    assert len(data["vertices"]) == 2


def test_wheel_runs_a_scenario_and_finds_shipped_suites(installed: Path, tmp_path: Path) -> None:
    (tmp_path / "one_second.toml").write_text(ONE_SECOND)
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env.update(MPLBACKEND="Agg", XDG_CACHE_HOME=str(tmp_path / "cache"))
    ftc = str(installed / "ftc")
    run([ftc, "validate", "one_second.toml", "--out", "out", "--no-recordings"], tmp_path, env)
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["runs"][0]["name"] == "one_second" and report["passed"] is True
    assert (tmp_path / "out" / "one_second.parquet").is_file()
    # the compiled mismatch kernel is cached per user, never inside site-packages (which
    # may be read-only): ftc.sim.compiled
    assert list((tmp_path / "cache" / "ftc" / "numba").rglob("*.nbi"))
    assert not list(installed.parent.rglob("*.nb[ic]"))
    plan = run([ftc, "campaign", "campaigns/smoke", "--dry-run"], tmp_path)
    assert "campaign smoke" in plan
    check = textwrap.dedent(
        """
        from ftc.resources import VALIDATION_DIR, default_mjcf, shipped
        assert default_mjcf().is_file()
        assert len(list((VALIDATION_DIR / "paper").glob("*.toml"))) == 5
        assert shipped("soak") is not None and shipped("campaigns/robustness") is not None
        print(default_mjcf())
        """
    )
    mjcf = run([str(installed / "python"), "-c", check], tmp_path).strip()
    assert Path(mjcf).is_relative_to(installed.parent)
