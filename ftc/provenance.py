"""One provenance stamp for every result: tool and library versions, creation time.

Reports, campaign manifests, gains files and recordings all take their versions from
:func:`versions`, read from the installed distributions (``importlib.metadata``, nothing is
imported). The versions a fresh install gets are the ones in ``constraints.txt`` (the lock);
:func:`viewer_requirement` is the Rerun viewer a recording written here needs.
"""

from __future__ import annotations

import datetime as _dt
import platform
from functools import lru_cache
from importlib import metadata

from ftc import __version__

__all__ = [
    "command_line",
    "created",
    "git_commit",
    "record_invocation",
    "stamp",
    "versions",
    "viewer_requirement",
]

#: Distributions whose versions a result depends on (PyPI names).
DISTRIBUTIONS = (
    "mujoco",
    "numpy",
    "scipy",
    "cvxpy",
    "clarabel",
    "rerun-sdk",
    "pyarrow",
    "distributed",
)


@lru_cache(maxsize=1)
def versions() -> dict[str, str]:
    """``{"python", "ftc", <distribution>: version}`` of this installation."""
    out = {"python": platform.python_version(), "ftc": __version__}
    for name in DISTRIBUTIONS:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def created() -> str:
    """The current UTC time, ISO 8601 to the second."""
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def stamp() -> dict[str, object]:
    """The provenance block every output carries: tool, versions, creation time."""
    return {"tool": f"ftc {__version__}", "versions": dict(versions()), "created": created()}


def viewer_requirement() -> str:
    """The pip requirement of the Rerun viewer that opens recordings written here."""
    return f"rerun-sdk=={versions()['rerun-sdk']}"


#: The command line of this process as ``ftc`` saw it (set by :func:`ftc.cli.main`).
_INVOCATION: list[str] = []


def record_invocation(argv: list[str]) -> None:
    """Remember the arguments ``ftc`` was called with (for :func:`command_line`)."""
    _INVOCATION[:] = [str(a) for a in argv]


def command_line() -> str:
    """The command that made this result, shell-quoted (``ftc validate --out o``)."""
    import shlex
    import sys

    args = _INVOCATION or sys.argv[1:]
    return shlex.join(["ftc", *args])


@lru_cache(maxsize=1)
def git_commit() -> dict[str, object] | None:
    """The git commit of the ftc source when it runs from a git checkout
    (``{"commit": sha, "dirty": bool}``; dirty: tracked files changed), else None."""
    import subprocess
    from pathlib import Path

    src = Path(__file__).resolve().parent
    try:

        def git(*a: str) -> str:
            return subprocess.run(
                ["git", "-C", str(src), *a],
                capture_output=True, text=True, timeout=5, check=True,
            ).stdout.strip()  # fmt: skip

        git("ls-files", "--error-unmatch", "provenance.py")  # this file, not a venv in a repo
        sha = git("rev-parse", "HEAD")
        dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": sha, "dirty": dirty} if sha else None
