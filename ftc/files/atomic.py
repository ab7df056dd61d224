"""Atomic file writes: a temporary name in the target's directory, renamed when complete.

An interrupted write never leaves a half-written file under its final name, and neither
does a failed one: before the rename the temporary file is flushed to disk (``fsync``, so
that a deferred write error such as ENOSPC surfaces here) and checked (its size, or that
it reads back as what it claims to be). A failure is an :class:`OSError` naming the final
path (the CLI prints it on one line); the temporary file is removed and an existing file
under the final name is left untouched.
"""

from __future__ import annotations

import errno
import json
import os
import re
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

#: A check of a written temporary file: returns (anything) when it is complete, else raises.
Verifier = Callable[[Path], object]

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PNG_END = b"IEND\xaeB`\x82"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(
    path: str | Path,
    writer: Callable[[Path], object],
    verify: Verifier | None = None,
    *,
    temporary: Path | None = None,
) -> None:
    """Call ``writer(tmp)`` on a temporary path beside ``path``, then rename it into place.

    Parameters
    ----------
    path
        The final name; its directory is created if needed.
    writer
        Writes the whole file to the path it is given. What it returns (e.g. the count
        from ``Path.write_text``) is ignored.
    verify
        Checks the written file before the rename (e.g. :func:`check_size`,
        :func:`check_parquet`); any exception it raises counts as a failed write.
    temporary
        The temporary file's name, in ``path``'s directory and not existing yet (created
        exclusively); default a fresh ``.<name>.<random>.tmp``.

    Raises
    ------
    OSError
        The write, the flush to disk or the check failed (e.g. ENOSPC: no space left on
        the device), with ``filename`` the final path. Nothing is renamed then.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        if temporary is None:
            fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
            tmp = Path(name)
        else:
            tmp = Path(temporary)
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except OSError as exc:
        raise _named(exc, path) from None
    os.close(fd)
    try:
        try:
            writer(tmp)
            _fsync(tmp)
        except OSError as exc:
            raise _named(exc, path) from None
        if verify is not None:
            _verified(verify, tmp, path)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


def write_bytes_atomic(path: str | Path, data: bytes, *, temporary: Path | None = None) -> None:
    """Write ``data`` atomically; the file's size is checked before the rename."""

    def write(tmp: Path) -> None:
        with tmp.open("wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())

    atomic_write(path, write, verify=check_size(len(data)), temporary=temporary)


def write_json_atomic(path: str | Path, payload: Any) -> None:
    """Write JSON (indented, trailing newline) atomically, its size checked."""
    write_bytes_atomic(path, (json.dumps(payload, indent=1) + "\n").encode())


# --------------------------------------------------------------------------------------
# Checks of written files
# --------------------------------------------------------------------------------------


def check_size(expected: int) -> Verifier:
    """A check that the file holds exactly ``expected`` bytes."""

    def verify(tmp: Path) -> None:
        size = tmp.stat().st_size
        if size != expected:
            raise OSError(errno.EIO, f"wrote {size} of {expected} bytes")

    return verify


def check_parquet(rows: int | None = None) -> Verifier:
    """A check that the file is a complete Parquet file (footer readable), with ``rows``
    rows when given."""

    def verify(tmp: Path) -> None:
        import pyarrow.parquet as pq

        n = pq.read_metadata(tmp).num_rows
        if rows is not None and n != rows:
            raise OSError(errno.EIO, f"the Parquet file holds {n} of {rows} rows")

    return verify


def check_png(tmp: Path) -> None:
    """Check that a file starts with the PNG signature and ends with its IEND chunk."""
    with tmp.open("rb") as fh:
        head = fh.read(len(PNG_SIGNATURE))
        fh.seek(0, os.SEEK_END)
        size = fh.tell()
        fh.seek(max(0, size - len(PNG_END)))
        tail = fh.read()
    if head != PNG_SIGNATURE or tail != PNG_END:
        raise OSError(errno.EIO, "the PNG file is incomplete")


def _verified(verify: Verifier, tmp: Path, path: Path) -> None:
    try:
        verify(tmp)
    except OSError as exc:
        raise _named(exc, path) from None
    except Exception as exc:  # a reader's own error type: the file is not what it claims
        text = " ".join(str(exc).split()) or type(exc).__name__
        msg = f"the written file does not read back ({text})"
        raise OSError(errno.EIO, msg, str(path)) from None


def _named(exc: OSError, path: Path) -> OSError:
    """The error with the final path as its file name (not the temporary one).

    Libraries that wrap the system's error in their own text (pyarrow: ``Error writing
    bytes to file. Detail: [errno 28] No space left on device``) get its errno back.
    """
    code, text = exc.errno, exc.strerror
    found = re.search(r"\[errno (\d+)\]", str(exc), re.IGNORECASE)
    if found and code in (None, int(found.group(1))):
        code = int(found.group(1))
        text = os.strerror(code)
    return OSError(code, text or " ".join(str(exc).split()), str(path))


def _fsync(path: Path) -> None:
    """Flush a file's data to the device (reports a deferred write error)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(directory: Path) -> None:
    """Make a rename durable; file systems that cannot sync a directory are let be."""
    try:
        fd = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
