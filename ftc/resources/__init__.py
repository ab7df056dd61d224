"""Files shipped with the package: the MJCF plant and the validation suites.

The repository keeps them where a reader expects them (``mjcf/`` and ``validation/`` at the
top level); ``ftc/resources/mjcf`` and ``ftc/resources/validation`` are symbolic links to
those directories, so there is one copy of each file. A wheel (``pip install .`` or an
index install) copies the linked files into the package, so the same lookups work from any
working directory, with or without a checkout.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

__all__ = ["MJCF_DIR", "VALIDATION_DIR", "default_mjcf", "shipped"]


def _root() -> Path:
    """This package's directory as a real path (installed packages are unpacked files)."""
    root = files(__name__)
    path = Path(str(root))
    if not path.is_dir():  # a zipped install would need importlib.resources.as_file
        raise RuntimeError(f"ftc resources are not on the file system: {root}")
    return path


#: The MJCF plant model directory (``mjcf/`` of the repository).
MJCF_DIR: Path = _root() / "mjcf"
#: The shipped scenario, soak and campaign files (``validation/`` of the repository).
VALIDATION_DIR: Path = _root() / "validation"


def default_mjcf() -> Path:
    """The plant model file, ``mjcf/flexible_joint.xml``."""
    return MJCF_DIR / "flexible_joint.xml"


def shipped(name: str) -> Path | None:
    """A shipped suite, scenario or campaign named relative to ``validation/``, or None.

    ``"paper"``, ``"validation/paper"``, ``"soak/soak_design.toml"`` and
    ``"campaigns/robustness"`` (the ``.toml`` may be left off) all name shipped files; a
    name that leaves ``validation/`` (``..``, an absolute path) names nothing.
    """
    parts = Path(name).parts
    if not parts or Path(name).is_absolute() or ".." in parts:
        return None
    if parts[0] == "validation":
        parts = parts[1:]
    if not parts:
        return VALIDATION_DIR
    candidate = VALIDATION_DIR.joinpath(*parts)
    for path in (candidate, candidate.with_name(candidate.name + ".toml")):
        if path.exists():
            return path
    return None
