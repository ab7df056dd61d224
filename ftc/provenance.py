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

__all__ = ["created", "stamp", "versions", "viewer_requirement"]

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
