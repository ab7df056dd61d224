"""Standard output that may go away without taking the work or the verdict with it.

``ftc validate SCEN | head -1`` closes the pipe after one line; stdout may also sit on a
full disk. Progress and summary lines are not the result (``report.json``,
``summary.json`` and the exit status are), so an error on stdout must neither stop a run
nor change its exit status. :class:`GuardedStream` wraps stdout: the first write or flush
that fails (EPIPE when the reader is gone, ENOSPC, EIO) points the stream's file descriptor
at ``/dev/null`` (so nothing buffered fails again, e.g. at interpreter exit) and drops
every later line silently; :func:`guarded_stdout` installs it as ``sys.stdout`` for the
duration of a command.
"""

from __future__ import annotations

import contextlib
import errno
import io
import os
import sys
from collections.abc import Iterator
from typing import TextIO

__all__ = ["GuardedStream", "guarded_stdout"]


class GuardedStream(io.TextIOBase):
    """A text stream that turns its first output error into silence.

    Parameters
    ----------
    stream
        The stream written to while it works (normally ``sys.stdout``).

    Attributes
    ----------
    error
        The error that ended the output (None while it works).
    """

    def __init__(self, stream: TextIO) -> None:
        super().__init__()
        self._stream = stream
        self.error: OSError | ValueError | None = None

    @property
    def lost(self) -> bool:
        """Whether the output has gone away (later writes are dropped)."""
        return self.error is not None

    @property
    def reader_gone(self) -> bool:
        """Whether it went away because the reader closed the pipe (EPIPE)."""
        return isinstance(self.error, OSError) and self.error.errno == errno.EPIPE

    def write(self, s: str) -> int:
        if self.error is None:
            try:
                self._stream.write(s)
            except (OSError, ValueError) as exc:  # ValueError: the stream was closed
                self._lose(exc)
        return len(s)

    def flush(self) -> None:
        if self.error is None:
            try:
                self._stream.flush()
            except (OSError, ValueError) as exc:
                self._lose(exc)

    def _lose(self, exc: OSError | ValueError) -> None:
        self.error = exc
        try:
            fd = self._stream.fileno()
        except (AttributeError, OSError, ValueError):  # io.UnsupportedOperation included
            return
        with contextlib.suppress(OSError):
            devnull = os.open(os.devnull, os.O_WRONLY)
            try:
                os.dup2(devnull, fd)
            finally:
                os.close(devnull)
        with contextlib.suppress(OSError, ValueError):
            self._stream.flush()  # what was buffered drains into /dev/null

    def isatty(self) -> bool:
        if self.error is not None:
            return False
        try:
            return bool(self._stream.isatty())
        except (AttributeError, OSError, ValueError):
            return False

    def fileno(self) -> int:
        return self._stream.fileno()

    def writable(self) -> bool:
        return True

    @property
    def encoding(self) -> str:  # type: ignore[override]
        return getattr(self._stream, "encoding", None) or "utf-8"


@contextlib.contextmanager
def guarded_stdout() -> Iterator[GuardedStream]:
    """``sys.stdout`` as a :class:`GuardedStream` inside the block, restored after it."""
    saved = sys.stdout
    guard = GuardedStream(saved)
    sys.stdout = guard
    try:
        yield guard
    finally:
        guard.flush()
        sys.stdout = saved
