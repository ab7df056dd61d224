"""The command line's stderr: ftc's own lines only, whatever a dependency logs.

The CLI promises one line on stderr for a user's mistake. Dependencies write there too:
rerun's Rust logger (``WARN re_log_encoding::...`` on a truncated file), MuJoCo's C
warnings, Dask's and cvxpy's Python loggers, Python warnings. :func:`captured_stderr`
points file descriptor 2 at a capture file for the duration of a command, so everything a
library writes (native code included) lands there, and ftc's own lines go through
:func:`say` to the stream that was stderr before.

The captured text is discarded when the command ends, unless the environment variable
``FTC_LIBRARY_LOG`` names a file (it is appended there) or is ``stderr`` (no capture at
all); after an internal error it is printed under the traceback, since it may explain it.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import sys
import tempfile
import warnings
from collections.abc import Iterator
from typing import IO, Any, TextIO

__all__ = ["FTCWarning", "captured_stderr", "captured_text", "say", "user_stderr", "warn"]


class FTCWarning(UserWarning):
    """A warning of ftc's own, shown to the user as one ``ftc: warning: ...`` line."""


class _State:
    """Where ftc's own lines go and where library output is captured (per command)."""

    err: TextIO | None = None
    capture: IO[bytes] | None = None


def user_stderr() -> TextIO:
    """The user's stderr: where ftc's own output goes (progress included), never captured."""
    return _State.err or sys.stderr


def say(line: str) -> None:
    """Write one line of ftc's own to the user's stderr (never captured)."""
    stream = user_stderr()
    try:
        stream.write(line.rstrip("\n") + "\n")
        stream.flush()
    except (BrokenPipeError, OSError, ValueError):
        pass  # the user's stderr is gone: nothing left to tell


def warn(message: str) -> None:
    """An ftc warning: one line on the user's stderr (``ftc: warning: message``)."""
    warnings.warn(message, FTCWarning, stacklevel=2)


def captured_text() -> str:
    """What the libraries wrote to stderr so far in this command (empty outside one)."""
    cap = _State.capture
    if cap is None:
        return ""
    try:
        sys.stderr.flush()
        pos = cap.tell()
        cap.seek(0)
        data = cap.read()
        cap.seek(pos)
    except (OSError, ValueError):
        return ""
    return data.decode("utf-8", "replace")


def _showwarning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: Any = None,
    line: str | None = None,
) -> None:
    if issubclass(category, FTCWarning):
        say(f"ftc: warning: {message}")
        return
    text = warnings.formatwarning(message, category, filename, lineno, line)
    if _State.capture is not None:
        with contextlib.suppress(OSError, ValueError):
            _State.capture.write(text.encode("utf-8", "replace"))


def _real_stderr_fd() -> bool:
    """Whether ``sys.stderr`` writes to file descriptor 2 (a process, not a test capture)."""
    try:
        return sys.stderr.fileno() == 2
    except (AttributeError, OSError, ValueError, io.UnsupportedOperation):
        return False


@contextlib.contextmanager
def captured_stderr() -> Iterator[None]:
    """Capture every library's stderr (fd 2, Python warnings and logging) during a command.

    ftc's own lines (:func:`say`, :func:`warn`) reach the stream that was stderr on entry.
    Nested use is a no-op; ``FTC_LIBRARY_LOG=stderr`` turns capturing off.
    """
    target = os.environ.get("FTC_LIBRARY_LOG", "")
    if _State.capture is not None or target == "stderr":
        with warnings.catch_warnings():
            warnings.showwarning = _showwarning
            yield
        return
    with contextlib.suppress(OSError, ValueError):
        sys.stderr.flush()
    capture = tempfile.TemporaryFile()
    saved = os.dup(2)
    err: TextIO = sys.stderr
    if _real_stderr_fd():
        err = open(os.dup(saved), "w", encoding="utf-8", errors="replace")
    log_stream = io.TextIOWrapper(capture, encoding="utf-8", errors="replace", write_through=True)
    handler = logging.StreamHandler(log_stream)
    root = logging.getLogger()
    _State.err, _State.capture = err, capture
    os.dup2(capture.fileno(), 2)
    root.addHandler(handler)
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _showwarning
            yield
    finally:
        root.removeHandler(handler)
        with contextlib.suppress(OSError, ValueError):
            sys.stderr.flush()
        os.dup2(saved, 2)
        os.close(saved)
        if target:
            with contextlib.suppress(OSError):
                with open(target, "a", encoding="utf-8") as fh:
                    fh.write(captured_text())
        if err is not sys.stderr:
            with contextlib.suppress(OSError, ValueError):
                err.close()
        _State.err, _State.capture = None, None
        log_stream.detach()
        capture.close()
