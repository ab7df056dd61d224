"""Decode a recording in a child process, so that a crash of rerun's decoder is one line.

rerun's reader decodes chunks in Rust threads; on some corrupt files (a flipped bit in a
boolean column's length, for one) arrow's Rust code panics in such a thread and the panic
aborts the whole process (SIGABRT), which no ``try`` in Python can catch. ``ftc inspect``
therefore decodes in a child: :func:`summarise_isolated` runs
``python -m ftc.io.recording_child FILE`` (:func:`main`), which decodes with
:func:`ftc.io.recording_reader.read_recording`, and reads back the
:func:`~ftc.io.recording_reader.summarise` summary as one JSON object. The child's own
one-line errors (not a recording, truncated, no footer, too large) come back with their
kind and message unchanged; a child that dies (a signal, an unexpected exit status, output
that is not the JSON expected) is the one-line :class:`ftc.errors.InputError`
``FILE: not a readable recording: the decoder crashed (SIGABRT)``; a bug of ftc's own in
the child (an unexpected Python exception, exit 70) stays an internal error, its
traceback printed by the child.

The child writes its stderr (rerun's log, a panic's message, a traceback) to the parent's
file descriptor 2, which :func:`ftc.console.captured_stderr` captures during a command, so
it is shown only with ``FTC_LIBRARY_LOG``. The child's stdout is pointed at its stderr too;
the result goes through a copy of the original stdout, so nothing a library prints can
garble it. Cost: one Python start-up importing rerun (``docs/recording.md``).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import traceback
from pathlib import Path
from typing import Any

from ftc import errors
from ftc.files.names import printable

#: Exit status of a child whose decoding raised a bug of ftc's own (the CLI's internal error).
_EXIT_INTERNAL = errors.EXIT_INTERNAL
#: The error kinds a child may report, by name.
_KINDS: dict[str, type[errors.FTCError]] = {
    k.__name__: k
    for k in (
        errors.FTCError,
        errors.InputError,
        errors.DesignError,
        errors.OutputError,
    )
}


def _signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


def summarise_isolated(path: str | Path, *, allow_incomplete: bool = False) -> dict[str, Any]:
    """The :func:`~ftc.io.recording_reader.summarise` summary of a recording, decoded in a
    child process; ``path`` and ``allow_incomplete`` as for
    :func:`~ftc.io.recording_reader.read_recording`.

    Returns
    -------
    dict
        The JSON-ready summary (what ``ftc inspect --json`` prints).

    Raises
    ------
    FTCError
        What :func:`~ftc.io.recording_reader.read_recording` raises, with its kind and
        message; :class:`~ftc.errors.InputError` when the child dies (the decoder
        crashed on the file).
    InternalError
        The child failed on a bug of ftc's own (its traceback is on the captured stderr).
    """
    from ftc.io.recording_reader import check_decodable

    path = Path(path)
    check_decodable(path)  # missing, FIFO, too large: refused before a child starts
    shown = printable(path)
    argv = [sys.executable, "-m", "ftc.io.recording_child"]
    argv += ["--allow-incomplete"] if allow_incomplete else []
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])  # the directory holding the ftc package
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
    sys.stderr.flush()
    proc = subprocess.run(
        [*argv, "--", os.fspath(path)],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        env=env,
        check=False,
    )
    crashed = f"{shown}: not a readable recording: the decoder crashed"
    if proc.returncode < 0:
        raise errors.InputError(f"{crashed} ({_signal_name(-proc.returncode)})")
    if proc.returncode == _EXIT_INTERNAL:
        raise errors.InternalError(
            f"{shown}: the recording decoder failed (its traceback is in the library log)"
        )
    try:
        reply = json.loads(proc.stdout.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        reply = None
    if proc.returncode != 0 or not isinstance(reply, dict):
        raise errors.InputError(f"{crashed} (exit status {proc.returncode})")
    if isinstance(reply.get("error"), str):
        kind = _KINDS.get(str(reply.get("kind")), errors.InputError)
        raise kind(reply["error"])
    summary = reply.get("summary")
    if not isinstance(summary, dict):
        raise errors.InputError(f"{crashed} (no summary)")
    return summary


def _reply(out: int, obj: dict[str, Any]) -> None:
    data = json.dumps(obj).encode("utf-8")
    with os.fdopen(out, "wb") as fh:
        fh.write(data)


def main(argv: list[str] | None = None) -> int:
    """The child: decode ``FILE`` and write ``{"summary": ...}`` or ``{"error": ...,
    "kind": ...}`` as one JSON object on the original stdout.

    ``argv`` is ``[--allow-incomplete] -- FILE``. Returns 0 when a reply was written,
    :data:`ftc.errors.EXIT_INTERNAL` on a bug (traceback on stderr).
    """
    args = list(sys.argv[1:] if argv is None else argv)
    allow_incomplete = "--allow-incomplete" in args[: args.index("--")]
    path = Path(args[args.index("--") + 1])
    sys.stdout.flush()
    out = os.dup(1)
    os.dup2(2, 1)  # whatever a library prints goes to stderr, never into the reply
    try:
        from ftc.io.recording_reader import read_recording, summarise

        summary = summarise(read_recording(path, allow_incomplete=allow_incomplete))
    except errors.FTCError as exc:
        _reply(out, {"error": str(exc), "kind": type(exc).__name__})
        return 0
    except MemoryError:
        msg = f"{printable(path)}: not a readable recording: decoding it ran out of memory"
        _reply(out, {"error": msg, "kind": "InputError"})
        return 0
    except Exception:
        traceback.print_exc()
        return _EXIT_INTERNAL
    _reply(out, {"summary": summary})
    return 0


if __name__ == "__main__":
    sys.exit(main())
