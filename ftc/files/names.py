"""Names that become file names, input paths, and joining names onto an output directory.

A scenario, campaign or gains-set name ends up in a file name (``<name>.parquet``,
``<name>.rrd``, ``recordings/campaigns/<name>``, ``worst/s00017_<label>.rrd``). Every such
name is checked by :func:`check_name` when its file is read, before any run, against one
character set (:data:`NAME_RULE`, documented in ``docs/scenarios.md``); and
:func:`safe_join`, which the writers use to put a name in an output directory, refuses a
result outside that directory as a second line of defence.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

from ftc import FTCError

#: The names that may become file names: a letter or digit, then up to 127 letters, digits,
#: dots, underscores or hyphens; never ``..``.
NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,127}")
NAME_RULE = (
    "1 to 128 characters from A-Z a-z 0-9 . _ -, starting with a letter or digit, without '..'"
)
#: Longest input path accepted in a file (``controller.gains``, ``base``, ...).
MAX_PATH_CHARS = 4096


def check_name(where: str, value: Any) -> str:
    """``value`` if it is a valid name (:data:`NAME_RULE`), else a one-line error.

    Parameters
    ----------
    where
        The key, for the message (``"name"``, ``"gains[1].label"``).
    value
        The candidate name.

    Returns
    -------
    str
        ``value``, unchanged.

    Raises
    ------
    FTCError
        When ``value`` is not a string matching :data:`NAME_RE` or contains ``..``.
    """
    if not isinstance(value, str) or not NAME_RE.fullmatch(value) or ".." in value:
        raise FTCError(f"{where}={value!r} is not a valid name: {NAME_RULE}")
    return value


def check_path(where: str, value: Any) -> str:
    """``value`` if it can name an input file: a non-empty string without NUL characters,
    at most :data:`MAX_PATH_CHARS` long."""
    if not isinstance(value, str) or not value:
        raise FTCError(f"{where}={value!r} must be a non-empty string (a file path)")
    if "\0" in value or len(value) > MAX_PATH_CHARS:
        shown = value if len(value) <= 80 else value[:80] + "..."
        raise FTCError(
            f"{where}={shown!r} is not a usable path (NUL character, or over "
            f"{MAX_PATH_CHARS} characters)"
        )
    return value


def printable(text: object) -> str:
    """``text`` with control characters escaped (a path in a one-line message)."""
    s = str(text)
    if s.isprintable():
        return s
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in s)


def safe_join(directory: str | Path, *parts: str) -> Path:
    """``directory / part / ...``, refused unless the result lies inside ``directory``.

    Every part must be one plain path component (no separator, not ``.`` or ``..``, no
    NUL), and the joined path, normalised, must stay below ``directory``.

    Raises
    ------
    FTCError
        When a part could leave the directory.
    """
    base = Path(directory)
    for part in parts:
        if (
            not isinstance(part, str)
            or part in ("", ".", "..")
            or "/" in part
            or "\0" in part
            or (os.sep != "/" and os.sep in part)
        ):
            raise FTCError(f"refusing to write {part!r}: not a plain file name inside {base}")
    path = base.joinpath(*parts)
    root = os.path.abspath(base)
    full = os.path.abspath(path)
    if full == root or os.path.commonpath([root, full]) != root:
        raise FTCError(f"refusing to write {path}: outside the output directory {base}")
    return path
