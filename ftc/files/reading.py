"""Reading input files defensively: scenario, campaign and parameters TOML, gains JSON.

Every reader here refuses, with a one-line :class:`ftc.FTCError` naming the file, a path
that is not a regular file (a directory, a FIFO or a device such as ``/dev/zero``, which
would block or never end), a file larger than :data:`MAX_INPUT_BYTES`, bytes that are not
UTF-8, syntax errors, and nesting deeper than :data:`MAX_DEPTH` levels (the parsers
recurse; a few thousand levels exhaust Python's stack).
"""

from __future__ import annotations

import json
import os
import stat
import tomllib
from pathlib import Path
from typing import Any

from ftc import FTCError
from ftc.files.names import printable

#: Largest input file read (the shipped files are a few kB; a gains file ~20 kB).
MAX_INPUT_BYTES = 16 * 2**20
#: Deepest nesting of tables/arrays (objects/arrays in JSON) accepted.
MAX_DEPTH = 32


def path_kind(path: str | Path) -> str:
    """``"file"`` (a regular file), ``"dir"``, ``"other"`` (a device, FIFO or socket) or
    ``"missing"``; a path that cannot be used at all (a NUL character, a name too long, a
    parent without permission) is a one-line error rather than an OSError."""
    try:
        st = os.stat(path)
    except (FileNotFoundError, NotADirectoryError):
        return "missing"
    except (OSError, ValueError) as exc:
        why = getattr(exc, "strerror", None) or exc
        raise FTCError(f"cannot use the path {printable(path)}: {why}") from None
    if stat.S_ISDIR(st.st_mode):
        return "dir"
    return "file" if stat.S_ISREG(st.st_mode) else "other"


def regular_file(path: str | Path, what: str = "file") -> os.stat_result:
    """The ``stat`` of ``path``, refused with one line unless it is a regular file.

    A missing path, a directory, or a device, FIFO or socket (which would block a reader
    forever or never end) are refused before anything opens them; ``what`` names the file
    in the messages (``"gains file"``, ``"recording"``).
    """
    shown = printable(path)
    kind = path_kind(path)
    if kind == "missing":
        raise FTCError(f"{what} not found: {shown}")
    if kind == "dir":
        raise FTCError(f"cannot read {shown}: a directory, not a {what}")
    if kind == "other":
        raise FTCError(f"cannot read {shown}: not a regular file (a device, FIFO or socket)")
    return os.stat(path)


def read_bytes(path: str | Path, what: str = "file") -> bytes:
    """The bytes of a regular file of at most :data:`MAX_INPUT_BYTES`.

    Parameters
    ----------
    path
        The file.
    what
        What the file is, for the messages (``"file"``, ``"gains file"``).
    """
    p = Path(path)
    shown = printable(p)
    st = regular_file(p, what)
    if st.st_size > MAX_INPUT_BYTES:
        raise FTCError(
            f"{shown}: {st.st_size} bytes, more than the {MAX_INPUT_BYTES // 2**20} MiB an "
            "input file may have"
        )
    try:
        with p.open("rb") as fh:
            data = fh.read(MAX_INPUT_BYTES + 1)
    except OSError as exc:
        raise FTCError(f"cannot read {shown}: {exc.strerror or exc}") from None
    if len(data) > MAX_INPUT_BYTES:
        raise FTCError(f"{shown}: more than the {MAX_INPUT_BYTES // 2**20} MiB an input file has")
    return data


def read_text(path: str | Path, what: str = "file") -> str:
    """The UTF-8 text of a file (:func:`read_bytes`); other bytes are a one-line error."""
    data = read_bytes(path, what)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise FTCError(
            f"{printable(path)}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset "
            f"{exc.start})"
        ) from None


def check_depth(source: str, data: Any, limit: int = MAX_DEPTH) -> None:
    """Refuse nesting of dicts and lists deeper than ``limit`` (iteratively: no recursion)."""
    stack: list[tuple[Any, int]] = [(data, 1)]
    while stack:
        value, depth = stack.pop()
        if isinstance(value, dict):
            children: Any = value.values()
        elif isinstance(value, list):
            children = value
        else:
            continue
        if depth > limit:
            raise FTCError(f"{source}: nested more than {limit} levels deep")
        stack.extend((c, depth + 1) for c in children)


def read_toml(path: str | Path, what: str = "file") -> dict[str, Any]:
    """Read a TOML file: :func:`read_text`, then parse, then :func:`check_depth`."""
    p = Path(path)
    text = read_text(p, what)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise FTCError(f"malformed TOML in {printable(p)}: {exc}") from None
    except RecursionError:
        raise FTCError(f"{printable(p)}: nested more than {MAX_DEPTH} levels deep") from None
    check_depth(printable(p), data)
    return data


def read_json(path: str | Path, what: str = "file") -> Any:
    """Read a JSON file: :func:`read_text`, then parse, then :func:`check_depth`. (``NaN``
    and ``Infinity`` parse as floats: the caller's checks name the key holding one.)"""
    p = Path(path)
    text = read_text(p, what)
    try:
        data = json.loads(text)
    except ValueError as exc:  # a syntax error, or an integer of 4300+ digits
        raise FTCError(f"{what} {printable(p)} is not valid JSON: {exc}") from None
    except RecursionError:
        raise FTCError(f"{printable(p)}: nested more than {MAX_DEPTH} levels deep") from None
    check_depth(printable(p), data)
    return data


def read_json_object(path: str | Path, key: str) -> dict[str, Any] | None:
    """A JSON object holding ``key`` from the file ``path``, or None.

    For files ftc wrote itself and reads back to recognise them (a campaign's
    ``campaign.json``): None when the file cannot be read, is not JSON, or is not an object
    with ``key``, never an error.
    """
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and key in data else None
